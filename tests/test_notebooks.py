"""Execute every notebook in `notebooks/` top to bottom at small sizes (`WBQP_NOTEBOOK_SMALL=1`).

Each notebook asserts its own numerical claims (priority, gradients vs finite differences, solver
accuracy), so a notebook that runs to the end has passed them. The kernel is the interpreter running the
tests (a private kernelspec pointing at `sys.executable`), so the notebooks see the same environment.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
NAMES = sorted(p.name for p in NOTEBOOKS.glob("*.ipynb"))
KERNEL = "wbqp-notebook-test"
CELL_TIMEOUT_S = 600


@pytest.fixture(scope="module")
def kernel_env(tmp_path_factory):
    """A kernelspec for this interpreter, found first through JUPYTER_PATH; small notebook sizes."""
    share = tmp_path_factory.mktemp("jupyter")
    spec = share / "kernels" / KERNEL
    spec.mkdir(parents=True)
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    (spec / "kernel.json").write_text(json.dumps({"argv": argv, "display_name": KERNEL, "language": "python"}))
    saved = {k: os.environ.get(k) for k in ("JUPYTER_PATH", "WBQP_NOTEBOOK_SMALL", "MPLBACKEND", "WBQP_NOTEBOOK_OUT")}
    os.environ["JUPYTER_PATH"] = os.pathsep.join(filter(None, [str(share), saved["JUPYTER_PATH"]]))
    os.environ["WBQP_NOTEBOOK_SMALL"] = "1"
    os.environ["MPLBACKEND"] = "Agg"
    os.environ["WBQP_NOTEBOOK_OUT"] = str(tmp_path_factory.mktemp("notebook_out"))
    yield
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def test_notebooks_exist():
    expected = {"solver_benchmark.ipynb", "hierarchy_tour.ipynb", "closed_loop.ipynb", "training.ipynb"}
    assert expected <= set(NAMES), f"missing notebooks: {sorted(expected - set(NAMES))}"


@pytest.mark.parametrize("name", NAMES)
def test_committed_without_outputs(name):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(nb)
    dirty = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and (c.outputs or c.execution_count)]
    assert not dirty, f"{name}: strip outputs before committing (cells {dirty})"
    # the first code cell is the parameter cell that honours WBQP_NOTEBOOK_SMALL
    first = next(c for c in nb.cells if c.cell_type == "code")
    assert "WBQP_NOTEBOOK_SMALL" in first.source, f"{name}: the first code cell must read WBQP_NOTEBOOK_SMALL"


@pytest.mark.timeout(1200)
@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs(name, kernel_env):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        kernel_name=KERNEL,
        timeout=CELL_TIMEOUT_S,
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    )
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as e:  # the message holds the cell and its traceback
        pytest.fail(f"{name} failed:\n{e}", pytrace=False)
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.get("output_type") == "error"]
    assert not errors, f"{name}: {errors[0].get('ename')}: {errors[0].get('evalue')}"
