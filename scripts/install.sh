#!/usr/bin/env bash
# Install everything shadowgt needs on Debian (run as root): POV-Ray, redis-server
# and Chromium from Debian's packages, then this package with its test extras.
set -euo pipefail
cd "$(dirname "$0")/.."
need=()
command -v povray >/dev/null || need+=(povray)
command -v redis-server >/dev/null || need+=(redis-server)
command -v chromium >/dev/null || need+=(chromium)
command -v chromedriver >/dev/null || need+=(chromium-driver)
if [ ${#need[@]} -gt 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  apt-get install -y -q --no-install-recommends "${need[@]}"
fi
python3 -m pip install -q --disable-pip-version-check -e ".[test]"
