#!/usr/bin/env bash
# Set up fusion's environment: system library, .venv, fusion with every extra and the dev tools.
# Idempotent: when nothing changed since the last successful run it returns in about a second.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

say() { printf 'setup: %s\n' "$*" >&2; }

# 1. Python 3.11+
PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  say "fusion needs Python >= 3.11 (found: $("$PY" --version 2>&1 || echo none)); set PYTHON=/path/to/python3.11"
  exit 1
fi

# 2. System library needed by Open3D's wheel.
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    say "installing the system library libusb-1.0-0 (needed by Open3D)"
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    say "Open3D needs the system library libusb-1.0-0, which is missing and cannot be installed"
    say "without root. Ask an administrator to run:  sudo apt-get install -y libusb-1.0-0"
    exit 1
  fi
fi

# 2b. Headless Chromium, with which the tests render the HTML report (they skip without it).
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    say "installing chromium (headless browser for the HTML report tests)"
    { apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } \
      || say "could not install chromium: the report rendering tests will be skipped"
  else
    say "chromium is missing: the report rendering tests will be skipped (sudo apt-get install chromium)"
  fi
fi

# 3. The virtual environment.
if [ ! -x .venv/bin/python ]; then
  say "creating .venv"
  "$PY" -m venv .venv
fi

# 4. Packages: skipped when pyproject.toml and this script are unchanged since the last success.
stamp=.venv/.fusion-setup-stamp
want=$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -c1-16)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] \
   && .venv/bin/python -c 'import fusion, open3d, laspy, pycolmap, torch' 2>/dev/null; then
  exit 0
fi
say "installing fusion and its dependencies into .venv (first time: a few minutes)"
.venv/bin/python -m pip install -q --upgrade pip
# torch first, pinned: its CPU build; an unpinned torch would pull a multi-GB CUDA build.
.venv/bin/python -m pip install -q "torch==2.13.0"
.venv/bin/python -m pip install -q -e ".[all,dev]"
echo "$want" > "$stamp"
say "ready: $(.venv/bin/fusion --version)"
