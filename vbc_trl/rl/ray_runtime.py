"""This process's connection to Ray: a local one-node cluster on loopback, started and
stopped by PID, or an existing cluster joined by address.

Loopback: Ray 2.61 listens on every interface, even when told ``127.0.0.1``, unless
``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``; Ray reads that variable when it is imported (and
``import torchrl`` imports Ray), so :func:`use_loopback` sets it for the processes Ray starts
and also patches the value Ray already read in this process.
"""

from __future__ import annotations

import ipaddress
import os
import secrets
import shutil
import signal
import socket
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import ray

from ..store import options
from .errors import RayAddressError

INIT_TIMEOUT_S = 20.0     # joining or starting Ray; an unreachable address fails within it
LOOPBACK_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}


def use_loopback() -> None:
    """Keep every Ray process of this run on 127.0.0.1 (see the module docstring)."""
    os.environ.update(LOOPBACK_ENV)
    import ray._private.ray_constants as ray_constants

    ray_constants.ENABLE_RAY_CLUSTER = False


def no_auto_init() -> None:
    """Stop Ray from starting a default cluster (``/tmp/ray``, every interface) when a Ray
    call comes after :meth:`RayRuntime.stop`, e.g. from ``RayCollector.__del__`` at exit."""
    os.environ["RAY_ENABLE_AUTO_CONNECT"] = "0"
    import ray._private.auto_init_hook as auto_init_hook

    auto_init_hook.enable_auto_connect = False


def use_private_token() -> None:
    """Ray 2.61 authenticates with a token by default, and ``ray.init()`` of a local cluster
    writes one to ``~/.ray/auth_token`` when none is configured; give a run's private local
    cluster a throw-away token in the environment instead (inherited by its processes)."""
    if not os.environ.get("RAY_AUTH_TOKEN") and not os.environ.get("RAY_AUTH_TOKEN_PATH"):
        os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _descendants(pid: int) -> set[int]:
    try:
        import psutil

        return {p.pid for p in psutil.Process(pid).children(recursive=True)}
    except Exception:
        return set()


def _kill_pids(pids: Sequence[int], grace_s: float = 5.0) -> None:
    """SIGTERM, then SIGKILL after ``grace_s``, each of ``pids`` still alive."""
    alive = []
    for pid in pids:
        try:
            os.kill(pid, signal.SIGTERM)
            alive.append(pid)
        except (ProcessLookupError, PermissionError):
            pass
    deadline = time.monotonic() + grace_s
    while alive and time.monotonic() < deadline:
        time.sleep(0.1)
        alive = [pid for pid in alive if _running(pid)]
    for pid in alive:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def _running(pid: int) -> bool:
    try:
        waited, _ = os.waitpid(pid, os.WNOHANG)
        if waited == pid:
            return False
    except ChildProcessError:
        pass
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


class RayRuntime:
    """This process's connection to Ray.

    ``address`` empty: start a one-node cluster on loopback (``num_cpus`` CPUs, no dashboard,
    a short temp dir: Ray's unix socket paths must stay under ~107 characters) and stop it,
    and every process it started, in :meth:`stop`. ``address`` ``host:port``: join that
    cluster (on loopback too when ``host`` is a loopback address) and leave it running.
    ``label`` names the setting the address came from in an error.
    """

    def __init__(self, address: str = "", *, num_cpus: int | None = None,
                 log_dir: str | Path | None = None, label: str = "collector.ray_address") -> None:
        self.address = str(address or "").strip()
        self.label = label
        self.num_cpus = num_cpus
        self.log_dir = Path(log_dir) if log_dir else None
        self.temp_dir: str | None = None
        self._pids: set[int] = set()
        self._roots: set[int] = set()
        self._started = False

    def start(self) -> RayRuntime:
        if ray.is_initialized():
            raise RuntimeError("Ray is already initialised in this process")
        no_auto_init()
        kwargs: dict[str, Any] = {"configure_logging": True, "logging_level": "warning",
                                  "log_to_driver": False, "include_dashboard": False}
        if self.address:
            host, port = options.ray_address(self.address, self.label)
            try:
                socket.create_connection((host, port), timeout=5.0).close()
            except OSError as err:
                raise RayAddressError(
                    f"{self.label}={self.address!r} is unreachable: {err}"
                ) from None
            if is_loopback(host):
                use_loopback()
                kwargs["_node_ip_address"] = "127.0.0.1"
            kwargs.pop("include_dashboard")
            kwargs["address"] = f"{host}:{port}"
        else:
            use_loopback()
            use_private_token()
            self.temp_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")
            if self.log_dir is not None:  # the run dir names where Ray's logs are
                self.log_dir.mkdir(parents=True, exist_ok=True)
                link = self.log_dir / "ray"
                if not link.exists():
                    link.symlink_to(self.temp_dir)
            kwargs.update(address="local", num_cpus=self.num_cpus, _temp_dir=self.temp_dir,
                          _node_ip_address="127.0.0.1")
        before = _descendants(os.getpid())
        self._init(kwargs)
        self._started = True
        if not self.address:  # the processes Ray started (gcs_server, raylet, agents, ...)
            self._roots = _descendants(os.getpid()) - before
            self._pids = set(self._roots)
        return self

    def ray_pids(self) -> set[int]:
        """PIDs of the Ray processes this runtime started (none when it joined a cluster)."""
        pids = set(self._pids)
        for pid in self._roots:
            pids |= _descendants(pid)  # workers descend from the raylet
        return pids

    def _init(self, kwargs: dict) -> None:
        where = f"{self.label}={self.address!r}" if self.address else "local Ray"
        if self.address:  # a port that answers but is no Ray head: give up within ~20 s
            os.environ.setdefault("RAY_gcs_rpc_server_reconnect_timeout_s", str(int(INIT_TIMEOUT_S)))
        try:
            ray.init(**kwargs)
        except Exception as err:
            message = str(err).strip().splitlines()
            raise RayAddressError(f"{where}: {message[0] if message else type(err).__name__}") from None

    def stop(self) -> None:
        """Disconnect; for a local cluster, also stop every process it started, by PID."""
        if not self._started:
            return
        self._started = False
        if not self.address:
            self._pids = self.ray_pids()
        try:
            ray.shutdown()
        finally:
            _kill_pids(sorted(self._pids))
            if self.temp_dir:
                shutil.rmtree(self.temp_dir, ignore_errors=True)
                if self.log_dir is not None and (self.log_dir / "ray").is_symlink():
                    (self.log_dir / "ray").unlink()
