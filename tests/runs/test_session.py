"""The recipes' session: the collector seeded from (seed, epoch), a dead worker as one line and
exit 1 with the collector shut down, a signal as the checkpoint of the last complete epoch and
exit 128 + its number, a disk that refuses the checkpoint and the state as one line and exit
1, and the run's state file."""

import errno
import json
import os
import signal
import threading
import time

import psutil
import pytest
import torch
from factories import recipe_config, with_overrides

from vbc_trl.rl.checkpoint import read_checkpoint
from vbc_trl.rl.errors import CollectorWorkerError
from vbc_trl.rl.learners import make_models
from vbc_trl.rl.training import CheckpointWriter, Progress, derive_seed, make_training_collector
from vbc_trl.runs.run_state import process_identity
from vbc_trl.runs.seed_runs import Run
from vbc_trl.runs.session import record_state, start_collector, training
from vbc_trl.runs.stop_requests import StopRequests

TINY = {"collector.num_workers": 1, "env.batch_size": 2, "collector.steps_per_batch": 5}


@pytest.fixture(autouse=True)
def _handlers_given_back():
    """The signal handlers as they were: ``start_collector`` installs the job's, which the
    main loop (``training``) gives back, and some tests start a collector alone."""
    previous = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    yield
    for signum, handler in previous.items():
        signal.signal(signum, handler)


def _writer(tmp_path, models, writer_class=CheckpointWriter) -> CheckpointWriter:
    optimizer = torch.optim.SGD(models.actor.parameters(), lr=0.1)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: 1.0)
    return writer_class(tmp_path / "checkpoints", actor=models.actor, optimizer=optimizer,
                            scheduler=scheduler, config=recipe_config("dspg"), env=models.meta)


def test_start_collector_seeds_from_the_run_seed_and_epoch(tmp_path):
    """Its first batch is that of a collector seeded by hand with ``derive_seed(seed, epoch)``."""
    cfg = with_overrides(recipe_config("dspg"), **TINY, seed=7)
    actor = make_models(cfg, "dspg").actor
    torch.manual_seed(0)
    started = start_collector(cfg, actor, tmp_path, Progress(epoch=3))
    first = next(iter(started))
    started.shutdown()
    torch.manual_seed(0)
    by_hand = make_training_collector(cfg, actor, tmp_path, [derive_seed(7, 3)])
    by_hand.set_seed(derive_seed(7, 3))
    expected = next(iter(by_hand))
    by_hand.shutdown()
    assert torch.equal(first["observation"], expected["observation"])
    assert torch.equal(first["next", "reward"], expected["next", "reward"])


class _Collector:
    """Stands in for a collector: records that it was shut down; its run's signal handler
    installed, as ``start_collector`` installs it."""

    shut_down = False

    def __init__(self) -> None:
        self.stop = StopRequests().install()

    def shutdown(self) -> None:
        self.shut_down = True


def test_a_dead_worker_is_one_line_naming_the_last_checkpoint(tmp_path, capsys):
    models = make_models(recipe_config("dspg"), "dspg")
    writer = _writer(tmp_path, models)
    saved = writer.save(Progress(epoch=2), {"epoch": 2})
    collector = _Collector()
    with pytest.raises(SystemExit) as exit_, training(collector, [Run(tmp_path, Progress(epoch=2), writer)]):
        raise CollectorWorkerError("collector worker 1 (pid 123) died", worker=1, pid=123)
    assert exit_.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: collector worker 1 (pid 123) died; last checkpoint: {saved}"]
    assert collector.shut_down
    state = json.loads((tmp_path / "state.json").read_text())
    assert (state["state"], state["error"]) == ("failed", err[0].removeprefix("error: "))


def test_the_collector_is_shut_down_when_the_loop_ends(tmp_path):
    collector = _Collector()
    with training(collector, [Run(tmp_path, Progress(), None)]):
        pass
    assert collector.shut_down


