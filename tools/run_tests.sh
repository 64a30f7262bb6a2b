#!/usr/bin/env bash
# The whole test suite on Blender 5.0 (.venv), then every Blender test again on Blender 4.5 LTS
# (.venv45). Fails when any test fails or when a run collects no test (pytest exit status 5).
# Extra arguments go to both pytest runs, e.g. `make test PYTEST_ARGS=-x`.
set -uo pipefail
cd "$(dirname "$0")/.."

for env in .venv .venv45; do
    if [ ! -x "$env/bin/python" ]; then
        echo "run_tests: $env is missing: run 'make setup' first" >&2
        exit 1
    fi
done

failed=()
echo "== Blender 5.0 (.venv): all tests"
.venv/bin/python -m pytest tests "$@" || failed+=("Blender 5.0 suite (exit $?)")
echo "== Blender 4.5 LTS (.venv45): Blender tests"
.venv45/bin/python -m pytest -m blender tests "$@" || failed+=("Blender 4.5 tests (exit $?)")

if [ ${#failed[@]} -gt 0 ]; then
    printf 'run_tests: FAILED: %s\n' "${failed[@]}" >&2
    exit 1
fi
echo "run_tests: all passed on Blender 5.0 and 4.5"
