"""The typed schema of the training recipes' configs: one dataclass per group, one top level
per learner (``SCHEMAS``), each field typed and documented in a line.

``register()`` stores each top level in Hydra's ``ConfigStore`` as ``base_<learner>``; the
recipe's YAML file names it first in its defaults list, so that Hydra composes the YAML
files onto it and refuses, naming the key, a value of the wrong type (``optim.epochs=2.5``,
``seed=abc``) or a key the schema lacks. The YAML files hold the values (the defaults a user
reads, with their comments), the dataclasses the types: every default here is ``MISSING``,
so nothing is stated twice. What types cannot say (bounds, finiteness, the option lists of
``vbc_trl.store.options``) ``vbc_trl.runs.config.validate_config`` checks right after composition.
Choices (``env.features``, ``optim.name``, ...) are typed ``str`` rather than enums: the
resolved config a run saves and its checkpoints store stays plain strings.

``unknown_keys`` finds the keys Hydra's ``+key=value`` appends beyond the schema (Hydra
lets an append through a typed node); ``allowed_type`` words what a field allows, for the
one-line refusal of a value of the wrong type (``vbc_trl.runs.cli``). The standard library and
``omegaconf.MISSING`` only (Hydra's ``ConfigStore`` once ``register`` runs).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING


def _group(cls):
    """A field holding the group ``cls``, its fields ``MISSING`` until the YAML sets them."""
    return field(default_factory=cls)


@dataclass
class EnvConfig:
    """The training env (``make_env``'s arguments, with the reward's from ``loss``)."""

    scenario: str = MISSING
    """the training starts: a scenario of envs/ (or a .yaml path)"""
    features: str = MISSING
    """how features are measured: analytic or rendered"""
    batch_size: int = MISSING
    """robots stepped together by one env instance (per worker)"""
    dynamics: bool | str = MISSING
    """the scenario's disturbances: on or off (YAML's true/false count as on/off)"""
    gain: float = MISSING
    """phi, 1/s, when the policy does not choose the gain"""
    max_steps: int = MISSING
    """cycles before truncation"""
    action: str = MISSING
    """what the policy chooses: mix, gain, mix_gain or residual"""
    observation: str = MISSING
    """what the policy observes: paper, full or preference"""
    gain_min: float = MISSING
    """the lower end of the gain an action maps to, 1/s"""
    gain_max: float = MISSING
    """the upper end of the gain an action maps to, 1/s"""
    mix: float = MISSING
    """the Jacobian mix when the policy chooses the gain only"""
    base: str = MISSING
    """the classical controller MIX@GAIN a residual action corrects; empty for the other actions"""
    residual_scale: float = MISSING
    """a residual action scales the base gain by a factor in [1/this, this]"""


@dataclass
class CollectorConfig:
    """Where and how much the collector collects per batch."""

    backend: str = MISSING
    """where workers run: local or ray"""
    num_workers: int = MISSING
    """collector workers (processes or Ray actors)"""
    ray_address: str = MISSING
    """ray: host:port of a running cluster's head; empty: a local one"""
    cpus_per_worker: float = MISSING
    """ray: CPUs reserved for each worker actor"""
    max_restarts: int = MISSING
    """ray: how many times a dead worker is replaced"""
    steps_per_batch: int = MISSING
    """env steps per worker per collector batch"""


@dataclass
class DSPGCollectorConfig(CollectorConfig):
    """DSPG's collector: it updates on complete episodes."""

    episodes_per_epoch: int = MISSING
    """complete episodes per update (N of eq. 11)"""


@dataclass
class ValueCollectorConfig(CollectorConfig):
    """REINFORCE's and PPO's collector: one update per batch, over a run of frames."""

    total_frames: int = MISSING
    """the run's length in frames"""


@dataclass
class LossConfig:
    """The reward (eq. 17) and its discount, which every learner shares."""

    gamma: float = MISSING
    """the discount, in (0, 1]"""
    reward_scale: float = MISSING
    """R of eq. 17"""
    failure_reward: float = MISSING
    """the reward of a failed step"""
    w_fluctuation: float = MISSING
    """weight of the fluctuation penalty in the reward"""
    w_fluctuation_max: float | None = MISSING
    """set: each episode draws its weight up to this; null (empty in YAML): every episode w_fluctuation"""
    step_cost: float = MISSING
    """subtracted from every step's reward"""


