import math
import random

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.collectors.utils import split_trajectories
from torchrl.data import Composite, Unbounded
from torchrl.envs import EnvBase, SerialEnv

from vbc_trl.rl.actors import fixed_mix_policy, make_dspg_actor
from vbc_trl.rl.env import make_env
from vbc_trl.rl.episodes import EpisodeAssembler, EpisodeTally
from vbc_trl.rl.loss import DSPGLoss

FRAMES = 4  # per worker and batch: shorter than most episodes
# torchrl 0.15 warns that any module policy "needs" InitTracker; these policies do not
_QUIET = {"auto_register_policy_transforms": False}


def _worker_streams(lengths_per_worker):
    """Frame streams of workers drawing episode ids from one shared pool, as torchrl does.

    Each frame has a unique ``"frame"`` number; workers start their episodes in turn.
    """
    next_id, next_frame = 0, 0
    streams = [[] for _ in lengths_per_worker]
    queues = [list(lengths) for lengths in lengths_per_worker]
    while any(queues):
        for stream, queue in zip(streams, queues, strict=True):
            if queue:
                length = queue.pop(0)
                for t in range(length):
                    stream.append((next_id, next_frame, t == length - 1))
                    next_frame += 1
                next_id += 1
    return streams


def _batches(streams, frames):
    """Stack the workers' streams into ``[num_workers, frames]`` collector-like batches."""
    num_batches = min(len(s) for s in streams) // frames
    for b in range(num_batches):
        rows = [s[b * frames : (b + 1) * frames] for s in streams]
        ids, frame, done = (torch.tensor([[f[i] for f in row] for row in rows]) for i in range(3))
        yield TensorDict(
            {
                "frame": frame,
                ("collector", "traj_ids"): ids,
                ("next", "done"): done[..., None],
            },
            batch_size=ids.shape,
        )


def _unpad(episodes):
    """The valid frames of each popped episode, as lists."""
    mask = episodes["collector", "mask"]
    return [row[m].tolist() for row, m in zip(episodes["frame"], mask, strict=True)]


def test_episodes_cut_across_batches_and_workers_come_out_whole():
    streams = _worker_streams([[6, 3, 9, 5, 2], [2, 7, 4, 8, 3]])
    batches = list(_batches(streams, FRAMES))
    assembler = EpisodeAssembler()
    popped = []
    for batch in batches:
        assembler.add(batch)
        if assembler.num_complete >= 2:
            popped += _unpad(assembler.pop(2))
    popped += _unpad(assembler.pop(assembler.num_complete))

    seen = [f for s in streams for f in s[: len(batches) * FRAMES]]
    expected = {}
    for traj_id, frame, _ in seen:
        expected.setdefault(traj_id, []).append(frame)
    complete_ids = {traj_id for traj_id, _, done in seen if done}
    assert len(complete_ids) < len(expected)  # some episodes are still running at the end
    assert sorted(popped) == sorted(expected[i] for i in complete_ids)
    # no duplicates, and the frames of running episodes are held back, not lost
    popped_frames = [f for ep in popped for f in ep]
    assert len(set(popped_frames)) == len(popped_frames)
    assert len(popped_frames) + assembler.num_pending_frames == len(seen)


def test_pop_pads_with_a_mask_and_keeps_order():
    (stream,) = _worker_streams([[3, 5, 2, 6]])
    assembler = EpisodeAssembler()
    for batch in _batches([stream], 7):
        assembler.add(batch[0])  # unbatched [T] collector output
    assert assembler.num_complete == 3  # 14 frames: 3 + 5 + 2 complete, 4 of 6 pending
    episodes = assembler.pop(3)
    assert episodes.batch_size == (3, 5)
    assert episodes["collector", "mask"].sum(-1).tolist() == [3, 5, 2]
    assert _unpad(episodes) == [[0, 1, 2], [3, 4, 5, 6, 7], [8, 9]]
    assert assembler.num_complete == 0
    with pytest.raises(ValueError, match="cannot pop 1 episodes"):
        assembler.pop(1)


