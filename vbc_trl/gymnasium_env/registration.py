"""The Gymnasium id of the env, ``vbc_trl/VisualServo-v0``, registered without making
``import vbc_trl`` import Gymnasium (and numpy) before anything needs it.

``import vbc_trl`` calls ``register_when_gymnasium_loads``: if Gymnasium is already imported
the env is registered at once; if it is installed but not imported, a finder on
``sys.meta_path`` waits for its import and registers the env right after it, so that
``gymnasium.make(ENV_ID)`` works whichever of the two was imported first. Gymnasium 1.x loads
no plugins from package entry points, so ``gymnasium.make("vbc_trl:vbc_trl/VisualServo-v0")``
is the way to make the env without importing the package first (Gymnasium imports the module
named before the colon).
"""

from __future__ import annotations

import importlib.util
import sys

ENV_ID = "vbc_trl/VisualServo-v0"
ENTRY_POINT = "vbc_trl.gymnasium_env.servo_env:VisualServoGymEnv"


def register() -> None:
    """Register ``ENV_ID`` with Gymnasium (once); the env's arguments are ``make``'s kwargs."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT)


def register_when_gymnasium_loads() -> None:
    """Register now if Gymnasium is imported, after its import if it is installed, else never."""
    if "gymnasium" in sys.modules:
        register()
    elif importlib.util.find_spec("gymnasium") is not None and not any(
        isinstance(finder, _RegisterAfterImport) for finder in sys.meta_path
    ):
        sys.meta_path.insert(0, _RegisterAfterImport())


class _RegisterAfterImport:
    """A ``sys.meta_path`` finder that finds nothing itself: when ``gymnasium`` is looked up it
    lets the other finders find Gymnasium and makes the found loader call ``register`` once
    the module has run, and only then leaves the path. A look-up that imports nothing
    (``importlib.util.find_spec("gymnasium")``, as TorchRL makes to see whether Gymnasium is
    installed) leaves it waiting for the import that follows."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        index = sys.meta_path.index(self)
        sys.meta_path.remove(self)
        try:
            spec = importlib.util.find_spec(name)
        finally:
            sys.meta_path.insert(index, self)
        if spec is not None and spec.loader is not None:
            run = spec.loader.exec_module

            def exec_module(module):
                run(module)
                if self in sys.meta_path:
                    sys.meta_path.remove(self)
                register()

            spec.loader.exec_module = exec_module
        return spec
