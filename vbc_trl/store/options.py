"""Every option list and every check of a single option value, in one place.

The config check of the recipes (``vbc_trl.runs.config``), the builders (``make_sim``,
``make_env``, ``DSPGLoss``, ``make_collector``, ...) and the command-line tools all take
their allowed values and their bounds from here, so they can never disagree. This module
imports the standard library only: a bad value is refused before numpy, torch or PyBullet
load.
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Sequence
from importlib import resources
from pathlib import Path


def _envs_dir() -> Path:
    """The scenarios and the robot's URDF: the copy an installed wheel carries as
    ``vbc_trl/envs``, else ``envs/`` at the top of the clone the package is imported from
    (where a user reads and edits them; the wheel is built from that same folder).

    PyBullet and the YAML reader take file paths, so the package must be installed as files
    (as pip installs a wheel), not imported from a zip archive."""
    package = Path(str(resources.files("vbc_trl")))
    installed = package / "envs"
    return installed if installed.is_dir() else package.parent / "envs"


#: Where the scenario files (``<name>.yaml``) and ``holonomic_base.urdf`` live.
ENVS_DIR = _envs_dir()
#: How features are measured: PyBullet camera + OpenCV contours, or the pinhole projection.
FEATURE_MODES = ("rendered", "analytic")
#: How the robot moves: a planar base's PyBullet joints or the vectorised numpy twin of their
#: integration, or a free-flying camera.
MOTION_MODELS = ("pybullet", "kinematic", "free_camera")
#: The kinds of scenario (a scenario file's ``motion``) and the motion models each allows.
SCENARIO_KINDS = {"planar": ("kinematic", "pybullet"), "free_camera": ("free_camera",)}
#: The motion model of each scenario kind and feature mode unless told otherwise.
DEFAULT_MOTION = {("planar", "rendered"): "pybullet", ("planar", "analytic"): "kinematic",
                  ("free_camera", "rendered"): "free_camera", ("free_camera", "analytic"): "free_camera"}
#: What the policy of the env chooses each cycle: the Jacobian mix, the gain, both, or both as
#: a correction of a classical controller's (``residual``: zero keeps that controller).
ACTIONS = ("mix", "gain", "mix_gain", "residual")
#: What it observes: eq. 15; eq. 15 and what a gain scheduler needs; and that and the episode's
#: fluctuation weight (a preference-conditioned policy).
OBSERVATIONS = ("paper", "full", "preference")
#: Which entries the TorchRL env writes besides the done flags and the reward: all of them
#: (for evaluation and logging), or only what training reads (each entry costs TorchRL time
#: per step: ``step_mdp``, the partial-reset merge, the stacking of a batch).
ENV_ENTRIES = ("all", "training")
#: What the success test measures: the mean pixel error, or ViSP's ||e||^2 (normalised).
SUCCESS_ERRORS = ("mean_px", "norm2")
#: How much of the image the renderer draws (``vbc_trl.sim.render_window``).
RENDER_WINDOWS = ("full", "target", "markers")
#: The words that switch every disturbance (``vbc_trl.sim.dynamics``) on or off.
DYNAMICS_SWITCHES = ("on", "off")
#: Where collector workers run.
COLLECTOR_BACKENDS = ("local", "ray")
#: The optimisers of the training recipes.
OPTIMIZERS = ("sgd", "adam")
#: TorchRL logger backends the recipes offer (empty: no logger).
LOGGERS = ("csv", "tensorboard", "wandb", "mlflow")
#: The package each logger backend needs beyond the core dependencies; the project's extra of
#: the backend's name installs it.
LOGGER_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb", "mlflow": "mlflow"}
#: Where a W&B run goes: its files only (``wandb sync`` uploads them later), or the server.
WANDB_MODES = ("offline", "online")
#: The learners of the training recipes (``recipes/<learner>.py``, ``vbc_trl.rl.learners``)
#: and the name of each one's policy in an evaluation.
LEARNERS = ("dspg", "reinforce", "ppo")
LEARNER_NAMES = {"dspg": "VBC-DSPG", "reinforce": "REINFORCE", "ppo": "PPO"}
#: The return baselines of ``DSPGLoss`` (``None``: none, as in the paper).
LOSS_BASELINES = (None, "mean")
#: The Jacobian mixes of the constant-x sweep and of the oracle's schedules: 0, 0.1, ..., 1.
MIX_GRID = tuple(round(0.1 * k, 1) for k in range(11))


class OptionError(ValueError):
    """A value that is not allowed; the message names the option and what is allowed."""


def scenario_names() -> list[str]:
    """The scenarios in ``ENVS_DIR``, by name."""
    return sorted(p.stem for p in ENVS_DIR.glob("*.yaml"))


def choice(key: str, value, allowed: Sequence):
    """``value`` if it is one of ``allowed``."""
    if value not in allowed:
        names = ", ".join("empty" if a in (None, "") else str(a) for a in allowed)
        raise OptionError(f"{key}={value!r} is not allowed: choose one of {names}")
    return value


def integer(key: str, value, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int, if it is a whole number in ``minimum .. maximum`` (``None``:
    unbounded)."""
    try:
        number = float(value)
        whole = int(number)
    except (TypeError, ValueError, OverflowError):
        whole, number = None, math.nan
    if (whole is None or whole != number or (minimum is not None and whole < minimum)
            or (maximum is not None and whole > maximum)):
        if maximum is None:
            bound = f" >= {minimum}" if minimum is not None else ""
        else:
            bound = f" in [{minimum}, {maximum}]" if minimum is not None else f" <= {maximum}"
        raise OptionError(f"{key}={value!r} is not allowed: must be an integer{bound}")
    return whole