def test_invalid_frames_of_preempted_workers_are_dropped():
    (stream,) = _worker_streams([[3, 3]])
    (batch,) = _batches([stream], 6)
    batch = torch.cat([batch, batch.clone()], -1)
    batch["collector", "traj_ids"][..., 6:] = -1  # preempted: never collected
    assembler = EpisodeAssembler()
    assembler.add(batch)
    assert _unpad(assembler.pop(2)) == [[0, 1, 2], [3, 4, 5]]
    assert assembler.num_pending_frames == 0


def test_missing_traj_ids_raise():
    batch = TensorDict({("next", "done"): torch.zeros(4, 1, dtype=torch.bool)}, batch_size=[4])
    with pytest.raises(KeyError, match="track_traj_ids"):
        EpisodeAssembler().add(batch)


class _CountingEnv(EnvBase):
    """Episode ``k`` lasts ``3 + k % 4`` steps; the observation is ``(t, k, 0, 0)``."""

    def __init__(self):
        super().__init__(batch_size=[])
        self.observation_spec = Composite(observation=Unbounded(4))
        self.action_spec = Unbounded(1)
        self.reward_spec = Unbounded(1)
        self._episode, self._t = -1, 0

    def _observation(self):
        return torch.tensor([self._t, self._episode, 0.0, 0.0])

    def _reset(self, tensordict=None):
        self._episode, self._t = self._episode + 1, 0
        return TensorDict(observation=self._observation())

    def _step(self, tensordict):
        self._t += 1
        done = torch.tensor([self._t >= 3 + self._episode % 4])
        return TensorDict(
            observation=self._observation(),
            reward=-tensordict["action"].abs() - 1.0,
            done=done,
            terminated=done.clone(),
        )

    def _set_seed(self, seed):
        return seed


def test_real_collector_batches_shorter_than_episodes():
    env = _CountingEnv()
    collector = Collector(
        env, fixed_mix_policy(0.5), frames_per_batch=FRAMES, total_frames=40, **_QUIET
    )
    assembler = EpisodeAssembler()
    for batch in collector:
        assembler.add(batch)
    collector.shutdown()

    num = assembler.num_complete
    assert num >= 6  # 40 frames with episodes of 3-6 steps
    episodes = assembler.pop(num)
    mask = episodes["collector", "mask"]
    obs = episodes["observation"]
    for k in range(num):
        length = 3 + k % 4
        assert mask[k].sum() == length
        assert obs[k, :length, 0].tolist() == list(range(length))  # steps in order, none missing
        assert (obs[k, :length, 1] == k).all()  # a single episode per row
        assert episodes["next", "done"][k, :length, 0].tolist() == [False] * (length - 1) + [True]
    assert mask.sum() + assembler.num_pending_frames == 40


def test_collector_to_loss_end_to_end():
    env = _CountingEnv()
    actor = make_dspg_actor(env.observation_spec, env.action_spec)
    collector = Collector(env, actor, frames_per_batch=FRAMES, total_frames=20, **_QUIET)
    assembler = EpisodeAssembler()
    for batch in collector:
        assembler.add(batch)
    collector.shutdown()
    out = DSPGLoss(actor)(assembler.pop(assembler.num_complete))
    out["loss_objective"].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.parameters())
    assert out["episode_length_mean"] > 2


# --- against independent references -------------------------------------------------------


