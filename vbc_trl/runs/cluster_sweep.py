"""The driver of a sweep on a Ray cluster (Hydra's launcher ``ray_cluster``,
``hydra_plugins.vbc_trl_launcher``): every job of the sweep submitted at once as a Ray task
that declares the job's CPUs, so the cluster runs as many at a time as it has room for.

Each job writes ``<sweep folder>/<job>/`` exactly as a local sweep's job does (its recipe
runs in the task, ``vbc_trl.runs.sweep_attempt``); the sweep folder must be shared by every
node. A job whose node dies, or whose recipe fails, is tried again, up to
``hydra.launcher.max_retries`` more times, wherever Ray finds room, continuing in place from
its last checkpoint: with one local collector worker its run then ends bit-identical to an
uninterrupted one (the rule of ``resume=``). A job that keeps failing is reported by name with
its last checkpoint and its log, after the sweep's other jobs have finished; a job refused as
bad input (its recipe's exit code 2) is not tried again.

SIGINT or SIGTERM at the driver stops the sweep: jobs not started are cancelled, each running
one is cancelled so that its recipe gets SIGTERM and ends at its next epoch with its
checkpoint written; the driver waits for them, prints one line per job and exits with 128 +
the signal's number. A second signal stops the jobs at once (their Ray workers killed, their
recipes with them).

Why Hydra's launcher and not Ray Tune: a sweep here is the recipes' own multirun, whose jobs
already checkpoint, resume bit-identically and write the run folders ``compare_learners.py``
reads; Tune would put its own trial folders, checkpoints and result syncing around them. A
Ray task per job keeps the recipes as they are and the retry explicit.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..store.files import atomic_output
from .cli import fail
from .stop_requests import StopRequests, spawning
from .sweep_attempt import MARKER, job_checkpoint, run_attempt

#: Bad input a recipe refused (``vbc_trl.runs.cli.fail``): trying again would not help.
BAD_INPUT = 2
WAIT_S = 0.5


@dataclass
class SweepJob:
    """One job of the sweep: Hydra's number, its folder's name, its overrides, its folder,
    the CPUs it declares, and how its attempts went."""

    number: int
    name: str
    overrides: list[str]
    job_dir: Path
    cpus: float
    attempts: int = 0
    outcome: dict = field(default_factory=dict)
    state: str = "pending"  # pending, running, finished, failed, stopped, cancelled

    def label(self) -> str:
        return f"job {self.number} ({self.name})"


def cluster_cpus() -> float:
    """The most CPUs any live node of the joined cluster has."""
    import ray

    return max((node["Resources"].get("CPU", 0.0) for node in ray.nodes() if node.get("Alive")), default=0.0)


def check_job_cpus(jobs: Sequence[tuple[str, float]], most: float, launcher_cpus: float | None) -> None:
    """A job (``(label, CPUs it declares)``) that declares more CPUs than any node has would
    wait for good: one line naming where its CPUs came from, exit 2."""
    for label, cpus in jobs:
        if cpus > most:
            given = (f"hydra.launcher.cpus_per_job={cpus:g}" if launcher_cpus else
                     f"collector.num_workers={cpus:g} (one CPU each; hydra.launcher.cpus_per_job sets a job's CPUs)")
            fail(f"{label} declares {cpus:g} CPUs, from {given}, more than any node of the cluster has "
                 f"(at most {most:g})")


def job_cpus(launcher_cpus: float | None, config) -> float:
    """What a job declares: ``hydra.launcher.cpus_per_job``, else its collector's workers."""
    if launcher_cpus:
        return float(launcher_cpus)
    return float(max(1, int(config["collector"]["num_workers"])))


def plural(count: int, noun: str, nouns: str | None = None) -> str:
    """``1 job``, ``2 jobs`` (``nouns``: the plural when it is not ``noun + "s"``)."""
    return f"{count} {noun}" if count == 1 else f"{count} {nouns or noun + 's'}"