def test_the_state_file_keeps_the_start_and_is_replaced_whole(tmp_path):
    started = record_state(tmp_path, "running", pid=4321, started="2026-01-01T00:00:00Z", command="vbc-dspg")
    ended = record_state(tmp_path, "interrupted", signal="SIGTERM", checkpoint="c.ckpt")
    assert json.loads((tmp_path / "state.json").read_text()) == ended
    assert {k: ended[k] for k in ("pid", "started", "command")} == {k: started[k] for k in ("pid", "started", "command")}
    assert (ended["state"], ended["signal"]) == ("interrupted", "SIGTERM")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json"]  # no temporary left


def _epoch(progress, epoch: int) -> None:
    progress.finish_epoch({"epoch": epoch, "frames": 10 * epoch, "train/return": -float(epoch),
                           "train/success_rate": 0.0})


class _SignalledWriter(CheckpointWriter):
    """A real writer that receives SIGTERM in the middle of each save."""

    def save(self, progress, metrics):
        os.kill(os.getpid(), signal.SIGTERM)
        return super().save(progress, metrics)


@pytest.mark.parametrize("writer_class", [CheckpointWriter, _SignalledWriter], ids=["signal", "signal_in_save"])
def test_a_signal_ends_the_loop_with_the_checkpoint_of_the_last_complete_epoch(tmp_path, capsys, writer_class):
    """SIGTERM during epoch 2 (of a run resumed at epoch 1): epoch 2 completes, epoch 3 never
    starts, ``epoch_000002.ckpt`` holds epoch 2's progress and metrics, exit 143; a second
    SIGTERM during that save changes nothing."""
    models = make_models(recipe_config("dspg"), "dspg")
    writer = _writer(tmp_path, models, writer_class)
    handler = signal.getsignal(signal.SIGTERM)  # what an earlier test (ray.init) may have left
    progress, collector, started = Progress(epoch=1), _Collector(), []
    with pytest.raises(SystemExit) as exit_, training(collector, [Run(tmp_path, progress, writer)]) as loop:
        for epoch in loop.epochs(range(1, 5)):
            started.append(epoch)
            os.kill(os.getpid(), signal.SIGTERM)
            _epoch(progress, epoch + 1)
    assert exit_.value.code == 128 + signal.SIGTERM and started == [1]
    path = tmp_path / "checkpoints" / "epoch_000002.ckpt"
    saved = read_checkpoint(path)
    assert (saved["progress"]["epoch"], saved["metrics"]["train/return"]) == (2, -2.0)
    assert capsys.readouterr().err.strip().splitlines() == [f"interrupted by SIGTERM: checkpoint {path} (epoch 2)"]
    state = json.loads((tmp_path / "state.json").read_text())
    assert (state["state"], state["signal"], state["checkpoint"]) == ("interrupted", "SIGTERM", str(path))
    assert collector.shut_down
    assert signal.getsignal(signal.SIGTERM) == handler  # the handlers are given back


def test_a_second_signal_stops_at_once_pointing_to_the_last_checkpoint(tmp_path, capsys):
    models = make_models(recipe_config("dspg"), "dspg")
    writer = _writer(tmp_path, models)
    earlier = writer.save(Progress(epoch=1), {"epoch": 1})
    progress, collector = Progress(epoch=1), _Collector()
    with pytest.raises(SystemExit) as exit_, training(collector, [Run(tmp_path, progress, writer)]) as loop:
        for _ in loop.epochs(range(1, 5)):
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)
    assert exit_.value.code == 128 + signal.SIGINT
    assert capsys.readouterr().err.strip().splitlines() == [f"interrupted by SIGINT: last checkpoint {earlier}"]
    assert sorted((tmp_path / "checkpoints").glob("*.ckpt")) == [earlier]
    assert json.loads((tmp_path / "state.json").read_text())["state"] == "interrupted"


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_a_local_collector_rebuilt_after_a_dead_worker_numbers_new_trajectories(tmp_path, capsys):
    """A worker killed with SIGKILL: the collector is rebuilt (``max_restarts=1``) and every
    trajectory id after the restart is above every id before it."""
    cfg = with_overrides(recipe_config("reinforce"), **{**TINY, "collector.num_workers": 2},
                         **{"collector.max_restarts": 1})
    actor = make_models(cfg, "reinforce").actor
    collector = start_collector(cfg, actor, tmp_path, Progress(epoch=4))
    try:
        before = next(collector).get(("collector", "traj_ids"))
        victim = collector.collector.worker_pids[1]
        os.kill(victim, signal.SIGKILL)
        after = torch.cat([next(collector).get(("collector", "traj_ids")) for _ in range(3)])
        assert collector.restarts == 1
    finally:
        collector.shutdown()
    assert after[after >= 0].min() > before.max()
    err = capsys.readouterr().err
    assert f"warning: collector worker 1 (pid {victim}) died: killed by SIGKILL; restarting the collector (1/1)" in err


