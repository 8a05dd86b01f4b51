"""What a checkpoint holds so that the run resumed from it is the run it continues.

At an epoch's end the next epoch depends on more than weights and optimiser: the collector's
env (every robot's pose, lag and latency queues, per-robot random streams, the episode in
progress), the carrier the collector steps from, its trajectory-id pool and frame count, the
partial episodes the learner's bookkeeping holds (``EpisodeAssembler`` or ``EpisodeTally``),
and the global RNG (saved by every checkpoint as ``rng``). ``Collection`` saves and restores
all of it as the checkpoint component ``collection``, so that with one local worker and a
fixed seed a run resumed at any epoch ends bit-identical to the run never stopped.

With two or more workers (``MultiSyncCollector``, Ray) the envs live in other processes and
are not captured: such a run resumes with the checkpoint's weights, optimiser, schedule and
RNG, and its collector seeded from ``(seed, epoch)`` (``vbc_trl.runs.session.start_collector``),
so it goes on with fresh streams and new episodes. Nor is a rendered run's: its PyBullet
scenes have no state as data.

The env is saved as its servo loop's state (``vbc_trl.control.loop.ServoLoop.state_dict``):
its arrays as plain tensors under ``world``, its few scalars as JSON text in
``world_scalars`` (UTF-8 bytes in a uint8 tensor). Reading them back runs nothing: every
tensor's type and dtype, the JSON's size and nesting, and then every entry's name, dtype,
shape and bounds against the live loop (``vbc_trl.sim.state``) are checked before the loop
changes; a state that does not fit is a ``ValueError`` naming the entry, which
``vbc_trl.rl.checkpoint`` reports as a ``CheckpointDamaged`` naming the file. Evaluation and
export never read this component.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector

from ..sim.state import merge_robots, select_robots
from .checkpoint import restore_collection

#: The dtypes of the loop state's arrays, as numpy and torch name them.
_DTYPES = {torch.float64: np.float64, torch.int64: np.int64, torch.bool: np.bool_}
#: The longest ``world_scalars`` JSON text read (the loop writes a few dozen bytes).
MAX_SCALARS_BYTES = 4096


def captures_collection(collector) -> bool:
    """Whether ``Collection`` can capture the state of ``collector``: a single in-process
    ``Collector`` whose env's simulator has a state as data (analytic features)."""
    sim = getattr(collector.env, "sim", None) if isinstance(collector, Collector) else None
    return sim is not None and sim.capturable


def world_tensors(state: dict) -> dict:
    """A loop's state (``ServoLoop.state_dict``) as the checkpoint holds it: ``world``, its
    arrays as tensors by name, and ``world_scalars``, the JSON text of its scalars."""
    arrays = {name: torch.from_numpy(value.copy()) for name, value in state.items() if isinstance(value, np.ndarray)}
    scalars = {name: value for name, value in state.items() if not isinstance(value, np.ndarray)}
    text = json.dumps(scalars, sort_keys=True, allow_nan=False).encode()
    return {"world": arrays, "world_scalars": torch.frombuffer(bytearray(text), dtype=torch.uint8)}


def world_state(world, scalars) -> dict:
    """The loop state that ``world_tensors`` wrote, from what a checkpoint read back; raises
    ``ValueError`` naming the entry for anything but tensors of the loop's dtypes and a
    short flat JSON object of scalars. The entries are checked against the live loop by
    ``ServoLoop.load_state_dict``."""
    if not isinstance(world, Mapping):
        old = isinstance(world, torch.Tensor) and world.dtype == torch.uint8
        raise ValueError("collection entry 'world' is a uint8 tensor, an older vbc-trl's pickle of the env, which "
                         "is no longer read: resume from a checkpoint of this version" if old else
                         f"collection entry 'world' is a {type(world).__name__}: must be a mapping of names to tensors")
    state = {}
    for name, tensor in world.items():
        where = f"collection entry 'world/{str(name)[:80]}'"
        if not isinstance(name, str) or not isinstance(tensor, torch.Tensor) or tensor.dtype not in _DTYPES:
            kind = f"a {tensor.dtype} tensor" if isinstance(tensor, torch.Tensor) else f"a {type(tensor).__name__}"
            raise ValueError(f"{where} is {kind}: must be a float64, int64 or bool tensor under a name")
        state[name] = tensor.detach().cpu().numpy().astype(_DTYPES[tensor.dtype], copy=True)
    for name, value in _scalars(scalars).items():
        if name in state:
            raise ValueError(f"collection entry 'world_scalars' names {name[:80]!r}, an array of 'world' too")
        state[name] = value
    return state


def _scalars(scalars) -> dict:
    where = "collection entry 'world_scalars'"
    if not isinstance(scalars, torch.Tensor) or scalars.dtype != torch.uint8 or scalars.ndim != 1:
        raise ValueError(f"{where} must be a 1-D uint8 tensor of JSON text")
    if scalars.numel() > MAX_SCALARS_BYTES:
        raise ValueError(f"{where} holds {scalars.numel()} bytes: at most {MAX_SCALARS_BYTES} are read")

    def refuse_constant(name):
        raise ValueError(f"{where} holds {name}: only finite numbers are allowed")

    try:
        value = json.loads(scalars.numpy().tobytes().decode("utf-8"), parse_constant=refuse_constant)
    except RecursionError:
        raise ValueError(f"{where} nests too deep: must be a flat JSON object of scalars") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{where} is not JSON text: {err}") from None
    if not isinstance(value, dict) or any(isinstance(v, (dict, list)) for v in value.values()):
        raise ValueError(f"{where} must be a flat JSON object of scalars")
    return value


