#!/usr/bin/env bash
# Install what the tests need, then run the whole suite (real POV-Ray, Redis, workers, Chromium)
# with the environment's Python (the active virtual environment, else .venv/), its files on two
# processes (pytest-xdist; SHADOWGT_TEST_PROCESSES=0 runs them in this one): the suite mostly waits
# on worker and API start-ups and POV-Ray's polls, so two processes on two cores take about half
# the time. The longest files start first (tests/conftest.py, LONGEST_FIRST).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
py="${VIRTUAL_ENV:-$(pwd)/.venv}/bin/python"
export PATH="$(dirname "$py"):$PATH"
exec "$py" -m pytest -q -n "${SHADOWGT_TEST_PROCESSES:-2}" --dist loadfile --no-loadscope-reorder "$@"
