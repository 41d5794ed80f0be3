"""The Python API: the same results and errors as the command line, and its examples run."""

import doctest
import json
from dataclasses import dataclass

import numpy as np
import pytest
from helpers import eplab

import eplab as lab
from eplab import api
from eplab.integration import step
from eplab.methods import METHODS, USER, get_method, register
from eplab.methods.base import Composition, compose
from eplab.tasks import TaskCache, run_tasks

SHORT = {"t_end": 200.0, "dt": 0.05, "methods": ["si", "rk78"]}
P = 1 / (4 - 4 ** (1 / 3))  # Suzuki (1990): five Strang steps, fourth order
SUZUKI4 = Composition("suzuki4", 4, compose(METHODS["strang"].flows, (P, P, 1 - 4 * P, P, P)), "Suzuki (1990)")


@pytest.mark.slow
def test_every_example_in_the_docstrings_runs():
    failed, attempted = doctest.testmod(api)
    assert attempted >= 10 and failed == 0


def untimed(summary: dict) -> dict:
    """A run's summary without what differs between two runs of it: clocks, the file."""
    out = {k: v for k, v in summary.items() if k not in ("wall_s", "recording")}
    out["methods"] = {m: {k: v for k, v in row.items() if k != "cpu_s"} for m, row in summary["methods"].items()}
    return out


@pytest.mark.slow
def test_run_equals_the_command_lines_json(tmp_path):
    r = eplab("run", "energy-drift", "--t-end", "200", "--dt", "0.05", "--methods", "si,rk78", "--json",
              "--out", str(tmp_path))  # fmt: skip
    assert r.returncode == 0, r.stderr
    result = lab.run("energy-drift", **SHORT)
    assert untimed(result.summary) == untimed(json.loads(r.stdout))
    t, v = result.series["si"]["energy/tail"]
    assert t[-1] == 200.0 and np.abs(v).max() <= result.metrics["si"]["max_abs_energy_error"]  # the last 10 s


@pytest.mark.slow
def test_save_writes_the_recording_a_replay_finds_identical(tmp_path):
    path = lab.run("energy-drift", **SHORT).save(tmp_path)
    r = eplab("replay", str(path))
    assert r.returncode == 0 and "replay: identical" in r.stdout, r.stdout + r.stderr


@pytest.mark.parametrize("overrides", [{"dt": 0.0}, {"methods": ["leapfrog"]}, {"colour": "red"}, {"eps": 1.5}])
def test_bad_arguments_raise_the_command_lines_message(overrides):
    flags = [f"--set={k}={v if not isinstance(v, list) else ','.join(v)}" for k, v in overrides.items()]
    r = eplab("run", "energy-drift", *flags)
    assert r.returncode == 2
    with pytest.raises(lab.EplabError) as e:
        lab.run("energy-drift", **overrides)
    assert r.stderr.strip() == f"eplab: error: {e.value}"


@pytest.mark.slow
def test_an_ensemble_equals_its_orbits():
    model = lab.paper_model()
    X0 = np.array([model.on_h2_surface(5.0, 0.0, phi, 0.0) for phi in (0.5, 1.55, 2.5)])
    for method, kw in (("si", {"dt": 0.05}), ("rk78", {})):
        ensemble = lab.integrate(method, X0, 50.0, times=[10.0, 25.0], **kw)
        for x, orbit in zip(X0, ensemble):
            alone = lab.integrate(method, x, 50.0, times=[10.0, 25.0], **kw)
            np.testing.assert_array_equal(orbit.states, alone.states)
            assert orbit.max_energy_error == alone.max_energy_error


def test_your_own_composition_runs_where_a_method_name_does():
    x0 = lab.paper_model().on_h2_surface(5.0, 0.0, 1.55, 0.0)
    errors = [lab.integrate(SUZUKI4, x0, 100.0, dt=dt).max_energy_error for dt in (0.1, 0.05)]
    assert 3.5 < np.log2(errors[0] / errors[1]) < 4.5  # H - H(0) of a 4th-order method: O(dt^4)
    points = lab.section(SUZUKI4, [[1.0, 0.0]], 10)
    assert points.shape == (1, 10, 2) and np.isfinite(points).all()


@pytest.fixture
def suzuki4_registered_here():
    """SUZUKI4 known by name for the test, forgotten after it."""
    yield SUZUKI4
    METHODS.pop("suzuki4", None)
    USER.pop("suzuki4", None)


def test_a_study_runs_your_own_method_beside_the_shipped_ones(suzuki4_registered_here):
    r = lab.run("energy-drift", t_end=100.0, dt=0.05, methods=["si", suzuki4_registered_here])
    assert r.summary["parameters"]["methods"] == ["si", "suzuki4"]
    # both 4th order from Strang steps: Suzuki's five substeps err less than Yoshida's three
    assert r.metrics["suzuki4"]["max_abs_energy_error"] < r.metrics["si"]["max_abs_energy_error"]
    other = Composition("suzuki4", 2, METHODS["strang"].flows, "not Suzuki's")
    with pytest.raises(lab.EplabError, match="another method is already named 'suzuki4'"):
        lab.run("energy-drift", t_end=100.0, dt=0.05, methods=[other])


def test_integrate_refuses_a_state_of_the_wrong_shape():
    with pytest.raises(lab.EplabError, match=r"shape \(4,\) or \(n, 4\)"):
        lab.integrate("si", [0.0, 1.0, 2.0], 1.0, dt=0.1)


@dataclass(frozen=True)
class OneStep:
    """A task for the dask workers: one step of a method known there by name only."""

    method: str
    label: str = "one step"
    cost: float = 1.0

    def key(self) -> str:
        return self.method


def one_step(task: OneStep, report) -> dict:
    model = lab.paper_model()
    return {"state": step(model, get_method(task.method), model.on_h2_surface(5.0, 0.0, 1.55, 0.0), 0.05).tolist()}


@pytest.mark.slow
def test_worker_processes_know_the_methods_registered_here(suzuki4_registered_here):
    register(suzuki4_registered_here)
    results, lost = run_tasks(one_step, [OneStep("suzuki4")], TaskCache(""), workers=1)
    assert lost is None
    (result,) = results.values()
    model = lab.paper_model()
    assert result["state"] == step(model, SUZUKI4, model.on_h2_surface(5.0, 0.0, 1.55, 0.0), 0.05).tolist()
