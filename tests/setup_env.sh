#!/usr/bin/env bash
# Set up a fresh machine for repadapt: a Python 3.12 virtual environment in .venv with the
# project installed (editable), plus the system libraries the tools use (FFmpeg for LeRobot's
# video decoder, Chromium for the Rerun viewer test). Safe to run again: it skips what is done.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  missing=()
  command -v ffmpeg >/dev/null || missing+=(ffmpeg)
  command -v chromium >/dev/null || missing+=(chromium)
  if [ ${#missing[@]} -gt 0 ]; then
    echo "setup: apt-get install ${missing[*]}"
    apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  fi
fi

python=""
for candidate in python3.12 python3.13 python3; do
  if command -v "$candidate" >/dev/null && "$candidate" -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null; then
    python=$candidate; break
  fi
done
if [ -z "$python" ] && command -v pyenv >/dev/null; then
  python="$(pyenv root)/versions/$(pyenv versions --bare | grep -E '^3\.1[2-9]' | head -n1)/bin/python"
fi
[ -n "$python" ] && [ -x "$(command -v "$python")" ] || { echo "setup: Python >= 3.12 is required" >&2; exit 1; }

[ -x .venv/bin/python ] || "$python" -m venv .venv
stamp=.venv/.repadapt-installed
want="$(sha256sum pyproject.toml | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing the project into .venv (first time: a few minutes)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[test]"
  echo "$want" > "$stamp"
fi