def test_each_seed_of_a_batched_job_collects_what_its_one_seed_run_collects(tmp_path):
    """Two workers, three seeds: seed k's part of the job's first batch (observations,
    exploration, sampled actions, rewards, done flags) is bit for bit the first batch of the
    one-seed run of seed k, its robots seeded from ``(seed k, epoch)`` and its networks those
    of ``torch.manual_seed(seed k)``."""
    from vbc_trl.rl.learners import make_seed_models
    from vbc_trl.rl.seeds import seed_major

    cfg = with_overrides(recipe_config("ppo"), **{**TINY, "collector.num_workers": 2})
    seeds, keys = [4, 9, 2], ["observation", "exploration", "action", "action_log_prob", ("next", "reward"),
                             ("next", "done"), ("next", "observation")]
    job = start_collector(cfg, make_seed_models(cfg, "ppo", seeds).actor, tmp_path, Progress(epoch=5),
                          seeds=seeds)
    try:
        batch = seed_major(next(job), len(seeds))
    finally:
        job.shutdown()
    for k, seed in enumerate(seeds):
        alone = start_collector(with_overrides(cfg, seed=seed), make_seed_models(cfg, "ppo", [seed]).actor,
                                tmp_path / f"seed{seed}", Progress(epoch=5))
        try:
            expected = seed_major(next(alone), 1)[0]
        finally:
            alone.shutdown()
        assert batch[k].shape == expected.shape == (2, 2, 5)
        for key in keys:
            assert torch.equal(batch[k][key], expected[key]), (seed, key)


def _fill_up(folder) -> None:
    """Write into ``folder`` until its filesystem is full (a real ENOSPC)."""
    with open(folder / "filler", "wb") as f:
        try:
            while True:
                f.write(b"\0" * 65536)
                f.flush()
        except OSError as err:
            assert err.errno == errno.ENOSPC


def test_a_disk_full_for_the_checkpoint_and_the_state_is_one_line_saying_both(tmp_path, tmpfs, capsys):
    """On a tmpfs filled up after the first checkpoint: the next checkpoint and the
    ``failed`` state are refused, the line names both and the last checkpoint, exit 1, no
    traceback; the state file keeps its last whole version, the first checkpoint loads."""
    run_dir = tmpfs.mount(tmp_path / "run", size="3m")
    models = make_models(recipe_config("dspg"), "dspg")
    writer = _writer(run_dir, models)
    saved = writer.save(Progress(epoch=1), {"epoch": 1})
    record_state(run_dir, "running", pid=os.getpid())
    _fill_up(run_dir)
    with pytest.raises(SystemExit) as exit_, training(_Collector(), [Run(run_dir, Progress(epoch=2), writer)]):
        writer.save(Progress(epoch=2), {"epoch": 2})
    assert exit_.value.code == 1
    enospc = "No space left on device (ENOSPC)"
    assert capsys.readouterr().err == (
        f"error: cannot write {run_dir / 'checkpoints' / 'epoch_000002.ckpt'}: {enospc}; last checkpoint: {saved}; "
        f"{run_dir / 'state.json'} not updated ({enospc})\n")
    assert json.loads((run_dir / "state.json").read_text())["state"] == "running"
    assert read_checkpoint(saved)["progress"]["epoch"] == 1
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == ["epoch_000001.ckpt"]


