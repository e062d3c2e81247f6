"""Execute every notebook in notebooks/ in fast mode (FAST=1): thin narratives must run,
and each must carry its figures as image outputs when executed headless.

The committed notebooks carry the outputs of a full run (so readers see the figures);
those are cleared before execution and never counted. Each stays under 2 MB."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))

# Figures each notebook shows in fast mode (image/png outputs). The reachability
# notebook reproduces the paper's two reach figures (sensor error, disturbance).
FIGURES = {
    "aircraft": 3,       # three aircraft: original and BSA; seven aircraft (FAST skips 15)
    "reachability": 2,   # paper fig. "reach" (a) sensor error, (b) disturbances
    "robots": 2,         # recovery snapshots, stress-test trajectories
    "simplex": 1,        # phase plane, classical Simplex versus BSA
}


def test_every_notebook_has_a_figure_count():
    assert sorted(FIGURES) == [p.stem for p in NOTEBOOKS]


@pytest.fixture(scope="module")
def kernel_env(tmp_path_factory):
    """A "python3" kernel spec that runs this interpreter, found first on JUPYTER_PATH."""
    root = tmp_path_factory.mktemp("jupyter")
    spec = root / "kernels" / "python3"
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "Python 3 (bbverify tests)",
        "language": "python",
    }))
    mp = pytest.MonkeyPatch()
    mp.setenv("JUPYTER_PATH", str(root) + os.pathsep + os.environ.get("JUPYTER_PATH", ""))
    mp.setenv("FAST", "1")
    mp.setenv("MPLBACKEND", "Agg")
    # The kernel imports bbverify from this checkout.
    mp.setenv("PYTHONPATH", str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    yield root
    mp.undo()


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_notebook_is_small(path):
    assert path.stat().st_size < 2_000_000, f"{path.name} is {path.stat().st_size} bytes"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_in_fast_mode(path, kernel_env, tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    # The notebooks are committed with the outputs of a full (not FAST) run, for
    # readers; this test counts only the outputs of its own execution.
    for c in nb.cells:
        if c.cell_type == "code":
            c.outputs = []
            c.execution_count = None
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if "image/png" in o.get("data", {})]
    assert len(images) == FIGURES[path.stem], (
        f"{path.name} shows {len(images)} figures executed headless, expected {FIGURES[path.stem]}"
    )
