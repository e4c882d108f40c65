#!/usr/bin/env bash
# Quick start, command 2: install wbqp_jax with its test extras and run the test suite (arguments go to pytest).
#
# The suite is compile-bound (XLA:CPU compiles one program per test shape), and one XLA compile uses about
# 1.4 of 2 cores, so tests run in parallel processes (pytest-xdist). tests/conftest.py keeps each file on
# one worker, so its module fixtures compile once, except files of independent heavy tests.
# WBQP_TEST_WORKERS: the number of workers (default min(cores, 4)); 0 runs the suite in this process.
source "$(dirname "$0")/_env.sh"
"$PYTHON" -m pip install -q -e "$ROOT[test]"
cd "$ROOT"
cores="$(getconf _NPROCESSORS_ONLN 2>/dev/null || echo 1)"
workers="${WBQP_TEST_WORKERS:-$(( cores < 4 ? cores : 4 ))}"
set +e
if [ "$workers" -gt 0 ] 2>/dev/null; then
    "$PYTHON" -m pytest -n "$workers" --dist loadgroup --durations=40 "$@"
else
    "$PYTHON" -m pytest --durations=40 "$@"
fi
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
    echo "error: pytest collected no tests" >&2
    exit 1
fi
exit "$rc"