def test_a_signal_before_the_first_epoch_ends_each_run_with_no_checkpoint(tmp_path, capsys):
    """A SIGTERM recorded since the collector's start (by the handler ``start_collector``
    installs) stops a job of two seeds before its first epoch: exit 143, one line saying
    there is no checkpoint yet, each seed's state ``interrupted`` with none."""
    models = make_models(recipe_config("dspg"), "dspg")
    dirs = [tmp_path / "seed0", tmp_path / "seed1"]
    runs = [Run(path, Progress(), _writer(path, models)) for path in dirs]
    collector, started = _Collector(), []
    os.kill(os.getpid(), signal.SIGTERM)
    with pytest.raises(SystemExit) as exit_, training(collector, runs) as loop:
        for epoch in loop.epochs(range(5)):
            started.append(epoch)
    assert (exit_.value.code, started) == (128 + signal.SIGTERM, [])
    assert capsys.readouterr().err.strip().splitlines() == ["interrupted by SIGTERM: no checkpoint yet"]
    for path in dirs:
        state = json.loads((path / "state.json").read_text())
        assert (state["state"], state["signal"], state["checkpoint"], state["epoch"]) == ("interrupted", "SIGTERM",
                                                                                         None, 0)
        assert not (path / "checkpoints").exists()
    assert collector.shut_down


def _spawned_workers(seen: list) -> None:
    """Collect this process's collector workers (``spawn_main`` children) into ``seen`` until
    one appears, then send this process SIGTERM."""
    while not seen:
        seen.extend(p for p in psutil.Process().children(recursive=True)
                    if any("spawn_main" in part for part in p.cmdline()))
        time.sleep(0.02)
    os.kill(os.getpid(), signal.SIGTERM)


def test_a_signal_while_the_workers_spawn_stops_the_run_once_they_are_up(tmp_path, capsys):
    """SIGTERM as the first of two workers appears: the collector is built all the same,
    then shut down; the state says when and the running record held the process's
    identity; no worker is left."""
    cfg = with_overrides(recipe_config("reinforce"), **{**TINY, "collector.num_workers": 2})
    actor = make_models(cfg, "reinforce").actor
    seen: list = []
    watcher = threading.Thread(target=_spawned_workers, args=(seen,), daemon=True)
    watcher.start()
    with pytest.raises(SystemExit) as exit_:
        start_collector(cfg, actor, tmp_path, Progress())
    watcher.join()
    assert exit_.value.code == 128 + signal.SIGTERM
    assert capsys.readouterr().err.strip().splitlines() == ["interrupted by SIGTERM: no checkpoint yet"]
    state = json.loads((tmp_path / "state.json").read_text())
    assert (state["state"], state["checkpoint"], state["pid"]) == ("interrupted", None, os.getpid())
    assert {key: state[key] for key in ("pid_start", "boot_id")} == {key: process_identity()[key]
                                                                   for key in ("pid_start", "boot_id")}
    psutil.wait_procs(seen, timeout=30)
    assert [p.pid for p in seen if p.is_running() and p.status() != psutil.STATUS_ZOMBIE] == []


def test_a_signal_an_earlier_run_of_the_process_recorded_does_not_stop_the_next(tmp_path):
    """A SIGTERM recorded by one run's handler that was never acted on (its collector
    started, its loop never run) is not the next run's: that run's loop runs every epoch."""
    _Collector()
    os.kill(os.getpid(), signal.SIGTERM)
    later, started = _Collector(), []
    with training(later, [Run(tmp_path, Progress(), None)]) as loop:
        for epoch in loop.epochs(range(3)):
            started.append(epoch)
    assert started == [0, 1, 2]
    assert later.shut_down
