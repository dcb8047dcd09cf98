"""The notebooks in notebooks/ run top to bottom on the real data, and the committed files are what
notebooks/_build.py builds (its cells, nothing edited by hand), committed with their outputs so that a reader
sees the plots and pictures without running them.

Each notebook is executed with nbclient in a python3 kernel of the running interpreter (jupyter_client runs a
kernelspec's ``python`` as ``sys.executable``), with MUJOCO_GL=osmesa and RETARGET_SHARED pointing at the same
../shared the tests read. A cell error fails the test with the cell's traceback. The notebooks carry their own
``assert``s on the numbers they show (convergence, penetration < 1 mm, the SVH grasp holding and the opened
one failing); here the test also checks that the figures were produced.
"""
from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import pytest

from conftest import shared_path

nbformat = pytest.importorskip("nbformat", reason="nbformat is a test dependency (pip install -e .[test])")
nbclient = pytest.importorskip("nbclient", reason="nbclient is a test dependency (pip install -e .[test])")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
# notebook -> (the real data it reads, the minimum number of PNG outputs: figures and renders)
CASES = {
    "01_keypoint_mapping.ipynb": (("data", "human", "dexmv_relocate_mustard.npz"), 2),
    "02_grasp_validation.ipynb": (("data", "hands", "schunk_svh"), 3),
    "03_transfer.ipynb": (("data", "objects", "ycb", "065-d_cups"), 4),
    "04_rule_study.ipynb": (("data", "human", "dexmv_relocate_mustard.npz"), 2),
    "05_dataset_exploration.ipynb": (("data", "human"), 1),
}


def _build_module():
    spec = importlib.util.spec_from_file_location("_notebooks_build", NOTEBOOKS / "_build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_committed_notebooks_are_the_build_scripts_cells_with_their_outputs():
    mod = _build_module()
    built = mod.build()
    assert sorted(built) == sorted(CASES)
    for name, text in built.items():
        path = NOTEBOOKS / name
        assert path.exists(), f"{path} missing: run notebooks/_build.py"
        # cells and kernel, not bytes: another nbformat version may write the same notebook differently
        nb, built_nb = nbformat.read(path, as_version=4), nbformat.reads(text, as_version=4)
        assert mod.sources(nb) == mod.sources(built_nb), \
            f"{name} differs from notebooks/_build.py's cells: rebuild it (python notebooks/_build.py {name})"
        assert nb.metadata.kernelspec.name == "python3"
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert code and all(c.execution_count is not None for c in code), f"{name} is committed without running"
        outputs = [o for c in code for o in c.outputs]
        assert not [o for o in outputs if o.output_type == "error"], f"{name} was committed with an error"
        pngs = sum("image/png" in o.get("data", {}) for o in outputs)
        assert pngs >= CASES[name][1], f"{name}: {pngs} figures committed, expected at least {CASES[name][1]}"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_notebook_runs_on_the_real_data(name, monkeypatch):
    data, min_png = CASES[name]
    shared = shared_path()
    shared_path(*data)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setenv("RETARGET_SHARED", str(shared))
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(nb, kernel_name="python3", timeout=900,
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    t0 = time.perf_counter()
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:  # the cell's source and traceback, in one message
        pytest.fail(f"{name}: a cell failed\n{exc}", pytrace=False)
    seconds = time.perf_counter() - t0
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    pngs = sum("image/png" in o.get("data", {}) for o in outputs)
    assert pngs >= min_png, f"{name}: {pngs} figures shown, expected at least {min_png}"
    print(f"\n{name}: {seconds:.1f} s ({sys.executable})")