class Collection:
    """The ``collection`` component of a checkpoint (``state_dict``/``load_state_dict``):
    ``collector``'s env, carrier, trajectory pool and counters, and ``bookkeeping``'s state
    (an ``EpisodeAssembler`` or ``EpisodeTally``).

    In a job of ``num_seeds`` seeds, a seed's collection is its robots ``rows`` of the env
    and of the carrier (``vbc_trl.sim.state.select_robots``) and its share of the frames: the
    collection of a one-seed run, which resumes that seed alone."""

    def __init__(self, collector: Collector, bookkeeping, rows=None, num_seeds: int = 1) -> None:
        self.collector, self.bookkeeping = collector, bookkeeping
        self.rows, self.num_seeds = (None if rows is None else np.asarray(rows, dtype=np.int64)), int(num_seeds)

    def state_dict(self) -> dict:
        c = self.collector
        world, carrier = c.env.loop.state_dict(), c._carrier
        if self.rows is not None:
            world, carrier = select_robots(world, self.rows), carrier[torch.from_numpy(self.rows)]
        return {
            **world_tensors(world),
            "carrier": carrier.to_dict(),
            "traj_pool": c._traj_pool.state_dict(),
            "frames": int(c._frames) // self.num_seeds,
            "iter": int(c._iter),
            "bookkeeping": self.bookkeeping.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        if not isinstance(state, Mapping):
            raise ValueError(f"the collection component is a {type(state).__name__}: must be a mapping")
        if self.rows is not None:
            raise ValueError("a seed's collection resumes as a one-seed run's")
        c = self.collector
        c.env.loop.load_state_dict(world_state(state.get("world"), state.get("world_scalars")))
        c._carrier = TensorDict(state["carrier"], batch_size=c._carrier.batch_size, device=c._carrier.device)
        c._traj_pool.load_state_dict(state["traj_pool"])
        c._frames, c._iter = int(state["frames"]), int(state["iter"])
        self.bookkeeping.load_state_dict(state["bookkeeping"])


def continue_collection(cfg, collector, bookkeeping) -> dict:
    """The parts a run's checkpoints hold for its collection: ``{"collection": Collection}``
    when ``captures_collection(collector)``, else none. With ``cfg.resume`` (a checkpoint that
    holds them), the collector, the bookkeeping and the global RNG are taken up from it."""
    return seed_collections(collector, [bookkeeping], [cfg["resume"]] if cfg["resume"] else [])[0]


def seed_collections(collector, bookkeepings, resumed=()) -> list[dict]:
    """The ``collection`` part of each seed's checkpoints in a job whose collector's env
    holds the seeds' robots in equal groups, in order (a one-seed run's ``Collection``; a
    seed's rows of the env otherwise), none when ``captures_collection(collector)`` is false.
    ``resumed``: each seed's checkpoint, whose collection states are taken up (merged into
    the one env for several seeds: ``restore_seed_collections``)."""
    if not captures_collection(collector):
        return [{} for _ in bookkeepings]
    S = len(bookkeepings)
    if S == 1:
        collections = [Collection(collector, bookkeepings[0])]
        if resumed:
            restore_collection(resumed[0], collections[0])
    else:
        per_seed = collector.env.batch_size[0] // S
        collections = [Collection(collector, tally, rows=np.arange(k * per_seed, (k + 1) * per_seed), num_seeds=S)
                       for k, tally in enumerate(bookkeepings)]
        if resumed:
            restore_seed_collections(resumed, collections)
    return [{"collection": collection} for collection in collections]


class _Held:
    """Receives a checkpoint's ``collection`` state as it is read."""

    state: object = None

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state) -> None:
        self.state = state


def restore_seed_collections(paths, collections) -> None:
    """Take up the collection states of a job's seeds (``paths``, their checkpoints, in the
    seeds' order) into the one collector they share: each seed's robots into its rows of the
    env, the carriers joined in order, the frames summed, the trajectory pool and counters of
    the first (the job's), each seed's bookkeeping. A state that does not fit is a
    ``CheckpointDamaged`` naming its file."""
    from ..store.checkpoint_archive import CheckpointDamaged

    c = collections[0].collector
    world, carriers, states = c.env.loop.state_dict(), [], []
    for path, collection in zip(paths, collections, strict=True):
        held = _Held()
        restore_collection(path, held)
        try:
            if not isinstance(held.state, Mapping):
                raise ValueError(f"the collection component is a {type(held.state).__name__}: must be a mapping")
            own = world_state(held.state.get("world"), held.state.get("world_scalars"))
            world = merge_robots({**world, **{k: v for k, v in own.items() if not isinstance(v, np.ndarray)}},
                                 collection.rows, own)
            carriers.append(TensorDict(held.state["carrier"], batch_size=[len(collection.rows)]))
        except (ValueError, KeyError, TypeError, RuntimeError) as err:
            raise CheckpointDamaged(f"checkpoint {str(path)!r}: its collection does not fit the job's: {err}") from None
        states.append(held.state)
    try:
        c.env.loop.load_state_dict(world)
    except ValueError as err:
        raise CheckpointDamaged(f"checkpoint {str(paths[0])!r}: its seeds' collections do not fit together: {err}") \
            from None
    c._carrier = torch.cat(carriers).to(c._carrier.device)
    c._traj_pool.load_state_dict(states[0]["traj_pool"])
    c._frames, c._iter = sum(int(state["frames"]) for state in states), int(states[0]["iter"])
    for collection, state in zip(collections, states, strict=True):
        collection.bookkeeping.load_state_dict(state["bookkeeping"])
