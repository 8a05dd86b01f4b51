"""Reassemble complete episodes from fixed-size collector batches.

DSPG (eq. 11) weights every step by its reward-to-go up to the end of the episode, so it
needs whole episodes, while ``Collector`` and ``MultiSyncCollector`` yield a fixed number of
frames that cut episodes at batch boundaries. :class:`EpisodeAssembler` keeps the unfinished
tail of each episode until its continuation arrives and releases only done-terminated
episodes, padded to ``[n, T_max]`` for :class:`vbc_trl.rl.loss.DSPGLoss`.

Episodes are matched by ``("collector", "traj_ids")``. In torchrl 0.15 these ids come from a
single trajectory pool shared (through shared memory) by all workers of a multi-process
collector, so an id names one episode across workers and across batches. Two collector
options break that: ``split_trajs=True`` (``MultiSyncCollector`` then shifts the ids of each
batch) and ``reset_at_each_iter=True`` (cut episodes get a new id and their old tail never
completes). Frames marked invalid by a preempted worker (id ``-1``) are dropped.
:class:`EpisodeTally` keeps only the running returns, for learners that train on the batches.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

_RUNNING = np.iinfo(np.int64).max  # sort key of the frames of episodes still running
_NUMPY_DTYPES = frozenset(
    {
        torch.bool,
        torch.uint8,
        torch.int8,
        torch.int16,
        torch.int32,
        torch.int64,
        torch.float16,
        torch.float32,
        torch.float64,
    }
)


class EpisodeAssembler:
    """Buffers collector batches and hands out complete episodes, oldest first.

    Feed every collector batch once to :meth:`add`; take episodes with :meth:`pop`. Each
    frame ends up in exactly one returned episode once its episode is done; frames of
    episodes still running stay pending.

    Kept frames are copies, stored per entry as ``[frames, ...]`` chunks whose rows are
    numbered in arrival order (row 0 is the zero padding); the bookkeeping is done on row
    numbers, so :meth:`add` and :meth:`pop` cost a few tensor operations per entry, however
    many episodes a batch holds.

    Args:
        traj_key: the trajectory-id entry. Defaults to ``("collector", "traj_ids")``.
        done_key: the end-of-episode entry. Defaults to ``("next", "done")``.
    """

    def __init__(
        self,
        *,
        traj_key: NestedKey = ("collector", "traj_ids"),
        done_key: NestedKey = ("next", "done"),
    ) -> None:
        self.traj_key = traj_key
        self.done_key = done_key
        # where split_trajectories puts its mask: next to the trajectory ids
        self._mask_key = traj_key[:-1] + ("mask",) if isinstance(traj_key, tuple) else "mask"
        self._keys: list[NestedKey] = []  # the entries, in the first batch's order
        self._chunks: list[list[torch.Tensor]] = []  # per entry, chunks of rows
        self._device: torch.device | None = None
        self._num_rows = 0
        empty = np.empty(0, dtype=np.int64)
        # running episodes: their rows in arrival order (time order per episode), and ids
        self._pending_rows, self._pending_ids = empty, empty
        # complete episodes: their rows, concatenated in order of completion, and lengths
        self._complete_rows, self._complete_lengths = empty, []

    @property
    def num_complete(self) -> int:
        """Number of complete episodes ready to :meth:`pop`."""
        return len(self._complete_lengths)

    @property
    def num_pending_frames(self) -> int:
        """Number of frames held back because their episode is still running."""
        return self._pending_rows.size

    def add(self, batch: TensorDictBase) -> None:
        """Add a collector batch shaped ``[T]`` or ``[*B, T]`` (time last, as collectors yield)."""
        for key in (self.traj_key, self.done_key):
            if batch.get(key, None) is None:
                raise KeyError(
                    f"collector batch has no key {key!r}: use a torchrl collector with "
                    "track_traj_ids=True (the default), which writes it"
                )
        traj_ids = batch.get(self.traj_key).reshape(-1).cpu().numpy()
        valid = np.flatnonzero(traj_ids >= 0)
        if valid.size == 0:
            return
        ids = traj_ids[valid].astype(np.int64)
        ends = batch.get(self.done_key).reshape(traj_ids.size, -1).any(-1).cpu().numpy()[valid]
        # a segment is a run of one id within a row (invalid frames left out); an episode is
        # done when one of its segments ends on a done frame
        row = valid // batch.shape[-1]
        last = np.ones(valid.size, dtype=bool)
        last[:-1] = (ids[1:] != ids[:-1]) | (row[1:] != row[:-1])
        closes = last & ends
        self._store(batch, None if valid.size == traj_ids.size else valid)

        # pending frames first, then the batch's: arrival order
        new_rows = np.arange(self._num_rows - valid.size, self._num_rows)
        rows = np.concatenate([self._pending_rows, new_rows])
        ids = np.concatenate([self._pending_ids, ids])
        closes = np.concatenate([np.zeros(self._pending_rows.size, dtype=bool), closes])
        # episodes: frames of one id in arrival order (stable sort), cut after closing frames
        order = np.argsort(ids, kind="stable")
        ids_sorted, closes_sorted = ids[order], closes[order]
        starts = np.ones(order.size, dtype=bool)
        starts[1:] = (ids_sorted[1:] != ids_sorted[:-1]) | closes_sorted[:-1]
        episode = np.cumsum(starts) - 1
        # sort key of a frame: the arrival index of its episode's closing frame
        closing_at = np.full(episode[-1] + 1, _RUNNING, dtype=np.int64)
        closing_at[episode[closes_sorted]] = order[closes_sorted]
        key = np.empty(order.size, dtype=np.int64)
        key[order] = closing_at[episode]
        # complete episodes in order of completion, then the running ones' frames as they came
        regroup = np.argsort(key, kind="stable")
        num_done = int(np.count_nonzero(key != _RUNNING))
        done_keys = key[regroup[:num_done]]
        if num_done:
            cuts = np.flatnonzero(done_keys[1:] != done_keys[:-1]) + 1
            bounds = np.concatenate([[0], cuts, [num_done]])
            self._complete_lengths += np.diff(bounds).tolist()
            self._complete_rows = np.concatenate([self._complete_rows, rows[regroup[:num_done]]])
        self._pending_rows = rows[regroup[num_done:]]
        self._pending_ids = ids[regroup[num_done:]]

    def state_dict(self) -> dict:
        """What the assembler holds (pending and complete episodes' frames, and their
        bookkeeping), as tensors and JSON values, so that a resumed run continues it exactly."""
        return {
            "keys": [list(key) if isinstance(key, tuple) else key for key in self._keys],
            "rows": {str(i): _cat(chunks) for i, chunks in enumerate(self._chunks)},
            "device": None if self._device is None else str(self._device),
            "num_rows": self._num_rows,
            "pending_rows": torch.from_numpy(self._pending_rows.copy()),
            "pending_ids": torch.from_numpy(self._pending_ids.copy()),
            "complete_rows": torch.from_numpy(self._complete_rows.copy()),
            "complete_lengths": list(self._complete_lengths),
        }

    def load_state_dict(self, state: dict) -> None:
        """Take up the frames and bookkeeping of ``state_dict``."""
        self._keys = [tuple(key) if isinstance(key, list) else key for key in state["keys"]]
        self._chunks = [[state["rows"][str(i)].clone()] for i in range(len(self._keys))]
        self._device = None if state["device"] is None else torch.device(state["device"])
        self._num_rows = int(state["num_rows"])
        self._pending_rows = state["pending_rows"].numpy().astype(np.int64)
        self._pending_ids = state["pending_ids"].numpy().astype(np.int64)
        self._complete_rows = state["complete_rows"].numpy().astype(np.int64)
        self._complete_lengths = [int(n) for n in state["complete_lengths"]]

    def _store(self, batch: TensorDictBase, valid: np.ndarray | None) -> None:
        """Append copies of the batch's frames (all of them, or the ``valid`` ones) as rows."""
        entries = dict(batch.items(include_nested=True, leaves_only=True))
        for key, value in entries.items():
            if not isinstance(value, torch.Tensor):
                raise TypeError(f"collector batch entry {key!r} is not a tensor")
        if not self._keys:
            self._keys = list(entries)
            self._device = batch.device
            # row 0: the zero padding of popped episodes
            self._chunks = [
                [torch.zeros_like(v.reshape(-1, *v.shape[batch.ndim :])[:1])]
                for v in entries.values()
            ]
            self._num_rows = 1
        elif entries.keys() != set(self._keys):
            raise KeyError(
                f"collector batch entries changed: got {sorted(map(str, entries))}, "
                f"expected {sorted(map(str, self._keys))}"
            )
        for key, chunks in zip(self._keys, self._chunks, strict=True):
            value = entries[key]
            # copies: the kept frames never alias a buffer the collector reuses
            chunks.append(_take(value.reshape(-1, *value.shape[batch.ndim :]), valid))
        self._num_rows += int(batch.numel() if valid is None else valid.size)

    def pop(self, n: int) -> TensorDictBase:
        """Remove the ``n`` oldest complete episodes and return them padded to ``[n, T_max]``.

        The result is laid out by :func:`~torchrl.collectors.utils.split_trajectories`: a mask
        next to ``traj_key`` (``("collector", "mask")`` by default) is ``True`` on real steps,
        and padded values are zeros.
        """
        if not 1 <= n <= self.num_complete:
            raise ValueError(
                f"cannot pop {n} episodes: {self.num_complete} complete episodes available"
            )
        lengths = np.asarray(self._complete_lengths[:n])
        mask = np.arange(lengths.max()) < lengths[:, None]
        index = np.zeros(mask.shape, dtype=np.int64)  # row 0: the padding
        index[mask] = self._complete_rows[: mask.sum()]
        self._complete_rows = self._complete_rows[mask.sum() :]
        del self._complete_lengths[:n]
        # the rows still needed, renumbered from 1 in the same order
        keep = np.zeros(self._num_rows, dtype=bool)
        keep[[0]] = True
        keep[self._pending_rows] = True
        keep[self._complete_rows] = True
        renumber = np.cumsum(keep) - 1
        self._pending_rows = renumber[self._pending_rows]
        self._complete_rows = renumber[self._complete_rows]
        self._num_rows = int(renumber[-1]) + 1

        gather, kept = index.reshape(-1), np.flatnonzero(keep)
        episodes = {}
        for key, chunks in zip(self._keys, self._chunks, strict=True):
            rows = _cat(chunks)
            episodes[key] = _take(rows, gather).view(*mask.shape, *rows.shape[1:])
            chunks[:] = [_take(rows, kept)]
        out = TensorDict(_nest(episodes), batch_size=mask.shape, device=self._device)
        out.set(self._mask_key, torch.from_numpy(mask).to(out.device or "cpu"))
        return out


