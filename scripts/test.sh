#!/usr/bin/env bash
# Set up (scripts/setup.sh), then lint (ruff), type-check (mypy) and run the test suite (pytest).
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -k las -x`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
echo "== ruff check" >&2
.venv/bin/ruff check .
.venv/bin/ruff format --check fusion tests scripts
echo "== mypy fusion" >&2
.venv/bin/mypy fusion
echo "== pytest" >&2
set +e
.venv/bin/python -m pytest "$@"
rc=$?
set -e
if [ "$rc" = 5 ]; then
  echo "test.sh: pytest collected no tests: failing" >&2
  exit 1
fi
exit "$rc"