def _random_batches(seed, *, batch_shape=(3, 2), steps=6, num_batches=14, invalid=True, ids=None):
    """Collector-like ``[*batch_shape, steps]`` batches of several dtypes, with ``"frame"``
    numbering the frames of the stream in order.

    Rows run episodes of 1 to ``4 * steps`` frames back to back, ids from one pool in order of
    their start (modulo ``ids`` if given: ids come back); if ``invalid``, some frames, and
    sometimes a row's tail (a preempted worker), have id ``-1``.
    """
    rng, gen = random.Random(seed), torch.Generator().manual_seed(seed)
    rows = math.prod(batch_shape)
    current, left, next_id = [0] * rows, [0] * rows, 0
    batches = []
    for b in range(num_batches):
        traj = torch.empty(rows, steps, dtype=torch.int64)
        done = torch.zeros(rows, steps, dtype=torch.bool)
        for t in range(steps):
            for r in range(rows):
                if left[r] == 0:
                    traj_id = next_id % ids if ids else next_id
                    current[r], left[r], next_id = traj_id, rng.randint(1, 4 * steps), next_id + 1
                left[r] -= 1
                traj[r, t], done[r, t] = current[r], left[r] == 0
        for r in range(rows if invalid else 0):
            if rng.random() < 0.15:
                traj[r, rng.randrange(steps) :] = -1
        traj[(torch.rand(rows, steps, generator=gen) < 0.05) & invalid] = -1
        frame = torch.arange(b * rows * steps, (b + 1) * rows * steps).reshape(rows, steps)
        obs = torch.randn(rows, steps, 4, 2, generator=gen)
        obs[obs > 1.5] = float("nan")  # as the env's "mix" on reset frames
        batch = TensorDict(
            {
                "frame": frame,
                "observation": obs,
                "found": obs > 0,
                ("next", "observation"): obs + 1,
                ("next", "reward"): -obs[..., :1, 0],
                ("next", "done"): done[..., None],
                ("collector", "traj_ids"): traj,
            },
            batch_size=[rows, steps],
        )
        batches.append(batch.reshape(*batch_shape, steps))
    return batches


