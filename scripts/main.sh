#!/usr/bin/env bash
# The main job: set up, then the rig demo (the scripted operator writes ABC at 45 mm under 4ch bilateral control).
# Extra arguments go to `bil demo`, e.g. scripts/main.sh --text XYZ --paper-height-mm 20 --out out/xyz --force
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if [ $# -eq 0 ]; then
  set -- --task write --text ABC --paper-height-mm 45 --out out/demo-abc --force
fi
exec .venv/bin/bil demo "$@"
