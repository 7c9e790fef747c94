#!/usr/bin/env bash
# Run the test suite on a fresh machine: sets up .venv, then pytest. Extra arguments go to pytest
# (and then only they run).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tests/setup_env.sh
export REPADAPT_EXPERT_DIR="${REPADAPT_EXPERT_DIR:-$(cd .. && pwd)/shared/experts}"
if [ $# -gt 0 ]; then
  exec .venv/bin/python -m pytest -q "$@"
fi
# The Rerun web-viewer test runs in a pytest process of its own: after the recording tests ran in
# the same process, its headless Chromium stalled on screenshots (seen twice; alone it passes in
# 12-20 s). The cause is not found yet; see the closing note of the session that added this.
.venv/bin/python -m pytest -q tests/test_rerun_viewer.py
exec .venv/bin/python -m pytest -q --ignore=tests/test_rerun_viewer.py
