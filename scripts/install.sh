#!/usr/bin/env bash
# Install everything shadowgt needs on Debian (run as root): POV-Ray, redis-server,
# bubblewrap and Chromium from Debian's packages, then this package with its test
# extras into a virtual environment: the active one when there is one (VIRTUAL_ENV),
# else .venv/ in the checkout (made here; Debian's python3-venv is installed when
# `python3 -m venv` cannot make one). Debian's own python3 refuses pip installs
# (PEP 668), so nothing is installed into it. Last, it builds the guide into site/ (served at /guide/).
#
# Afterwards: .venv/bin/shadowgt, or `source .venv/bin/activate` and then shadowgt.
set -euo pipefail
cd "$(dirname "$0")/.."

apt_install() {
  export DEBIAN_FRONTEND=noninteractive
  if [ -z "${_APT_UPDATED:-}" ]; then apt-get update -q; _APT_UPDATED=1; fi
  apt-get install -y -q --no-install-recommends "$@"
}

need=()
command -v povray >/dev/null || need+=(povray)
command -v redis-server >/dev/null || need+=(redis-server)
command -v bwrap >/dev/null || need+=(bubblewrap)
command -v chromium >/dev/null || need+=(chromium)
command -v chromedriver >/dev/null || need+=(chromium-driver)
if [ ${#need[@]} -gt 0 ]; then apt_install "${need[@]}"; fi

if [ -n "${VIRTUAL_ENV:-}" ] && [ -x "$VIRTUAL_ENV/bin/python" ]; then
  venv="$VIRTUAL_ENV"
else
  venv="$(pwd)/.venv"
  if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -m pip --version >/dev/null 2>&1; then
    rm -rf "$venv"
    if ! python3 -m venv "$venv" >/dev/null 2>&1; then
      # Debian splits venv (and ensurepip) out of python3.
      rm -rf "$venv"
      ver="$(python3 -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')"
      apt_install python3-venv "python${ver}-venv"
      python3 -m venv "$venv"
    fi
  fi
fi
"$venv/bin/python" -m pip install -q --disable-pip-version-check --upgrade pip >/dev/null 2>&1 || true
"$venv/bin/python" -m pip install -q --disable-pip-version-check -c constraints.txt -e ".[test]"
# The guide (docs/, mkdocs.yml) into site/, which the API serves at /guide/. Not --strict here: a
# warning in the docs must not stop an install (the test suite builds it strictly).
if ! NO_MKDOCS_2_WARNING=1 "$venv/bin/python" -m mkdocs build --quiet >"$venv/guide-build.log" 2>&1; then
  echo "install: the guide did not build (see $venv/guide-build.log); /guide/ will say so" >&2
fi
echo "shadowgt is installed in $venv: run $venv/bin/shadowgt (or: source $venv/bin/activate)" >&2
