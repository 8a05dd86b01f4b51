#!/usr/bin/env bash
# Smoke test of the package as users install it: build the wheel from the clone's files,
# install it (not editable) with its runtime dependencies only in a fresh venv, and from a
# folder outside the clone train DSPG a few epochs with the console script `vbc-dspg`, then
# evaluate the run with `vbc-evaluate --run` (its scenario, features, gain and dynamics read
# from the run, a rendered MCAP rollout included). Fails if the code imported is not the
# installed wheel's. Uses `python3` from PATH for the venv and pip's own configuration.
#
#   ci/smoke_wheel.sh OUT_DIR
set -euo pipefail
# shellcheck source=ci/smoke_common.sh
. "$(dirname "${BASH_SOURCE[0]}")/smoke_common.sh" smoke_wheel "$@"

# The clone's tracked and new files only: no build/ or egg-info left over from earlier builds.
SRC="$OUT_DIR/src"
rm -rf "$SRC" && mkdir -p "$SRC"
git -C "$ROOT" ls-files -z --cached --others --exclude-standard \
  | (cd "$ROOT" && xargs -0 tar -cf - --) | tar -xf - -C "$SRC"

VENV="$OUT_DIR/venv"
step "build the wheel and install it in a fresh venv ($VENV)"
python3 -m venv "$VENV"
"$VENV/bin/python" -m pip wheel -q --no-deps -w "$OUT_DIR/dist" "$SRC"
WHEEL=$(ls "$OUT_DIR"/dist/vbc_trl-*.whl)
# --no-compile: the byte code is written at first import instead (compiling torch at install
# takes minutes)
"$VENV/bin/python" -m pip install -q --no-compile "$WHEEL"
rm -rf "$SRC"

# From a folder outside the clone, with nothing of the clone on the path.
WORK="$OUT_DIR/work"
mkdir -p "$WORK" && cd "$WORK"
unset PYTHONPATH
export PATH="$VENV/bin:$PATH" MPLBACKEND=Agg

step "the installed package is the one imported"
python - "$VENV" "$ROOT" <<'PY'
import sys
import sysconfig
from pathlib import Path

import vbc_trl
from vbc_trl.store.options import ENVS_DIR, scenario_names
from vbc_trl.recipes import CONFIG_DIR

site = Path(sysconfig.get_paths()["purelib"]).resolve()
venv, root = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
for path in (Path(vbc_trl.__file__), ENVS_DIR, Path(CONFIG_DIR)):
    path = path.resolve()
    assert path.is_relative_to(site) and site.is_relative_to(venv), (path, site)
    assert not path.is_relative_to(root), path
assert (Path(vbc_trl.__file__).parent / "py.typed").is_file()
assert scenario_names() == ["hard", "paper", "random", "visp_random", "visp_tutorial"], scenario_names()
print(f"vbc_trl from {Path(vbc_trl.__file__).parent}")
PY

step "Hydra's own plugin scan finds the sweep launcher in the installed wheel"
python - "$VENV" <<'PY'
import sys
from pathlib import Path

from hydra.core.plugins import Plugins
from hydra.plugins.launcher import Launcher

found = {cls.__name__: cls for cls in Plugins.instance().discover(Launcher)}
assert "RayClusterLauncher" in found, sorted(found)
where = Path(sys.modules[found["RayClusterLauncher"].__module__].__file__).resolve()
assert where.is_relative_to(Path(sys.argv[1]).resolve()), where
print(f"launcher ray_cluster from {where}")
PY

step "train with vbc-dspg: 3 epochs, 2 workers"
vbc-dspg seed=0 optim.epochs=3 checkpoint.every=3 checkpoint.dir="$WORK/runs" \
  collector.num_workers=2 env.batch_size=4 collector.episodes_per_epoch=4 \
  eval.every=3 eval.episodes=2 logger.backend=csv 2>&1 | tee "$OUT_DIR/train.log"
CKPT=$(sed -n 's/^final checkpoint: //p' "$OUT_DIR/train.log" | tail -n 1)
if [[ -z "$CKPT" || ! -f "$CKPT" || "$CKPT" != "$WORK/runs/"* ]]; then
  echo "smoke_wheel: no final checkpoint under $WORK/runs" >&2
  exit 1
fi
RUN_DIR=$(dirname "$(dirname "$CKPT")")

step "evaluate the run with vbc-evaluate --run"
vbc-evaluate --run "$RUN_DIR" --policy c-jm --episodes 3 --json "$OUT_DIR/eval.json" \
  --overwrite --out "$OUT_DIR/eval" | tee "$OUT_DIR/eval.log"
python - "$OUT_DIR/eval.json" "$CKPT" <<'PY'
import json
import os
import sys

doc = json.loads(open(sys.argv[1]).read())
config, names = doc["config"], [m["method"] for m in doc["methods"] if m["kind"] == "method"]
assert names == ["VBC-DSPG", "C-JM"], names
assert (config["scenario"], config["features"], config["dynamics"]) == ("random", "analytic", "on"), config
named = config["checkpoints"][0]  # relative to the current directory, or to the run root RUNS
root = os.path.dirname(os.path.dirname(os.path.dirname(sys.argv[2])))
path = os.path.join(root, named[len("RUNS/"):]) if named.startswith("RUNS/") else os.path.abspath(named)
assert os.path.samefile(path, sys.argv[2]), (named, sys.argv[2])
print(f"evaluated {', '.join(names)} on {config['scenario']} ({config['features']})")
PY
for f in results.json results.md fig4.png rollout_VBC-DSPG.mcap; do
  if [[ ! -s "$OUT_DIR/eval/$f" ]]; then
    echo "smoke_wheel: vbc-evaluate --out wrote no $f" >&2
    exit 1
  fi
done

step "python -m runs the recipes too"
python -m vbc_trl.recipes.ppo --help > /dev/null
python -m vbc_trl.recipes.evaluate --help > /dev/null

step "smoke_wheel: OK"
