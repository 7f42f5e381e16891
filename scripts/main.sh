#!/usr/bin/env bash
# The main job: set up, then a quick version of the paper's experiment 1 on the simulator (collect B's at three
# paper heights, train Proposed I, LSTM at AR 1 and 20 and CW-RNN, evaluate at five heights, write the report).
# Extra arguments go to `bil experiment`, e.g. scripts/main.sh wipe --preset quick --out out/wipe-quick
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if [ $# -eq 0 ]; then
  set -- write-b --preset quick --out out/write-b-quick
fi
exec .venv/bin/bil experiment "$@"
