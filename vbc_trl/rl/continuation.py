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
RNG, and its collector seeded from ``(seed, epoch)`` (``vbc_trl.session.start_collector``),
so it goes on with fresh streams and new episodes.

The env is saved as a pickle of its servo loop (numpy and ``vbc_trl`` objects only; PyBullet
scenes are not picklable, so a rendered run is refused). ``_WorldUnpickler`` admits only the
names of numpy and of ``vbc_trl``; as with any checkpoint, resume runs you trust. Evaluation
and export never read this component.
"""

from __future__ import annotations

import io
import pickle

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector

from .checkpoint import restore_collection

#: The modules whose names a saved world may hold.
_WORLD_MODULES = ("numpy", "vbc_trl", "collections")


class _WorldUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if module.split(".")[0] not in _WORLD_MODULES:
            raise pickle.UnpicklingError(f"the saved collector state names {module}.{name}, "
                                         f"which is not in {', '.join(_WORLD_MODULES)}")
        return super().find_class(module, name)


def captures_collection(collector) -> bool:
    """Whether ``Collection`` can capture the state of ``collector``: a single in-process
    ``Collector`` whose env pickles (analytic features)."""
    return isinstance(collector, Collector) and getattr(collector.env, "sim", None) is not None \
        and collector.env.config.features == "analytic"


class Collection:
    """The ``collection`` component of a checkpoint (``state_dict``/``load_state_dict``):
    ``collector``'s env, carrier, trajectory pool and counters, and ``bookkeeping``'s state
    (an ``EpisodeAssembler`` or ``EpisodeTally``)."""

    def __init__(self, collector: Collector, bookkeeping) -> None:
        self.collector, self.bookkeeping = collector, bookkeeping

    def state_dict(self) -> dict:
        c = self.collector
        world = pickle.dumps(c.env.loop, protocol=pickle.HIGHEST_PROTOCOL)
        return {
            "world": torch.frombuffer(bytearray(world), dtype=torch.uint8),
            "carrier": c._carrier.to_dict(),
            "traj_pool": c._traj_pool.state_dict(),
            "frames": int(c._frames),
            "iter": int(c._iter),
            "bookkeeping": self.bookkeeping.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        c = self.collector
        env = c.env
        env.loop.close()
        env.loop = _WorldUnpickler(io.BytesIO(state["world"].numpy().tobytes())).load()
        env.sim = env.loop.sim
        c._carrier = TensorDict(state["carrier"], batch_size=c._carrier.batch_size, device=c._carrier.device)
        c._traj_pool.load_state_dict(state["traj_pool"])
        c._frames, c._iter = int(state["frames"]), int(state["iter"])
        self.bookkeeping.load_state_dict(state["bookkeeping"])


def continue_collection(cfg, collector, bookkeeping) -> dict:
    """The parts a run's checkpoints hold for its collection: ``{"collection": Collection}``
    when ``captures_collection(collector)``, else none. With ``cfg.resume`` (a checkpoint that
    holds them), the collector, the bookkeeping and the global RNG are taken up from it."""
    if not captures_collection(collector):
        return {}
    collection = Collection(collector, bookkeeping)
    if cfg["resume"]:
        restore_collection(cfg["resume"], collection)
    return {"collection": collection}
