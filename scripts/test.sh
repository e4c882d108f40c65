#!/usr/bin/env bash
# Quick start, command 2: install wbqp_jax with its test extras and run the test suite (arguments go to pytest).
source "$(dirname "$0")/_env.sh"
"$PYTHON" -m pip install -q -e "$ROOT[test]"
cd "$ROOT"
set +e
"$PYTHON" -m pytest "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
    echo "error: pytest collected no tests" >&2
    exit 1
fi
exit "$rc"