@dataclass
class DSPGLossConfig(LossConfig):
    """DSPG's loss (eq. 12)."""

    normalize_returns: bool = MISSING
    """standardise the returns over the batch"""
    baseline: str = MISSING
    """the return baseline: empty (none) or mean"""


@dataclass
class ReinforceLossConfig(LossConfig):
    """TorchRL's ``ReinforceLoss`` with a value baseline and GAE."""

    gae_lambda: float = MISSING
    """GAE's lambda, in [0, 1]"""
    critic_coeff: float = MISSING
    """weight of the critic's loss"""


@dataclass
class PPOLossConfig(ReinforceLossConfig):
    """TorchRL's ``ClipPPOLoss`` with GAE."""

    clip_epsilon: float = MISSING
    """PPO's clipping range, in (0, 1)"""
    entropy_coeff: float = MISSING
    """weight of the entropy bonus"""
    ppo_epochs: int = MISSING
    """passes over each batch"""
    mini_batch_size: int = MISSING
    """frames per gradient step"""


@dataclass
class NetworkConfig:
    """A multilayer perceptron (the critic's)."""

    hidden: list[int] = MISSING
    """hidden layer sizes"""


@dataclass
class PolicyConfig(NetworkConfig):
    """The policy network and its exploration."""

    std: float = MISSING
    """exploration std at the start, in action units"""


@dataclass
class DSPGPolicyConfig(PolicyConfig):
    """DSPG's policy: the paper's sigmoid network, its std annealed."""

    std_final: float = MISSING
    """the std linearly annealed to over optim.epochs"""


@dataclass
class DSPGOptimConfig:
    """DSPG's optimiser and its cosine-annealed learning rate (eq. 13)."""

    name: str = MISSING
    """the optimiser: sgd or adam"""
    epochs: int = MISSING
    """T_max of eq. 13: updates of the run"""
    lr_max: float = MISSING
    """eta_max of eq. 13"""
    lr_min: float = MISSING
    """eta_min of eq. 13"""
    max_grad_norm: float | None = MISSING
    """clip the gradient norm to this; null (empty in YAML) for no clipping"""


@dataclass
class ValueOptimConfig:
    """REINFORCE's and PPO's optimiser."""

    name: str = MISSING
    """the optimiser: sgd or adam"""
    lr: float = MISSING
    """the learning rate"""
    anneal_lr: bool = MISSING
    """anneal the learning rate linearly to 0 over the run"""
    max_grad_norm: float | None = MISSING
    """clip the gradient norm to this; null (empty in YAML) for no clipping"""


@dataclass
class CheckpointConfig:
    """Where runs are written and how often a checkpoint is."""

    dir: str = MISSING
    """the directory each run's directory goes under"""
    every: int = MISSING
    """epochs between checkpoints (and one at the end)"""
    keep_last: int = MISSING
    """checkpoints kept: the last ``keep_last`` and the best; 0 keeps all"""
    signing_key: str = MISSING
    """a key file (vbc-sign --new-key): checkpoints are signed with it; empty: integrity record only"""
    require_signature: bool = MISSING
    """resume= only a checkpoint signed with checkpoint.signing_key"""


@dataclass
class LoggerConfig:
    """TorchRL's logger of the run."""

    backend: str = MISSING
    """csv, tensorboard, wandb, mlflow, or empty for none"""
    project: str = MISSING
    """wandb: the project; mlflow: the experiment"""
    wandb_mode: str = MISSING
    """wandb: offline or online"""
    mlflow_uri: str = MISSING
    """mlflow: a tracking URI; empty: <run>/mlflow.db"""


@dataclass
class EvalConfig:
    """The evaluations during training."""

    every: int = MISSING
    """epochs between evaluations; 0 for none"""
    episodes: int = MISSING
    """episodes of each evaluation"""
    features: str = MISSING
    """how the evaluation measures features: analytic or rendered"""
    scenario: str = MISSING
    """the evaluation's scenario"""


@dataclass
class ResumedFromConfig:
    """What the checkpoint of ``resume=`` stored for the keys a resumed run takes from its own
    command line or the local defaults (``vbc_trl.runs.resume.USER_KEYS``: where it writes, what it
    connects to, what it trusts), kept for reference and never used; empty in a fresh run."""

    checkpoint: dict[str, Any] = MISSING
    """the stored checkpoint.* of USER_KEYS"""
    logger: dict[str, Any] = MISSING
    """the stored logger.*"""
    collector: dict[str, Any] = MISSING
    """the stored collector.* of USER_KEYS"""