def launch(launcher, job_overrides: Sequence[Sequence[str]], initial_job_idx: int):
    """The launcher's ``launch``: the sweep's jobs run on the cluster; Hydra's ``JobReturn``
    of each (exit 1 after the report when a job failed, 128 + the signal when stopped)."""
    from hydra.core.utils import JobReturn, JobStatus, configure_log, setup_globals
    from omegaconf import open_dict

    setup_globals()
    configure_log(launcher.config.hydra.hydra_logging, launcher.config.hydra.verbose)
    sweep_dir = Path(str(launcher.config.hydra.sweep.dir)).resolve()
    jobs, configs = [], []
    for offset, overrides in enumerate(job_overrides):
        number = initial_job_idx + offset
        config = launcher.hydra_context.config_loader.load_sweep_config(launcher.config, list(overrides))
        with open_dict(config):
            config.hydra.job.id = config.hydra.job.num = number
        name = str(config.hydra.sweep.subdir)
        jobs.append(SweepJob(number, name, list(overrides), sweep_dir / name, job_cpus(launcher.cpus_per_job, config)))
        configs.append(config)
    learner = str(launcher.config.hydra.job.config_name)
    ClusterSweep(learner, jobs, sweep_dir, address=launcher.address, max_retries=launcher.max_retries,
                 launcher_cpus=launcher.cpus_per_job).run()
    returns = []
    for job, config in zip(jobs, configs, strict=True):
        ret = JobReturn(overrides=job.overrides, cfg=config, hydra_cfg=config, working_dir=str(job.job_dir),
                        task_name=learner, status=JobStatus.COMPLETED)
        ret.return_value = str(job.job_dir)
        returns.append(ret)
    return returns


