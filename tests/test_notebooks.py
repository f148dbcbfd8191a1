"""The guided notebooks run top to bottom in a real Jupyter kernel, and match their generator.

Each notebook is executed with nbclient in quick mode (``DESIGNER_NOTEBOOK_QUICK=1``,
inherited by the kernel; the notebooks' own default), in a copy of the notebooks folder so
that exported files land there.  A cell that raises fails the test with the cell's source and
the error.

What is compared with ``notebooks/build.py``'s output are the cells' sources: a notebook that
a user ran in JupyterLab (whose autosave writes the outputs into the file) still passes, with
or without the git filter of ``.gitattributes``.  Each run test saves the executed notebook
with its outputs over the copy and runs the comparison again.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")


#: Kernels and notebooks: `-m "not notebook"` skips them in a fast inner loop.
pytestmark = pytest.mark.notebook

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NAMES = [
    "01_differential_drive.ipynb",
    "02_car.ipynb",
    "03_boat.ipynb",
    "04_new_vehicle.ipynb",
    "05_coordinates.ipynb",
]


def _build_module():
    spec = importlib.util.spec_from_file_location("notebook_build", NOTEBOOKS / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The notebooks as ``notebooks/build.py`` writes them, in a folder of their own."""
    folder = tmp_path_factory.mktemp("built")
    _build_module().build(folder)
    return folder


def _sources(path: Path) -> list[tuple[str, str]]:
    """What the comparison looks at: each cell's type and source (no outputs, counts, metadata)."""
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    return [(cell.cell_type, cell.source) for cell in nb.cells]


def _differences(folder: Path, built: Path, names=NAMES) -> list[str]:
    """The notebooks of ``folder`` whose cells differ from the built ones (empty: none)."""
    return [name for name in names if _sources(folder / name) != _sources(built / name)]


def test_all_notebooks_present():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == NAMES


def test_build_script_reproduces_the_stored_notebooks(built):
    different = _differences(NOTEBOOKS, built)
    assert not different, f"{', '.join(different)} differ from notebooks/build.py; run `python notebooks/build.py`"


@pytest.mark.parametrize("name", NAMES)
def test_built_without_outputs(name, built):
    text = (built / name).read_text(encoding="utf-8")
    nb = nbformat.reads(text, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{name}: build.py wrote a code cell with outputs"
            assert cell.execution_count is None, f"{name}: build.py wrote an execution count"
    # build.py's output is what the git filter leaves of it: a clean notebook stays unchanged
    assert _build_module().strip(text) == text


@pytest.mark.parametrize("name", NAMES)
def test_one_switch_quick_by_default(name):
    """The first code cell holds the one switch, off, with the time of a full run beside it."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    first = next(cell for cell in nb.cells if cell.cell_type == "code").source
    switches = [line for line in first.splitlines() if line.startswith("FULL_REPRODUCTION =")]
    assert len(switches) == 1 and switches[0].startswith("FULL_REPRODUCTION = False  # True: "), switches
    assert "about" in switches[0] and "FULL0" not in first and "QUICK0" not in first
    assignments = [line for cell in nb.cells if cell.cell_type == "code"
                   for line in cell.source.splitlines() if line.lstrip().startswith("FULL_REPRODUCTION")]
    assert assignments == switches, "the switch is set in one place only"


@pytest.fixture
def quick_mode(monkeypatch):
    monkeypatch.setenv("DESIGNER_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    yield


def _run(name: str, folder: Path):
    nb = nbformat.read(folder / name, as_version=4)
    # iopub_timeout: on a loaded machine nbclient's 4 s let a cell's printed output go missing
    # (notebook 01's "equal to the paper's cost: True", CI 2026-12-24, passed alone)
    client = nbclient.NotebookClient(
        nb, timeout=600, iopub_timeout=60, kernel_name="python3", resources={"metadata": {"path": str(folder)}}
    )
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"{name} raised:\n{exc}")
    return nb


def _text(nb) -> str:
    parts = []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if "text" in out:
                parts.append(out["text"])
            for key in ("text/plain", "text/latex", "text/html"):
                if key in out.get("data", {}):
                    parts.append(out["data"][key])
    return "\n".join(parts)


@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs(name, tmp_path, quick_mode, built):
    """Run All in a copy of the notebooks folder, save the notebook with its outputs there
    (as JupyterLab's autosave does), then compare the copy with build.py's output again."""
    assert os.environ["DESIGNER_NOTEBOOK_QUICK"] == "1"
    folder = tmp_path / "notebooks"
    shutil.copytree(NOTEBOOKS, folder, ignore=shutil.ignore_patterns(".ipynb_checkpoints", "designer-export"))
    nb = _run(name, folder)
    text = _text(nb)
    assert "quick mode" in text, "the kernel did not see DESIGNER_NOTEBOOK_QUICK"
    assert "Traceback" not in text
    if name.startswith(("01", "02", "03")):
        assert "equal to the paper's cost: True" in text
        assert "closed loop:" in text
        # the model's equation: a column of dotted states, not a dot over the vector's bracket
        assert "\\left[\\begin{matrix}\\dot{" in text and "\\dot{\\left[" not in text
    # the paper's comparison: run in quick mode where it fits in the time, else the recorded run
    if name.startswith("01"):
        assert "first sub-mm, sub-degree accuracy: 26.5" in text
    if name.startswith("02"):
        assert "recorded in docs/paper-results.md: 126.23 s" in text
    if name.startswith("03"):
        assert "first sub-mm, sub-degree accuracy: 34.0" in text
    if name.startswith("04"):
        assert "(2, 3, 4, 5)" in text  # growth vector of the car with one trailer
        assert "never closed" in text  # the broken G shown beside the field
        assert list(folder.glob("designer-export/*/controller.py"))
        # a vehicle that is in no library parks with the settings the designer proposed
        assert "horizon          proposed" in text and "parked: every state inside its tolerance" in text
    if name.startswith("05"):
        assert "aligned with the model's coordinates: False" in text

    # saved with its outputs, the run notebook still matches build.py (and the git filter
    # strips it back to exactly what build.py writes)
    nbformat.write(nb, folder / name)
    saved = (folder / name).read_text(encoding="utf-8")
    assert any(cell.get("outputs") for cell in nbformat.reads(saved, as_version=4).cells)
    assert _differences(folder, built) == []
    assert _build_module().strip(saved) == (built / name).read_text(encoding="utf-8")
