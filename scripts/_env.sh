# Sourced by the quick-start scripts: find Python >= 3.12 and make/refresh the project venv.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${WBQP_VENV:-$ROOT/.venv}"

find_python() {
    local candidates=(python3.12 python3.13)
    if command -v pyenv >/dev/null 2>&1; then
        local root; root="$(pyenv root)"
        candidates+=("$root"/versions/3.12*/bin/python3.12 "$root"/versions/3.13*/bin/python3.13)
    fi
    for c in "${candidates[@]}"; do
        if command -v "$c" >/dev/null 2>&1 && "$c" -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null; then
            echo "$c"; return 0
        fi
    done
    return 1
}

if [ ! -x "$VENV/bin/python" ]; then
    PY="$(find_python)" || {
        echo "error: wbqp_jax needs Python >= 3.12 (jax >= 0.11). Install it (e.g. 'pyenv install 3.12') and re-run." >&2
        exit 2
    }
    echo "creating $VENV with $PY"
    "$PY" -m venv "$VENV"
    "$VENV/bin/python" -m pip install -q --upgrade pip
fi
PYTHON="$VENV/bin/python"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
