"""What the bench measures besides speed: the peak RSS of a process tree, the CPU time the
hypervisor took (steal), and the machine and library versions a result was measured on."""

from __future__ import annotations

import os
import platform
import resource
import sys
from importlib import metadata


def descendants(pid: int) -> list[int]:
    """Live descendants of ``pid``, from ``/proc/*/stat``."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def vm_hwm_kb(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def rss_method() -> str:
    return "proc_vmhwm_tree" if os.path.exists("/proc/self/status") else "getrusage"


def peak_rss_mb() -> float:
    """Peak RSS of this process plus that of its live descendants, in MB (1e6 bytes)."""
    if rss_method() == "proc_vmhwm_tree":
        pids = [os.getpid(), *descendants(os.getpid())]
        return sum(vm_hwm_kb(p) for p in pids) * 1024 / 1e6
    # Fallback: ru_maxrss (kB on Linux, bytes on macOS); RUSAGE_CHILDREN is the largest
    # waited-for child only, so this undercounts multi-process rows.
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return (kb * 1024 / 1e6 if sys.platform != "darwin" else kb / 1e6) + children_maxrss_mb()


def tree_rss_mb() -> float:
    """Sum of ``VmHWM`` over the live descendants of this process (not itself), in MB."""
    return sum(vm_hwm_kb(p) for p in descendants(os.getpid())) * 1024 / 1e6


def children_maxrss_mb() -> float:
    scale = 1.0 if sys.platform == "darwin" else 1024.0
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * scale / 1e6


def cpu_ticks() -> tuple[int, int] | None:
    """(all, steal) CPU ticks since boot, from ``/proc/stat`` (None where there is none)."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return sum(fields[:8]), fields[7]  # user .. steal (guest time is inside user)


def steal_percent(before, after) -> float | None:
    """The share of CPU time the hypervisor took between two ``cpu_ticks`` readings: a slow
    spell of the host shows here."""
    if before is None or after is None or after[0] == before[0]:
        return None
    return round(100.0 * (after[1] - before[1]) / (after[0] - before[0]), 2)


def machine_info() -> dict:
    def version(dist: str) -> str | None:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return None

    cpu_model = None
    try:
        with open("/proc/cpuinfo") as f:
            cpu_model = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), None)
    except OSError:
        pass
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    return {
        "cpu_count": os.cpu_count(),
        "cpu_affinity": affinity,
        "cpu_model": cpu_model,
        "platform": platform.platform(),
        "python": platform.python_version(),
        **{name: version(name) for name in ("torch", "torchrl", "tensordict", "gymnasium", "numpy", "pybullet")},
        "rss_method": rss_method(),
    }
