"""The guided notebooks run top to bottom in a real Jupyter kernel, and are stored clean.

Each notebook is executed with nbclient in quick mode (``DESIGNER_NOTEBOOK_QUICK=1``,
inherited by the kernel), in a temporary folder so that exported files land there.  A
cell that raises fails the test with the cell's source and the error.
"""

from __future__ import annotations

import os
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


def test_all_notebooks_present():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_stored_without_outputs(name):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{name}: a code cell was stored with outputs"
            assert cell.execution_count is None, f"{name}: a code cell was stored with an execution count"


def test_build_script_reproduces_the_stored_notebooks(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("notebook_build", NOTEBOOKS / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for path in module.build(tmp_path):
        assert path.read_text(encoding="utf-8") == (NOTEBOOKS / path.name).read_text(encoding="utf-8"), (
            f"{path.name} differs from notebooks/build.py; run `python notebooks/build.py`"
        )


@pytest.fixture
def quick_mode(monkeypatch):
    monkeypatch.setenv("DESIGNER_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    yield


def _run(name: str, folder: Path):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(folder)}}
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
def test_notebook_runs(name, tmp_path, quick_mode):
    assert os.environ["DESIGNER_NOTEBOOK_QUICK"] == "1"
    nb = _run(name, tmp_path)
    text = _text(nb)
    assert "quick mode" in text or name.startswith("04"), "the kernel did not see DESIGNER_NOTEBOOK_QUICK"
    assert "Traceback" not in text
    if name.startswith(("01", "02", "03")):
        assert "equal to the paper's cost: True" in text
        assert "closed loop:" in text
    if name.startswith("04"):
        assert "(2, 3, 4, 5)" in text  # growth vector of the car with one trailer
        assert "never closed" in text  # the broken G shown beside the field
        assert list(tmp_path.glob("designer-export/*/controller.py"))
        # a vehicle that is in no library parks with the settings the designer proposed
        assert "horizon          proposed" in text and "parked: every state inside its tolerance" in text
    if name.startswith("05"):
        assert "aligned with the model's coordinates: False" in text
