"""The quickstart notebook runs top to bottom (small settings) and is stored without outputs."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

pytestmark = pytest.mark.slow  # the notebook's kernel compiles its own programs

NB = Path(__file__).resolve().parents[1] / "notebooks" / "quickstart.ipynb"


def test_stored_without_outputs():
    nb = nbformat.read(NB, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None


def test_quickstart_executes(monkeypatch, tmp_path):
    monkeypatch.setenv("CPGJAX_NB_GENERATIONS", "3")
    monkeypatch.setenv("CPGJAX_NB_STEPS", "40")
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's own inline backend
    nb = nbformat.read(NB, as_version=4)
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "Gymnasium return" in text and "cpgjax return" in text
    assert "committed run, seed 0, 40 steps: Gymnasium return" in text  # results/ of this clone
    # the kernel took the small settings: both trainings ran exactly 3 generations
    assert text.count(", 3 generations, final best per seed") == 2
    # every figure cell shows its figure (importing cpgjax changes no matplotlib backend)
    pictures = [
        c for c in nb.cells if c.cell_type == "code"
        if any("image/png" in o.get("data", {}) for o in c.outputs)
    ]  # fmt: skip
    assert len(pictures) == 4
