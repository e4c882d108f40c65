"""Run the README's Python examples that are tagged `<!-- readme-test -->` (the cheap ones).

Each tagged block runs in a fresh interpreter (the examples set JAX flags at import), from the
repository root, and must exit cleanly; the QP example's printed status and numbers are checked too.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TAG = "<!-- readme-test -->"


def tagged_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(re.escape(TAG) + r"\s*```python\n(.*?)```", text, flags=re.S)


def test_readme_has_tagged_examples():
    assert len(tagged_blocks()) >= 2


def _run(code: str) -> str:
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"README example failed:\n{code}\n--- stderr ---\n{r.stderr[-4000:]}"
    return r.stdout


@pytest.mark.parametrize("index", range(len(tagged_blocks())))
def test_readme_example_runs(index):
    code = tagged_blocks()[index]
    out = _run(code)
    if "wb.solve_qp" in code:
        # other lines (e.g. import notices) may precede the example's own output
        lines = [ln for ln in out.splitlines() if ln.startswith(("SOLVED", "(1024, 3)", "["))]
        assert lines and lines[0].startswith("SOLVED"), out
        x = [float(v) for v in re.findall(r"[-+]?\d*\.?\d+(?:e[-+]?\d+)?", lines[0].split("[", 1)[1])]
        assert x == pytest.approx([0.55, 0.45, 0.0], abs=1e-6), out
        assert lines[1].startswith("(1024, 3) 1.0"), out
        g = [float(v) for v in re.findall(r"[-+]?\d*\.?\d+(?:e[-+]?\d+)?", lines[2])]
        assert g == pytest.approx([0.5, -0.5, 0.0], abs=1e-5), out
