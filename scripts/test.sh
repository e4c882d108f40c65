#!/usr/bin/env bash
# Quick start, command 2: install wbqp_jax with its test extras and run the test suite.
# With no arguments the suite runs in two pytest processes: tests/test_env_qp.py on its own, because in one
# long process after tests/test_env.py it has aborted inside XLA:CPU / the compilation cache (SIGABRT, under
# investigation; see the issue notes). Arguments are passed to a single pytest run unchanged.
source "$(dirname "$0")/_env.sh"
"$PYTHON" -m pip install -q -e "$ROOT[test]"
cd "$ROOT"

run_pytest() {
    set +e
    "$PYTHON" -m pytest "$@"
    local rc=$?
    set -e
    if [ "$rc" -eq 5 ]; then
        echo "error: pytest collected no tests" >&2
        return 1
    fi
    return "$rc"
}

if [ "$#" -gt 0 ]; then
    run_pytest "$@"
    exit $?
fi
rc=0
run_pytest --ignore=tests/test_env_qp.py || rc=$?
run_pytest tests/test_env_qp.py || rc=$?
exit "$rc"
