"""The notebooks of docs/notebooks, kept as text, run through a real Jupyter kernel; their cells
assert the numbers they show."""

from pathlib import Path

import jupytext
import pytest
from nbclient import NotebookClient

pytestmark = pytest.mark.slow

NOTEBOOKS = sorted((Path(__file__).parent.parent / "docs" / "notebooks").glob("*.py"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_the_notebook_runs_and_its_checks_hold(path):
    notebook = jupytext.read(path)
    NotebookClient(notebook, kernel_name="python3", timeout=600, resources={"metadata": {"path": str(path.parent)}}).execute()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any(o.output_type == "stream" for o in outputs)  # it showed its numbers
    # each displays a result: rerun's viewer as a widget, the run as text beside it
    (shown,) = [o for o in outputs if o.output_type == "execute_result"]
    assert "application/vnd.jupyter.widget-view+json" in shown.data
    assert shown.data["text/plain"].startswith({"paper": "energy-drift: complete", "your_method": "energy-drift: x0"}[path.stem])


def test_the_paper_is_in_ten_cells():
    assert len(jupytext.read(NOTEBOOKS[0]).cells) == 10


def test_there_are_two_notebooks():
    assert [p.stem for p in NOTEBOOKS] == ["paper", "your_method"]
