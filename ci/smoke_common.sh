# What the smoke scripts share, sourced as `. ci/smoke_common.sh NAME "$@"` by ci/NAME.sh: its
# one argument OUT_DIR (made absolute), ROOT (the clone), `step` (a banner with the seconds
# since the start) and a line naming the script and the failing line on an error.
if [[ $# -ne 2 ]]; then
  echo "usage: ci/$1.sh OUT_DIR" >&2
  exit 2
fi
OUT_DIR=$(mkdir -p "$2" && cd "$2" && pwd)
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
SMOKE_NAME=$1
SECONDS=0
step() { printf '\n=== [%3ds] %s\n' "$SECONDS" "$*"; }
trap 'echo "$SMOKE_NAME: FAILED after ${SECONDS}s (line $LINENO)" >&2' ERR