def number(
    key: str, value, *, low: float | None = None, high: float | None = None,
    low_open: bool = False, high_open: bool = False,
) -> float:
    """``value`` as a finite float inside the interval ``low .. high`` (each end closed
    unless ``low_open``/``high_open``; ``None``: unbounded)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    inside = math.isfinite(x)
    if inside and low is not None:
        inside = x > low if low_open else x >= low
    if inside and high is not None:
        inside = x < high if high_open else x <= high
    if not inside:
        raise OptionError(f"{key}={value!r} is not allowed: must be {_interval(low, high, low_open, high_open)}")
    return x


def _interval(low, high, low_open, high_open) -> str:
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    if low is not None:
        return f"a number {'>' if low_open else '>='} {low:g}"
    if high is not None:
        return f"a number {'<' if high_open else '<='} {high:g}"
    return "a finite number"


def boolean(key: str, value) -> bool:
    """``value`` if it is a boolean (YAML's ``true``/``false``)."""
    if value is not True and value is not False:
        raise OptionError(f"{key}={value!r} is not allowed: must be true or false")
    return value


def layers(key: str, value) -> list[int]:
    """Hidden layer sizes: a non-empty list of integers ``>= 1``."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) == 0:
        raise OptionError(f"{key}={value!r} is not allowed: must be a non-empty list of layer sizes, e.g. [64, 64]")
    return [integer(f"{key}[{i}]", v, minimum=1) for i, v in enumerate(value)]


def gamma(value, key: str = "loss.gamma") -> float:
    """A discount factor: in ``(0, 1]``."""
    return number(key, value, low=0.0, high=1.0, low_open=True)


def loss_baseline(value, key: str = "loss.baseline") -> str | None:
    """A ``DSPGLoss`` baseline; an empty value means none (``None``)."""
    return choice(key, value or None, LOSS_BASELINES)


def dynamics_switch(value, key: str = "env.dynamics") -> str:
    """``on`` or ``off`` (YAML's booleans ``true``/``false`` count as ``on``/``off``)."""
    if value is True or value is False:
        return "on" if value else "off"
    return choice(key, value, DYNAMICS_SWITCHES)


def ray_address(value, key: str = "collector.ray_address") -> tuple[str, int] | None:
    """``host:port`` of a Ray head as ``(host, port)``; empty: ``None`` (a local cluster)."""
    text = str(value or "").strip()
    if not text:
        return None
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise OptionError(f"{key}={text!r} is not allowed: host:port of a Ray head, or empty")
    return host, int(port)


def logger_backend(value, key: str = "logger.backend") -> str:
    """A logger backend (empty: none) whose package is installed; ``""`` for none."""
    backend = choice(key, value or "", ("", *LOGGERS))
    package = LOGGER_PACKAGES.get(backend)
    if package and importlib.util.find_spec(package) is None:
        raise OptionError(f"{key}={backend!r} is not allowed: the {package} package is not installed "
                          f'(pip install "vbc-trl[{backend}]")')
    return backend


def signing_key(path, key: str = "checkpoint.signing_key") -> bytes | None:
    """The key in the key file ``path`` (``vbc_trl.store.signing``); ``None`` for an empty path."""
    if not path:
        return None
    from .signing import SignatureError, read_key

    try:
        return read_key(str(path))
    except SignatureError as err:
        raise OptionError(f"{key}={str(path)!r} is not allowed: {err}") from None


def required_key(path, require, flags: tuple[str, str] = ("checkpoint.signing_key",
                                                          "checkpoint.require_signature")) -> bytes | None:
    """The key a checkpoint's signature is checked with when ``require`` (the key file
    ``path``, which must then be given; ``flags``: the names of both settings), else ``None``."""
    key = signing_key(path, flags[0])
    if not boolean(flags[1], require):
        return None
    if key is None:
        raise OptionError(f"{flags[1]} needs {flags[0]}: the key file the signature is checked with")
    return key