def _numpy(value: torch.Tensor) -> bool:
    """Whether ``value`` is copied through numpy (see :func:`_take`)."""
    return value.device.type == "cpu" and value.dtype in _NUMPY_DTYPES and not value.requires_grad


def _take(rows: torch.Tensor, index: np.ndarray | None = None) -> torch.Tensor:
    """A contiguous copy of ``rows[index]`` (of all rows if ``index`` is None).

    On the CPU this goes through numpy, single-threaded: above 32k elements torch copies and
    gathers on all its threads, and a thread that has to wait for a core busy with other work
    (the collector's workers) turns microseconds into milliseconds.
    """
    if _numpy(rows):
        array = rows.numpy()
        return torch.from_numpy(array.copy() if index is None else np.take(array, index, axis=0))
    if index is None:
        return rows.clone(memory_format=torch.contiguous_format)
    return rows.index_select(0, torch.from_numpy(index).to(rows.device))


def _cat(chunks: list[torch.Tensor]) -> torch.Tensor:
    """``torch.cat(chunks)``, on the CPU through numpy as in :func:`_take`; no copy of one chunk."""
    if len(chunks) == 1:
        return chunks[0]
    if all(_numpy(chunk) for chunk in chunks):
        return torch.from_numpy(np.concatenate([chunk.numpy() for chunk in chunks]))
    return torch.cat(chunks)


