#!/usr/bin/env bash
# Install everything, start the stack (redis-server, two workers, the API), submit the
# paper's cylinder sequence (301 frames), wait for it, and print where the archive is.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
venv="${VIRTUAL_ENV:-$(pwd)/.venv}"
export PATH="$venv/bin:$PATH"
export SHADOWGT_DATA_DIR="${SHADOWGT_DATA_DIR:-$(pwd)/data}"
port="${SHADOWGT_PORT:-8000}"
shadowgt up --workers 2 --port "$port" &
stack=$!
trap 'kill -INT $stack 2>/dev/null; wait $stack 2>/dev/null || true' EXIT
python scripts/submit.py examples/paper_cylinder.json --api "http://127.0.0.1:$port" --out out
