#!/usr/bin/env bash
# Install everything, then render the paper's cylinder sequence (301 frames) into ./out/paper_cylinder.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
shadowgt render examples/paper_cylinder.json --out out/paper_cylinder
echo "masks, images and frames.csv are in $(pwd)/out/paper_cylinder"
