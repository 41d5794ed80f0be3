"""The notebooks of docs/notebooks, kept as text, run through a real Jupyter kernel; their cells
assert the numbers they show, and the numbers they print are the ones the same calls give here."""

import re
from pathlib import Path

import jupytext
import numpy as np
import pytest
from nbclient import NotebookClient

import eplab
import eplab.models
from eplab.methods import METHODS
from eplab.methods.base import Composition, compose

pytestmark = pytest.mark.slow

NOTEBOOKS = {p.stem: p for p in sorted((Path(__file__).parent.parent / "docs" / "notebooks").glob("*.py"))}


def printed_by_the_kernel(path: Path) -> tuple[str, list]:
    """Run the notebook; what its cells printed, and every output."""
    notebook = jupytext.read(path)
    NotebookClient(notebook, kernel_name="python3", timeout=600, resources={"metadata": {"path": str(path.parent)}}).execute()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    # each displays a result: rerun's viewer as a widget, the run as text beside it
    (shown,) = [o for o in outputs if o.output_type == "execute_result"]
    assert "application/vnd.jupyter.widget-view+json" in shown.data
    return "".join(o.text for o in outputs if o.output_type == "stream"), shown


def test_the_paper_notebook_prints_the_labs_own_numbers():
    printed, shown = printed_by_the_kernel(NOTEBOOKS["paper"])
    assert shown.data["text/plain"].startswith("energy-drift: complete")
    # its last cell: Table 1's one row, printed to 4 digits; the same call here gives the same
    d_eps, check = map(float, re.search(r"d_eps = ([\d.]+), pendulum model ([\d.]+)", printed).groups())
    domain = eplab.resonance_domain("4:1", 0.05)
    assert (d_eps, check) == (round(domain.d_eps, 4), round(domain.d_check, 4))
    assert 0.1 < d_eps < 0.3  # the 4:1 chain at eps = 0.05 (the paper's Table 1 fits d ~ eps^0.51 through it)


def test_the_your_method_notebook_measures_suzukis_order_four():
    printed, shown = printed_by_the_kernel(NOTEBOOKS["your_method"])
    assert shown.data["text/plain"].startswith("energy-drift: x0")
    at_01, at_005, order = map(float, re.search(r"max \|H - H\(0\)\|: (\S+) at dt = 0.1, (\S+) at dt = 0.05: "
                                                r"order (\S+)", printed).groups())  # fmt: skip
    # the same composition and orbit here, as the kernel computed them (to the 3 digits printed)
    p = 1 / (4 - 4 ** (1 / 3))
    suzuki4 = Composition("suzuki4", 4, compose(METHODS["strang"].flows, (p, p, 1 - 4 * p, p, p)), "Suzuki (1990)")
    x0 = eplab.paper_model().on_h2_surface(5.0, 0.0, 1.55, 0.0)
    errors = [eplab.integrate(suzuki4, x0, 1000.0, dt=dt).max_energy_error for dt in (0.1, 0.05)]
    assert [at_01, at_005] == [float(f"{e:.3g}") for e in errors]
    assert abs(order - 4) < 0.3 and order == round(float(np.log2(errors[0] / errors[1])), 2)


def test_the_paper_notebook_checks_every_number_it_shows():
    # every code cell that prints or shows a figure's numbers asserts them too
    cells = [c.source for c in jupytext.read(NOTEBOOKS["paper"]).cells if c.cell_type == "code"]
    printing = [c for c in cells if "print(" in c]
    assert len(printing) >= 4 and all("assert " in c for c in printing)


def test_the_your_hamiltonian_notebook_prints_what_the_same_calls_give_here():
    printed, shown = printed_by_the_kernel(NOTEBOOKS["your_hamiltonian"])
    table = shown.data["text/plain"]  # the chaos map's own table beside the viewer
    assert table.startswith("method  status") and "\nsi " in table and "\ngauss4 " in table and "40 x 40 grid" in table
    assert "splitting: rotation" in printed and "kick x**2*y - y**3/3" in printed
    shares = {float(e): int(p) / 100 for e, p in re.findall(r"E = ([\d.]+): (\d+)% of", printed)}
    assert len(shares) == 2 and shares[min(shares)] < shares[max(shares)]
    hh = eplab.models.get("henon-heiles")
    P = eplab.section("si", [[0.1, 0.0], [0.3, 0.0]], 50, dt=0.02, E0=1 / 12, model=hh)
    assert "returns: (2, 50, 2) all finite: True" in printed and np.isfinite(P).all()
