#!/usr/bin/env bash
# Run the test suite on a fresh machine: sets up .venv, then pytest. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tests/setup_env.sh
export REPADAPT_EXPERT_DIR="${REPADAPT_EXPERT_DIR:-$(cd .. && pwd)/shared/experts}"
exec .venv/bin/python -m pytest -q "$@"
