"""``gymnasium.make("vbc_trl/VisualServo-v0")`` works whichever of Gymnasium and vbc_trl is
imported first, and through Gymnasium's ``module:id`` form without importing vbc_trl; and
``import vbc_trl`` alone loads neither Gymnasium nor numpy. Each case runs in a fresh
interpreter, since an import can happen only once per process."""

import subprocess
import sys
import warnings

import gymnasium
import pytest

from vbc_trl.gymnasium_env.registration import ENTRY_POINT, ENV_ID, register

MAKE = ("env = gymnasium.make({id!r}, scenario='random', action='mix_gain'); "
        "print(type(env.unwrapped).__name__, env.action_space.shape, env.reset(seed=0)[0].shape)")


def _run(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True).stdout.strip()


@pytest.mark.parametrize("imports,env_id", [
    ("import vbc_trl, gymnasium", ENV_ID),
    ("import gymnasium, vbc_trl", ENV_ID),
    ("import gymnasium", f"vbc_trl:{ENV_ID}"),
    # a look-up that imports nothing first, as importing TorchRL makes one
    ("import vbc_trl, importlib.util; importlib.util.find_spec('gymnasium'); import gymnasium", ENV_ID),
    ("import vbc_trl, torchrl, gymnasium", ENV_ID),
])
def test_make_works_after_either_import_order(imports, env_id):
    assert _run(f"{imports}; {MAKE.format(id=env_id)}") == "VisualServoGymEnv (2,) (4,)"


def test_import_vbc_trl_loads_neither_gymnasium_nor_numpy():
    code = ("import sys, vbc_trl, vbc_trl.store.options; "
            "print(','.join(m for m in ('gymnasium', 'numpy') if m in sys.modules))")
    assert _run(code) == ""


def test_register_is_idempotent_and_points_at_the_env():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        register()
        register()
    assert not [w for w in caught if "Overriding environment" in str(w.message)]
    assert gymnasium.spec(ENV_ID).entry_point == ENTRY_POINT
