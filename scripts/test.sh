#!/usr/bin/env bash
# The tests: set up, then pytest (the default run; `-m slow` adds the long ones). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python -m pytest -q "$@"
