"""Training checkpoints (vbc_trl.checkpoint on torchrl.checkpoint): round trip, policy rebuild,
atomic writes and bad files."""

import random
import zipfile

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.checkpoint import Checkpoint
from torchrl.checkpoint import _checkpoint as trl_checkpoint
from torchrl.data import Composite, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from vbc_trl.rl.actors import make_dspg_actor, set_exploration_std
from vbc_trl.rl.checkpoint import (
    actor_from_checkpoint,
    open_checkpoint,
    read_checkpoint,
    restore_checkpoint,
    save_checkpoint,
)
from vbc_trl.store.checkpoint_archive import CheckpointDamaged

OBS_DIM, ACT_DIM, HIDDEN = 4, 1, (20, 40)


def _actor(hidden=HIDDEN, std=0.5):
    return make_dspg_actor(Composite(observation=Unbounded(OBS_DIM)), Unbounded(ACT_DIM),
                           hidden=hidden, std=std)


def _trained(seed=0, steps=3, lr=0.1, epochs=10, hidden=HIDDEN):
    """An actor, Adam optimiser (so it has per-parameter state) and cosine scheduler after a few steps."""
    torch.manual_seed(seed)
    actor = _actor(hidden)
    optimizer = torch.optim.Adam(actor.parameters(), lr=lr)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=epochs, eta_min=1e-3)
    for _ in range(steps):
        td = actor(TensorDict(observation=torch.randn(8, OBS_DIM), batch_size=[8]))
        loss = -(td["action_log_prob"] * torch.randn(8)).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        scheduler.step()
    return actor, optimizer, scheduler


def _meta(hidden=HIDDEN, std=0.5):
    return {
        "make_env": {"scenario": "random", "features": "analytic", "batch_size": 4, "dynamics": "on",
                     "gain": 0.35, "max_steps": 300, "reward_scale": 10.0, "failure_reward": -10.0},
        "observation_dim": OBS_DIM, "action_dim": ACT_DIM, "hidden": list(hidden), "std": std,
    }


def _save(path, actor, optimizer, scheduler, epoch=3, hidden=HIDDEN):
    return save_checkpoint(
        path, actor=actor, optimizer=optimizer, scheduler=scheduler,
        progress={"epoch": epoch, "frames": 1000 * epoch},
        config={"seed": 0, "optim": {"epochs": 10}, "policy": {"hidden": list(hidden)}},
        env=_meta(hidden), metrics={"epoch": epoch, "train/return": -42.5},
    )


