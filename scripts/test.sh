#!/usr/bin/env bash
# Install what the tests need, then run the whole suite (real POV-Ray, Redis, workers, Chromium)
# with the environment's Python (the active virtual environment, else .venv/).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
py="${VIRTUAL_ENV:-$(pwd)/.venv}/bin/python"
export PATH="$(dirname "$py"):$PATH"
exec "$py" -m pytest -q "$@"