def _nest(entries: dict[NestedKey, torch.Tensor]) -> dict:
    """``{("next", "done"): x}`` as ``{"next": {"done": x}}``, in the same order."""
    nested: dict = {}
    for key, value in entries.items():
        *parents, name = (key,) if isinstance(key, str) else key
        level = nested
        for parent in parents:
            level = level.setdefault(parent, {})
        level[name] = value
    return nested


class EpisodeTally:
    """The undiscounted return, length and success of the episodes that end in each collector
    batch, for learners that train on the batches themselves (REINFORCE, PPO). The running
    return of an episode still going is carried to the next batch, by its trajectory id
    (``("collector", "traj_ids")``, as :class:`EpisodeAssembler` matches them); invalid
    frames (id ``-1``) are left out."""

    def __init__(self) -> None:
        self._running: dict[int, float] = {}

    def state_dict(self) -> dict:
        """The running returns, by trajectory id, so that a resumed run carries them on."""
        return {"ids": list(self._running), "returns": list(self._running.values())}

    def load_state_dict(self, state: dict) -> None:
        self._running = {int(i): float(r) for i, r in zip(state["ids"], state["returns"], strict=True)}

    def add(self, batch: TensorDictBase) -> dict:
        """``{episodes, return_mean, success_rate, length_mean}`` of the episodes that ended
        in ``batch`` (the means NaN when none did)."""
        ids = batch.get(("collector", "traj_ids")).reshape(-1).numpy()
        reward = batch.get(("next", "reward")).reshape(-1).double().numpy()
        done = batch.get(("next", "done")).reshape(-1).numpy()
        valid = ids >= 0
        unique, inverse = np.unique(ids[valid], return_inverse=True)
        sums = np.bincount(inverse, weights=reward[valid], minlength=len(unique))
        for traj, total in zip(unique.tolist(), sums.tolist(), strict=True):
            self._running[traj] = self._running.get(traj, 0.0) + total
        ended = valid & done
        returns = np.array([self._running.pop(traj) for traj in ids[ended].tolist()])
        count = int(ended.sum())
        if count == 0:
            return {"episodes": 0, "return_mean": math.nan, "success_rate": math.nan, "length_mean": math.nan}
        success = batch.get(("next", "success")).reshape(-1).numpy()[ended]
        length = batch.get(("next", "cycle")).reshape(-1).double().numpy()[ended]
        return {"episodes": count, "return_mean": float(returns.mean()),
                "success_rate": float(success.mean()), "length_mean": float(length.mean())}
