#!/usr/bin/env bash
# Quick start, command 1: install wbqp_jax and run the main demo. Extra arguments go to the demo.
source "$(dirname "$0")/_env.sh"
"$PYTHON" -m pip install -q -e "$ROOT"
exec "$PYTHON" -m wbqp_jax.demo "$@"
