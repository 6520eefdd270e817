#!/usr/bin/env bash
# The install as a new user on stock Debian 12 runs it: Debian's python3 (PATH limited to
# /usr/bin:/bin, so no pyenv and no active venv), in a scratch copy of this checkout.
# Passes when scripts/install.sh makes its .venv there and `.venv/bin/shadowgt --help` works.
set -euo pipefail
cd "$(dirname "$0")/.."
scratch="$(mktemp -d /tmp/shadowgt-fresh-XXXXXX)"
trap 'rm -rf "$scratch"' EXIT
git ls-files -z | tar --null -T - -cf - | tar -xf - -C "$scratch"
# Keep the machine's package-index settings (pip's certificate, proxies), nothing else.
mapfile -t keep < <(env | grep -E '^(PIP_[A-Z_]+|https?_proxy|HTTPS?_PROXY|no_proxy|NO_PROXY)=' || true)
t0=$(date +%s)
env -i HOME="$HOME" PATH=/usr/bin:/bin LANG=C.UTF-8 "${keep[@]}" bash -c "cd '$scratch' && command -v python3 && python3 --version && bash scripts/install.sh"
"$scratch/.venv/bin/shadowgt" --help >/dev/null
"$scratch/.venv/bin/python" -c "import sys, shadowgt; assert sys.prefix != sys.base_prefix; print('fresh Debian install: shadowgt', shadowgt.__version__, 'in', sys.prefix)"
echo "fresh Debian install checked in $(( $(date +%s) - t0 )) s"