@dataclass
class TrainingConfig:
    """What every learner's config holds."""

    seed: int = MISSING
    """the one seed of the run"""
    seeds: list[int] | None = None
    """the seeds of a batched job (REINFORCE, PPO), trained side by side in one process, one
    run directory each; null: the one seed of ``seed``"""
    resume: str = MISSING
    """a checkpoint to continue from; empty for a fresh run"""
    env: EnvConfig = _group(EnvConfig)
    collector: CollectorConfig = _group(CollectorConfig)
    loss: LossConfig = _group(LossConfig)
    checkpoint: CheckpointConfig = _group(CheckpointConfig)
    logger: LoggerConfig = _group(LoggerConfig)
    eval: EvalConfig = _group(EvalConfig)
    resumed_from: ResumedFromConfig = _group(ResumedFromConfig)


@dataclass
class DSPGConfig(TrainingConfig):
    """``config/dspg.yaml``."""

    collector: DSPGCollectorConfig = _group(DSPGCollectorConfig)
    loss: DSPGLossConfig = _group(DSPGLossConfig)
    policy: DSPGPolicyConfig = _group(DSPGPolicyConfig)
    optim: DSPGOptimConfig = _group(DSPGOptimConfig)


@dataclass
class ReinforceConfig(TrainingConfig):
    """``config/reinforce.yaml``."""

    collector: ValueCollectorConfig = _group(ValueCollectorConfig)
    loss: ReinforceLossConfig = _group(ReinforceLossConfig)
    policy: PolicyConfig = _group(PolicyConfig)
    critic: NetworkConfig = _group(NetworkConfig)
    optim: ValueOptimConfig = _group(ValueOptimConfig)


@dataclass
class PPOConfig(ReinforceConfig):
    """``config/ppo.yaml``."""

    loss: PPOLossConfig = _group(PPOLossConfig)


#: The schema of each learner's config (``config/<learner>.yaml``).
SCHEMAS = {"dspg": DSPGConfig, "reinforce": ReinforceConfig, "ppo": PPOConfig}


def register() -> None:
    """Store each learner's schema in Hydra's ``ConfigStore`` as ``base_<learner>``."""
    from hydra.core.config_store import ConfigStore

    store = ConfigStore.instance()
    for learner, schema in SCHEMAS.items():
        store.store(name=f"base_{learner}", node=schema)


def unknown_keys(cfg: Mapping, learner: str) -> Iterator[tuple[str, Any, list[str]]]:
    """``(dotted key, value, the keys its group allows)`` of every key of ``cfg`` that the
    schema of ``learner`` lacks."""
    yield from _unknown(cfg, SCHEMAS[learner], "")


def _unknown(cfg: Mapping, schema: type, prefix: str) -> Iterator[tuple[str, Any, list[str]]]:
    fields = {f.name: f for f in dataclasses.fields(schema)}
    for key, value in cfg.items():
        known = fields.get(key)
        if known is None:
            yield f"{prefix}{key}", value, list(fields)
        elif dataclasses.is_dataclass(known.default_factory) and isinstance(value, Mapping):
            yield from _unknown(value, known.default_factory, f"{prefix}{key}.")


#: How a refusal names what each field type allows.
_TYPE_WORDS = {int: "an integer", float: "a number", bool: "true or false", str: "a string",
               float | None: "a number, or null for none", bool | str: "on or off",
               list[int]: "a list of integers, e.g. [64, 64]",
               list[int] | None: "a list of integers, e.g. [0, 1, 2], or null for the one seed of seed"}


def allowed_type(learner: str, key: str) -> str | None:
    """What the schema of ``learner`` allows at the dotted ``key`` (``"an integer"``; an
    item of a list, ``policy.hidden[1]``, as its list's items), or ``None`` for a key it
    lacks."""
    path, item, _ = key.partition("[")
    node: Any = SCHEMAS[learner]
    for part in path.split("."):
        if not dataclasses.is_dataclass(node):
            return None
        hints = typing.get_type_hints(node)
        if part not in hints:
            return None
        node = hints[part]
    if item:
        node = typing.get_args(node)[0] if typing.get_origin(node) is list else None
    return _TYPE_WORDS.get(node, "a group of keys" if dataclasses.is_dataclass(node) else None)