def _params(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def _assert_same_state(a: dict, b: dict):
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


def _assert_same_optimizer_state(a: torch.optim.Optimizer, b: torch.optim.Optimizer):
    sa, sb = a.state_dict(), b.state_dict()
    assert sa["param_groups"] == sb["param_groups"]
    assert sa["state"].keys() == sb["state"].keys() and sa["state"]
    for index, state in sa["state"].items():
        assert state.keys() == sb["state"][index].keys()
        for name, value in state.items():
            other = sb["state"][index][name]
            assert torch.equal(torch.as_tensor(value), torch.as_tensor(other)), (index, name)


def _obs(n=16, seed=123):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(observation=torch.randn(n, OBS_DIM, generator=g), batch_size=[n])


# ------------------------------------------------------------------------------------------
# Round trip


def test_save_restore_round_trip(tmp_path):
    actor, optimizer, scheduler = _trained()
    set_exploration_std(actor, 0.3)
    path = _save(tmp_path / "epoch_000003.ckpt", actor, optimizer, scheduler)
    assert path == tmp_path / "epoch_000003.ckpt" and path.is_file()

    # the RNG state saved is the one at save time: the next draws are reproduced after restore
    expected_torch = torch.rand(5)
    expected_numpy = np.random.rand(3)
    expected_python = random.random()
    torch.rand(100)  # move the streams on

    torch.manual_seed(99)
    fresh = _actor()
    fresh_optimizer = torch.optim.Adam(fresh.parameters(), lr=0.1)
    fresh_scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(fresh_optimizer, T_max=10, eta_min=1e-3)
    assert not torch.equal(fresh.state_dict()[next(iter(fresh.state_dict()))],
                           actor.state_dict()[next(iter(actor.state_dict()))])

    info = restore_checkpoint(path, actor=fresh, optimizer=fresh_optimizer, scheduler=fresh_scheduler)
    assert torch.equal(torch.rand(5), expected_torch)
    assert np.array_equal(np.random.rand(3), expected_numpy)
    assert random.random() == expected_python

    _assert_same_state(_params(fresh), _params(actor))
    _assert_same_optimizer_state(fresh_optimizer, optimizer)
    assert fresh_scheduler.last_epoch == scheduler.last_epoch == 3
    assert fresh_scheduler.state_dict() == scheduler.state_dict()
    assert fresh_optimizer.param_groups[0]["lr"] == optimizer.param_groups[0]["lr"]
    assert fresh_scheduler.get_last_lr() == scheduler.get_last_lr()

    # the JSON parts come back as written
    assert info["progress"] == {"epoch": 3, "frames": 3000}
    assert info["metrics"] == {"epoch": 3, "train/return": -42.5}
    assert info["env"] == _meta()
    assert info["config"]["optim"] == {"epochs": 10}
    assert read_checkpoint(path) == info


def test_restore_continues_training_identically(tmp_path):
    """After a restore, one more optimiser + scheduler step matches the uninterrupted run."""
    actor, optimizer, scheduler = _trained(steps=2)
    path = _save(tmp_path / "c.ckpt", actor, optimizer, scheduler, epoch=2)
    fresh, fresh_optimizer, fresh_scheduler = _trained(seed=5, steps=0)
    restore_checkpoint(path, actor=fresh, optimizer=fresh_optimizer, scheduler=fresh_scheduler)
    for a, opt, sched in ((actor, optimizer, scheduler), (fresh, fresh_optimizer, fresh_scheduler)):
        td = a(_obs())
        loss = -(td["action_log_prob"]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    _assert_same_state(_params(fresh), _params(actor))
    assert fresh_scheduler.last_epoch == scheduler.last_epoch == 3
    assert fresh_optimizer.param_groups[0]["lr"] == optimizer.param_groups[0]["lr"]


def test_restore_without_rng_leaves_the_global_rng_alone(tmp_path):
    actor, optimizer, scheduler = _trained()
    path = _save(tmp_path / "c.ckpt", actor, optimizer, scheduler)
    target = _actor()  # built first: its init draws from the global RNG
    torch.manual_seed(7)
    expected = torch.rand(4)
    torch.manual_seed(7)
    restore_checkpoint(path, actor=target, rng=False)
    assert torch.equal(torch.rand(4), expected)


# ------------------------------------------------------------------------------------------
# Rebuilding the policy from the checkpoint alone


@pytest.mark.parametrize("hidden", [HIDDEN, (8, 6, 5)])
def test_actor_from_checkpoint_gives_identical_outputs(tmp_path, hidden):
    actor, optimizer, scheduler = _trained(hidden=hidden)
    set_exploration_std(actor, 0.2)  # annealed std: a buffer of the policy state
    path = _save(tmp_path / "c.ckpt", actor, optimizer, scheduler, hidden=hidden)
    rebuilt, env = actor_from_checkpoint(path)
    assert env == _meta(hidden)
    assert env["make_env"]["gain"] == 0.35

    _assert_same_state(_params(rebuilt), _params(actor))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a, b = actor(_obs()), rebuilt(_obs())
    for key in ("loc", "scale", "action"):
        assert torch.equal(a[key], b[key]), key
    assert torch.allclose(b["scale"], torch.full_like(b["scale"], 0.2))
    # sampled actions agree too under the same noise
    torch.manual_seed(1)
    sa = actor(_obs())["action"]
    torch.manual_seed(1)
    sb = rebuilt(_obs())["action"]
    assert torch.equal(sa, sb)


# ------------------------------------------------------------------------------------------
# One read per use


def test_a_checkpoint_read_once_is_used_from_that_read_though_the_file_is_damaged_after(tmp_path):
    """``open_checkpoint`` reads the file once: the parts, the rebuilt policy and a restore
    come from that read, so the same uses succeed after the file is replaced by a damaged
    one, which a second read of the file would refuse."""
    actor, optimizer, scheduler = _trained()
    path = _save(tmp_path / "c.ckpt", actor, optimizer, scheduler)
    archive = open_checkpoint(path)
    assert archive.data == path.read_bytes()
    path.write_bytes(b"PK\x03\x04 not an archive any more")
    with pytest.raises(CheckpointDamaged, match="not a ZIP archive"):
        read_checkpoint(path)  # a second read of the file fails ...
    info = read_checkpoint(archive)  # ... the read done before does not
    assert info["progress"] == {"epoch": 3, "frames": 3000}
    rebuilt, env = actor_from_checkpoint(archive)
    assert env == _meta()
    _assert_same_state(_params(rebuilt), _params(actor))
    fresh = _actor()
    fresh_optimizer = torch.optim.Adam(fresh.parameters(), lr=0.1)
    restore_checkpoint(archive, actor=fresh, optimizer=fresh_optimizer, rng=False)
    _assert_same_state(_params(fresh), _params(actor))
    _assert_same_optimizer_state(fresh_optimizer, optimizer)


def test_an_archive_read_before_is_checked_for_the_components_a_use_needs(tmp_path):
    actor, optimizer, scheduler = _trained(steps=1)
    path = _save(tmp_path / "c.ckpt", actor, optimizer, scheduler)
    with pytest.raises(CheckpointDamaged, match="has no collection component"):
        open_checkpoint(open_checkpoint(path), ["policy", "collection"])


# ------------------------------------------------------------------------------------------
# Atomic writes


def _raise_in_state_dict_adapter(monkeypatch):
    original = trl_checkpoint.StateDictCheckpointAdapter.save
    calls = []

    def failing(self, component, path, **kwargs):
        calls.append(path)
        if len(calls) == 2:  # the first component went through; fail on the next one
            raise RuntimeError("injected failure in the middle of a save")
        return original(self, component, path, **kwargs)

    monkeypatch.setattr(trl_checkpoint.StateDictCheckpointAdapter, "save", failing)


def _raise_in_json_adapter(monkeypatch):
    original = trl_checkpoint.JSONCheckpointAdapter.save

    def failing(self, component, path, **kwargs):
        if path.name.endswith("metrics"):
            raise RuntimeError("injected failure in the middle of a save")
        return original(self, component, path, **kwargs)

    monkeypatch.setattr(trl_checkpoint.JSONCheckpointAdapter, "save", failing)


def _raise_while_zipping(monkeypatch):
    original = zipfile.ZipFile.write
    calls = []

    def failing(self, *args, **kwargs):
        calls.append(args)
        if len(calls) == 3:  # a partly written archive
            raise OSError("injected failure while writing the archive")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "write", failing)


@pytest.mark.parametrize("inject", [_raise_in_state_dict_adapter, _raise_in_json_adapter, _raise_while_zipping],
                         ids=["state-dict-adapter", "json-adapter", "archive"])
def test_failed_save_leaves_previous_checkpoint_intact(tmp_path, monkeypatch, inject):
    actor, optimizer, scheduler = _trained(steps=1)
    path = _save(tmp_path / "epoch_000001.ckpt", actor, optimizer, scheduler, epoch=1)
    before = path.read_bytes()
    saved_params = _params(actor)

    _trained_more = _trained(seed=3, steps=4)
    inject(monkeypatch)
    with pytest.raises((RuntimeError, OSError), match="injected"):
        _save(path, *_trained_more, epoch=5)
    monkeypatch.undo()

    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no stage/archive/backup left
    assert path.read_bytes() == before
    assert read_checkpoint(path)["progress"] == {"epoch": 1, "frames": 1000}
    fresh = _actor()
    restore_checkpoint(path, actor=fresh, rng=False)
    _assert_same_state(_params(fresh), saved_params)


def test_failed_first_save_leaves_nothing(tmp_path, monkeypatch):
    _raise_in_state_dict_adapter(monkeypatch)
    with pytest.raises(RuntimeError, match="injected"):
        _save(tmp_path / "ckpts" / "epoch_000001.ckpt", *_trained(steps=1))
    assert list((tmp_path / "ckpts").iterdir()) == []


def test_save_over_existing_checkpoint_replaces_it(tmp_path):
    path = _save(tmp_path / "c.ckpt", *_trained(steps=1), epoch=1)
    _save(path, *_trained(steps=2), epoch=2)
    assert read_checkpoint(path)["progress"]["epoch"] == 2
    assert [p.name for p in tmp_path.iterdir()] == ["c.ckpt"]


# ------------------------------------------------------------------------------------------
# Files that are not checkpoints


def _not_checkpoints(tmp_path):
    text = tmp_path / "notes.ckpt"
    text.write_text("not a checkpoint\n")
    other_zip = tmp_path / "other.ckpt"
    with zipfile.ZipFile(other_zip, "w") as z:
        z.writestr("a.txt", "x")
    empty_dir = tmp_path / "empty.ckpt"
    empty_dir.mkdir()
    foreign = Checkpoint(format="archive", policy=torch.nn.Linear(2, 1)).save(tmp_path / "foreign.ckpt")
    return [text, other_zip, empty_dir, foreign, tmp_path / "missing.ckpt"]


@pytest.mark.parametrize("reader", ["read", "restore", "actor"])
def test_non_checkpoint_gives_value_error_naming_the_path(tmp_path, reader):
    for path in _not_checkpoints(tmp_path):
        with pytest.raises(ValueError) as info:
            if reader == "read":
                read_checkpoint(path)
            elif reader == "restore":
                restore_checkpoint(path, actor=_actor(), rng=False)
            else:
                actor_from_checkpoint(str(path))
        assert str(path) in str(info.value), (path, str(info.value))