class ClusterSweep:
    """The sweep's jobs on the cluster at ``address`` (empty: a private one of this machine's
    CPUs on loopback, stopped at the end), each tried at most ``1 + max_retries`` times."""

    def __init__(self, learner: str, jobs: Sequence[SweepJob], sweep_dir: Path, *, address: str,
                 max_retries: int, launcher_cpus: float | None = None) -> None:
        self.learner, self.jobs, self.sweep_dir = learner, list(jobs), Path(sweep_dir)
        self.address, self.max_retries, self.launcher_cpus = address, int(max_retries), launcher_cpus
        self.cwd = os.getcwd()
        self._running: dict = {}  # ObjectRef -> SweepJob

    def run(self) -> None:
        """Connect, run every job to its end, report, disconnect; exits 1 when a job failed,
        128 + the signal's number when stopped."""
        from ..rl.errors import RayAddressError
        from ..rl.ray_runtime import RayRuntime

        runtime = RayRuntime(self.address, num_cpus=os.cpu_count(), label="hydra.launcher.address")
        try:
            with spawning():  # a private cluster's processes start with SIGINT blocked: a terminal's
                runtime.start()  # Ctrl-C reaches only the driver, which stops the jobs
        except RayAddressError as err:
            fail(str(err))
        stop = StopRequests().install()
        try:
            check_job_cpus([(job.label(), job.cpus) for job in self.jobs], cluster_cpus(), self.launcher_cpus)
            self.sweep_dir.mkdir(parents=True, exist_ok=True)
            with atomic_output(self.sweep_dir / MARKER) as tmp:
                tmp.write_text(f"{self.sweep_dir}\n")
            print(f"sweep of {plural(len(self.jobs), 'job')} on {self.address or 'a local Ray cluster'}: "
                  f"{self.sweep_dir}", flush=True)
            for job in self.jobs:
                self._submit(job)
            self._wait(stop.arm())
        finally:
            stop.restore()
            runtime.stop()
            (self.sweep_dir / MARKER).unlink(missing_ok=True)
        self._report()

    def _submit(self, job: SweepJob, previous: str = "") -> None:
        import ray

        job.attempts += 1
        task = ray.remote(run_attempt).options(num_cpus=job.cpus, num_gpus=0, max_retries=0,
                                               name=f"{self.learner} {job.name} attempt {job.attempts}")
        ref = task.remote(self.learner, job.overrides, str(job.job_dir), str(self.sweep_dir), self.cwd,
                          job.attempts, previous)
        job.state = "running"
        self._running[ref] = job

    def _wait(self, stop: StopRequests) -> None:
        import ray

        try:
            while self._running:
                if stop.requested:
                    self._stop(stop.signal_name)
                ready, _ = ray.wait(list(self._running), num_returns=1, timeout=WAIT_S)
                for ref in ready:
                    self._ended(self._running.pop(ref), ref)
        except KeyboardInterrupt:  # a second signal: stop at once
            for ref in self._running:
                ray.cancel(ref, force=True)
            self._stopped_line(stop.signal_name or "SIGINT", at_once=True)

    def _ended(self, job: SweepJob, ref) -> None:
        """An attempt ended: the job finished, is tried again, or failed for good."""
        import ray

        try:
            job.outcome = ray.get(ref)
        except ray.exceptions.RayError as err:  # the node or the worker was lost
            lines = str(err).strip().splitlines()
            job.outcome = {"returncode": None, "node": None, "error": f"{type(err).__name__}: "
                                                                     f"{lines[0] if lines else 'lost'}"}
        code = job.outcome.get("returncode")
        where = f"on node {str(job.outcome.get('node'))[:8]}" if job.outcome.get("node") else ""
        if code == 0:
            job.state = "finished"
            print(f"{job.label()}: finished {where} (attempt {job.attempts}): {job.job_dir}", flush=True)
            return
        reason = job.outcome.get("error") or f"exit {code}"
        if code != BAD_INPUT and job.attempts <= self.max_retries:
            print(f"warning: {job.label()}: attempt {job.attempts} failed {where}: {reason}; trying again "
                  f"({job.attempts + 1}/{self.max_retries + 1}) from {job_checkpoint(job.job_dir) or 'the start'}",
                  file=sys.stderr, flush=True)
            self._submit(job, reason)
            return
        job.state = "failed"

    def _stop(self, name: str) -> None:
        """Cancel every job: each running recipe ends its epoch with its checkpoint written;
        wait for them all, then one line per job and exit 128 + the signal's number."""
        import ray

        for ref in list(self._running):
            ray.cancel(ref, force=False)
        while self._running:
            ready, _ = ray.wait(list(self._running), num_returns=len(self._running), timeout=WAIT_S)
            for ref in ready:
                job = self._running.pop(ref)
                try:
                    job.outcome = ray.get(ref)
                    job.state = "stopped"
                except ray.exceptions.TaskCancelledError:
                    job.state = "cancelled"
                except ray.exceptions.RayError as err:
                    job.state, job.outcome = "failed", {"error": f"{type(err).__name__}"}
        self._stopped_line(name, at_once=False)

    def _stopped_line(self, name: str, *, at_once: bool) -> None:
        for job in self.jobs:
            if job.state in ("stopped", "running") or (at_once and job.state == "pending"):
                print(f"{job.label()}: stopped, last checkpoint {job_checkpoint(job.job_dir) or 'none'}",
                      file=sys.stderr, flush=True)
            elif job.state == "cancelled":
                print(f"{job.label()}: not started", file=sys.stderr, flush=True)
        how = "at once" if at_once else "each at its next epoch"
        print(f"interrupted by {name}: the sweep's jobs stopped {how}: {self.sweep_dir}", file=sys.stderr, flush=True)
        sys.exit(128 + signal.Signals[name].value)

    def _report(self) -> None:
        failed = [job for job in self.jobs if job.state == "failed"]
        for job in failed:
            log = job.outcome.get("log")
            print(f"error: {job.label()} failed after {plural(job.attempts, 'attempt')}: "
                  f"{job.outcome.get('error') or 'exit ' + str(job.outcome.get('returncode'))}; last checkpoint: "
                  f"{job_checkpoint(job.job_dir) or 'none'}{f'; log: {log}' if log else ''}",
                  file=sys.stderr, flush=True)
        if failed:
            sys.exit(1)
        print(f"sweep finished: {plural(len(self.jobs), 'job')} in {self.sweep_dir}", flush=True)

