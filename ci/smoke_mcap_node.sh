#!/usr/bin/env bash
# The MCAP rollouts under OUT_DIR read by the reference reader, @mcap/core (with @mcap/support
# for the compressed chunks foxglove-sdk writes), as Foxglove reads them:
#   ci/smoke_mcap_node.sh OUT_DIR
# installs the two npm packages into a temporary folder and runs ci/mcap_node/check.mjs on
# every *.mcap under OUT_DIR. Skipped, and said so, where node or npm is not installed.
set -euo pipefail
# shellcheck source=ci/smoke_common.sh
. "$(dirname "${BASH_SOURCE[0]}")/smoke_common.sh" smoke_mcap_node "$@"
if ! command -v node > /dev/null || ! command -v npm > /dev/null; then
  echo "smoke_mcap_node: skipped (node or npm not installed)"
  exit 0
fi
NODE_DIR=$(mktemp -d)
trap 'rm -rf "$NODE_DIR"' EXIT
step "install @mcap/core and @mcap/support"
cp "$ROOT/ci/mcap_node/check.mjs" "$NODE_DIR/"
(cd "$NODE_DIR" && npm install --silent --no-audit --no-fund @mcap/core@2 @mcap/support@1 > /dev/null)
mapfile -t FILES < <(find "$OUT_DIR" -name '*.mcap' | sort)
if [[ ${#FILES[@]} -eq 0 ]]; then
  echo "smoke_mcap_node: no .mcap file under $OUT_DIR" >&2
  exit 1
fi
for f in "${FILES[@]}"; do
  step "read $f"
  node "$NODE_DIR/check.mjs" "$f"
done
step "smoke_mcap_node: OK"