def _reference(batches):
    """Frame by frame, in plain python: after each batch, the complete episodes so far (lists
    of ``"frame"`` numbers, in order of completion) and the number of pending frames."""
    pending, complete = {}, []
    for batch in batches:
        steps = batch.shape[-1]
        ids = batch["collector", "traj_ids"].reshape(-1).tolist()
        done = batch["next", "done"].reshape(-1).tolist()
        frames = batch["frame"].reshape(-1).tolist()
        for row in range(len(ids) // steps):
            kept = [i for i in range(row * steps, (row + 1) * steps) if ids[i] >= 0]
            for k, i in enumerate(kept):
                pending.setdefault(ids[i], []).append(frames[i])
                run_ends = k == len(kept) - 1 or ids[kept[k + 1]] != ids[i]
                if run_ends and done[i]:
                    complete.append(pending.pop(ids[i]))
        yield list(complete), sum(map(len, pending.values()))


def _split_reference(stream, episodes, traj_key=("collector", "traj_ids")):
    """torchrl's own layout: ``split_trajectories`` of the episodes' frames, concatenated."""
    frames = torch.cat([stream[torch.tensor(ep)] for ep in episodes])
    return split_trajectories(frames, trajectory_key=traj_key)


def _assert_identical(actual, expected):
    """Same structure (keys in order, nested batch sizes, device), dtypes, layout and values."""
    assert type(actual) is type(expected)
    assert actual.batch_size == expected.batch_size and actual.device == expected.device
    assert list(actual.keys(True)) == list(expected.keys(True))
    for key in expected.keys(True):
        a, e = actual.get(key), expected.get(key)
        if isinstance(e, TensorDictBase):
            assert a.batch_size == e.batch_size, key
            continue
        assert (a.dtype, a.shape, a.is_contiguous()) == (e.dtype, e.shape, e.is_contiguous()), key
        torch.testing.assert_close(a, e, rtol=0, atol=0, equal_nan=True, msg=str(key))


def _add_and_check_counts(assembler, batch, complete: int, pending: int) -> None:
    """Add ``batch``; the assembler must then hold the reference's counts."""
    assembler.add(batch)
    assert (assembler.num_complete, assembler.num_pending_frames) == (complete, pending)


@pytest.mark.parametrize("seed", range(6))
def test_matches_frame_by_frame_reference_and_split_trajectories(seed):
    batches = _random_batches(seed)
    stream = torch.cat([b.reshape(-1) for b in batches])  # "frame" n is row n
    rng = random.Random(seed)
    assembler, popped = EpisodeAssembler(), 0
    for batch, (complete, pending) in zip(batches, _reference(batches), strict=True):
        _add_and_check_counts(assembler, batch, len(complete) - popped, pending)
        if assembler.num_complete and rng.random() < 0.6:
            n = rng.randint(1, assembler.num_complete)
            episodes = assembler.pop(n)
            assert _unpad(episodes) == complete[popped : popped + n]
            _assert_identical(episodes, _split_reference(stream, complete[popped : popped + n]))
            popped += n
    # the streams hold what the test is about: invalid frames, episodes over 3+ batches
    assert (stream["collector", "traj_ids"] < 0).any()
    per_batch = stream.numel() // len(batches)
    assert any(ep[-1] // per_batch - ep[0] // per_batch >= 2 for ep in complete[:popped])
    assert popped >= 10


@pytest.mark.parametrize("seed", range(4))
def test_ids_that_come_back_start_new_episodes_as_in_the_reference(seed):
    # not what torchrl's shared id pool does, but the rule stays the same: an episode ends
    # where a run of its id within a row ends on a done frame
    batches = _random_batches(seed, ids=4)
    assembler, popped = EpisodeAssembler(), 0
    for batch, (complete, pending) in zip(batches, _reference(batches), strict=True):
        _add_and_check_counts(assembler, batch, len(complete) - popped, pending)
        if assembler.num_complete:
            assert _unpad(assembler.pop(1)) == complete[popped : popped + 1]
            popped += 1
    assert popped >= 10


def test_one_dimensional_and_flat_batches_give_the_same_episodes():
    batches = _random_batches(7, batch_shape=(4,), steps=5)
    nested, flat = EpisodeAssembler(), EpisodeAssembler()
    for batch in batches:
        nested.add(batch)
        for row in batch.unbind(0):  # the rows one by one, as [T] batches
            flat.add(row)
    assert nested.num_complete == flat.num_complete > 0
    assert nested.num_pending_frames == flat.num_pending_frames
    n = nested.num_complete
    _assert_identical(nested.pop(n), flat.pop(n))


def test_real_collector_batches_match_split_trajectories():
    env = SerialEnv(2, _CountingEnv)
    actor = make_dspg_actor(env.observation_spec, env.action_spec)
    collector = Collector(env, actor, frames_per_batch=2 * FRAMES, total_frames=64, **_QUIET)
    batches = [batch.clone() for batch in collector]
    collector.shutdown()
    stream = torch.cat([b.reshape(-1) for b in batches])
    # every frame's (episode, step) from the observation: rows of one episode, in step order
    key = stream["observation"][:, 1] * 1000 + stream["observation"][:, 0]
    assembler = EpisodeAssembler()
    for batch in batches:
        assembler.add(batch)
    n = assembler.num_complete
    assert n >= 8
    expected_ids = []
    for batch in batches:  # episodes complete in order of their done frames in the batches
        ids, done = batch["collector", "traj_ids"].reshape(-1), batch["next", "done"].reshape(-1)
        expected_ids += ids[done].tolist()
    episodes = [
        torch.nonzero(stream["collector", "traj_ids"] == i).squeeze(-1) for i in expected_ids[:n]
    ]
    episodes = [ep[key[ep].argsort()].tolist() for ep in episodes]
    _assert_identical(assembler.pop(n), _split_reference(stream, episodes))


@pytest.mark.parametrize("invalid", [False, True])
def test_kept_and_returned_frames_do_not_alias_the_batches(invalid):
    batches = _random_batches(3, invalid=invalid)
    stream = torch.cat([b.reshape(-1) for b in batches])  # copies, made before any reuse
    reference = list(_reference(batches))
    buffer = batches[0].clone()  # a collector reusing one output buffer
    assembler, popped = EpisodeAssembler(), 0
    for batch, (complete, _) in zip(batches, reference, strict=True):
        buffer.update_(batch)
        assembler.add(buffer)
        if assembler.num_complete >= 2:
            episodes = assembler.pop(2)
            _assert_identical(episodes, _split_reference(stream, complete[popped : popped + 2]))
            episodes.apply_(lambda x: x.zero_())  # writing to the result leaves the rest alone
            popped += 2
    assert popped >= 6


def test_changed_batch_entries_raise():
    first, second = _random_batches(0, num_batches=2)
    assembler = EpisodeAssembler()
    assembler.add(first)
    with pytest.raises(KeyError, match="entries changed"):
        assembler.add(second.exclude("found"))


def test_custom_trajectory_key_puts_the_mask_next_to_it():
    (batch,) = _random_batches(1, num_batches=1, steps=40)
    ((complete, _),) = _reference([batch])
    batch = batch.clone().rename_key_(("collector", "traj_ids"), "traj").exclude("collector")
    assembler = EpisodeAssembler(traj_key="traj")
    assembler.add(batch)
    assert assembler.num_complete == len(complete) >= 2
    episodes = assembler.pop(2)
    assert "mask" in episodes.keys() and "collector" not in episodes.keys()
    _assert_identical(episodes, _split_reference(batch.reshape(-1), complete[:2], traj_key="traj"))


def test_tally_agrees_with_the_assembled_episodes():
    """``EpisodeTally`` (running sums by trajectory id) and ``EpisodeAssembler`` (whole
    episodes) give the same returns, lengths and successes, batch by batch, on real env
    batches that cut episodes; a batch in which nothing ends gives NaN means."""
    env = make_env("random", "analytic", seed=3, batch_size=4, gain=1.5, max_steps=40)
    collector = Collector(env, fixed_mix_policy(0.5), frames_per_batch=4 * 7, total_frames=4 * 7 * 30,
                          **_QUIET)
    tally, assembler = EpisodeTally(), EpisodeAssembler()
    compared, empty = 0, 0
    for batch in collector:
        got = tally.add(batch)
        assembler.add(batch)
        if assembler.num_complete == 0:
            assert got["episodes"] == 0 and math.isnan(got["return_mean"])
            empty += 1
            continue
        episodes = assembler.pop(assembler.num_complete)
        mask = episodes["collector", "mask"]
        last = mask.sum(-1) - 1
        rows = torch.arange(len(last))
        assert got["episodes"] == len(last)
        assert got["return_mean"] == pytest.approx(float(torch.where(mask, episodes["next", "reward"][..., 0],
                                                                     0.0).sum(-1).double().mean()), rel=1e-6)
        assert got["length_mean"] == pytest.approx(float((last + 1).double().mean()))
        assert got["success_rate"] == pytest.approx(float(episodes["next", "success"][rows, last, 0].double().mean()))
        compared += 1
    collector.shutdown()
    assert compared >= 5 and empty >= 1


@pytest.mark.parametrize("seed", range(3))
def test_an_assembler_saved_and_loaded_mid_stream_continues_exactly(tmp_path, seed):
    """Through a real ``torchrl.checkpoint`` archive: an assembler saved after some batches
    (pending episodes, complete ones not popped yet) and loaded into a fresh one gives, on
    the rest of the stream, exactly the episodes the original gives."""
    from torchrl.checkpoint import Checkpoint

    batches = _random_batches(seed)
    original, cut = EpisodeAssembler(), 5 + seed
    for batch in batches[:cut]:
        original.add(batch)
    original.pop(1)
    assert original.num_pending_frames and original.num_complete
    Checkpoint(format="archive", assembler=original).save(tmp_path / "a.ckpt")
    loaded = EpisodeAssembler()
    Checkpoint(format="archive", assembler=loaded).load(tmp_path / "a.ckpt")
    for batch in batches[cut:]:
        original.add(batch)
        loaded.add(batch)
        assert (loaded.num_complete, loaded.num_pending_frames) == (original.num_complete,
                                                                    original.num_pending_frames)
        if original.num_complete:
            n = original.num_complete
            _assert_identical(loaded.pop(n), original.pop(n))


def test_a_tally_saved_and_loaded_carries_its_running_returns(tmp_path):
    from torchrl.checkpoint import Checkpoint

    batches = _random_batches(1, invalid=False)
    for batch in batches:
        batch["next", "success"] = batch["next", "done"]
        batch["next", "cycle"] = batch["frame"][..., None]
    original = EpisodeTally()
    for batch in batches[:4]:
        original.add(batch)
    assert original.state_dict()["ids"]  # episodes running across the cut
    Checkpoint(format="archive", tally=original).save(tmp_path / "t.ckpt")
    loaded = EpisodeTally()
    Checkpoint(format="archive", tally=loaded).load(tmp_path / "t.ckpt")
    for batch in batches[4:]:
        assert loaded.add(batch) == pytest.approx(original.add(batch), rel=0, abs=0, nan_ok=True)
