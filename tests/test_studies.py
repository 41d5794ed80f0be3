"""The paper's figures, reproduced at full length (t = 1e5) and checked against theory.

Each run takes a few seconds: the compiled drivers integrate 2e6..1e7 steps per method.
"""

import numpy as np
import pytest

from eplab import recipes
from eplab.errors import EplabError
from eplab.studies.error_vs_time import sample_times


def run(name, **overrides):
    recipe = recipes.load(name)
    params = recipes.resolve(recipe, overrides)
    return params, recipe.study.run(params)


@pytest.fixture(scope="module")
def error_run():
    return run("error-vs-time")


@pytest.fixture(scope="module", params=[0.01, 0.05], ids=["dt=0.01", "dt=0.05"])
def energy_run(request):
    return run("energy-drift", dt=request.param)


def rk4_linear_factor(hw):
    """RK4's amplification R(i h w) on a harmonic oscillator (the normal mode is one)."""
    z = 1j * hw
    return 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24


def test_error_vs_time_rk78_matches_the_papers_steps_and_error(error_run):
    _params, result = error_run
    rk78 = result.metrics["rk78"]
    tr = result.trajectories["rk78"][0]
    assert 0.0215 < tr.step_min <= tr.step_max < 0.0245  # the paper: 0.0228 .. 0.0238
    assert 1e-8 < rk78["max_abs_error"] < 1e-6  # the paper: of order 1e-7


def test_error_vs_time_si_is_exact_up_to_round_off(error_run):
    # on the normal mode every flow of the splitting is exact; what is left is at most one
    # rounding per flow and step. (The paper's 1e-5 for SI is about what accumulating
    # t += dt costs over 4e6 steps; eplab's time is n*dt.)
    params, result = error_run
    steps = params["t_end"] / params["dt"]
    bound = steps * 13 * np.finfo(float).eps * np.sqrt(2 * params["E0"] / 4)
    assert result.metrics["si"]["max_abs_error"] < bound


def test_error_vs_time_rk4_is_its_linear_amplification_factor(error_run):
    # RK4 on the linear normal mode is R^n applied to the initial state: a closed form
    params, result = error_run
    s = sample_times(params)
    R = rk4_linear_factor(4 * params["dt"])
    n = np.round(s / params["dt"])
    amplitude = np.sqrt(2 * params["E0"] / 4)
    predicted = amplitude * np.abs(R) ** n * np.sin(n * np.angle(R))
    computed = result.trajectories["rk4"][0].sampled[:, 0]
    rounding = n.max() * 4 * np.finfo(float).eps * amplitude  # about one rounding per stage and step
    assert np.abs(computed - predicted).max() < rounding  # measured 1.1e-9 against 5.6e-9
    assert result.metrics["rk4"]["max_abs_error"] > 0.1  # the paper's "poor"


def test_energy_drift_rk4_decays_at_its_linear_rate(energy_run):
    params, result = energy_run
    rk4 = result.trajectories["rk4"][0]
    h2_z = 0.5 * 4 * rk4_start_pz(params) ** 2
    steps = params["t_end"] / params["dt"]
    # the spring mode loses energy by |R(4i dt)|^2 per step; the swing's loss is 1e4 times smaller
    predicted = h2_z * (np.abs(rk4_linear_factor(4 * params["dt"])) ** (2 * steps) - 1)
    assert result.metrics["rk4"]["final_energy_error"] == pytest.approx(predicted, rel=0.1)
    top = rk4.envelope[:, 1]
    assert np.all(np.diff(top[:: len(top) // 10]) < 0)  # decays throughout the run


def rk4_start_pz(params):
    return np.sqrt((2 * params["E0"] - params["phi0"] ** 2) / 4)


def test_energy_drift_si_stays_bounded_close_to_rk78(energy_run):
    params, result = energy_run
    si = result.trajectories["si"][0].envelope
    tenth = len(si) // 10
    early, late = np.abs(si[:tenth]).max(), np.abs(si[-tenth:]).max()
    assert late < 1.5 * early  # no secular drift: the modified energy is conserved
    scale = result.metrics["si"]["max_abs_energy_error"]
    assert scale < (2e-8 if params["dt"] == 0.01 else 5e-6)
    assert result.metrics["rk78"]["max_abs_energy_error"] < 1e-6
    assert result.metrics["rk4"]["max_abs_energy_error"] > 100 * max(scale, result.metrics["rk78"]["max_abs_energy_error"])


def test_each_study_reports_the_metrics_it_declares(error_run):
    _params, result = error_run
    declared = recipes.load("error-vs-time").study.metrics
    assert all(set(row) == set(declared) for row in result.metrics.values())


def test_deps_fit_floors_leave_out_the_costly_small_eps_points():
    from eplab.studies import deps_fit

    recipe = recipes.load("deps-fit-deep")
    params = recipes.resolve(recipe, {})
    measured = {(a.resonance, a.eps) for a, _ in deps_fit.pairs(params)}
    assert {eps for r, eps in measured if r == "4:1"} == set(params["eps"])  # 4:1 down to e^-4
    for r in ("6:1", "4:3", "3:1"):
        assert min(eps for name, eps in measured if name == r) == 0.0301974  # the others to e^-3.5
    for floors, message in ((["3:1"], "is not m:n=eps"), (["3:1=0.1", "3:1=0.2"], "3:1 is given twice"),
                            (["4:2=0.1"], "4:2=0.1. is not m:n=eps.*coprime")):  # fmt: skip
        with pytest.raises(EplabError, match=message):
            recipes.resolve(recipe, {"floors": floors})
    # a floor of a resonance the run leaves out sets nothing
    assert recipes.resolve(recipe, {"resonances": ["4:1", "3:1"]})["floors"] == ["3:1=0.0301974"]


def test_deps_law_measures_8_1_and_4_5_with_their_own_method():
    from eplab.studies import deps_fit

    recipe = recipes.load("deps-law")
    params = recipes.resolve(recipe, {})
    by_resonance: dict[str, set] = {}
    for task, check in deps_fit.pairs(params):
        assert check.method == task.method and check.dt == task.dt / 2
        by_resonance.setdefault(task.resonance, set()).add(task.method)
    assert by_resonance.pop("8:1") == by_resonance.pop("4:5") == {"bm6"}
    assert all(m == {"si"} for m in by_resonance.values()) and len(by_resonance) == 9
    for methods, message in ((["8:1=bm7"], "unknown method 'bm7'"), (["8:1=rk78"], "rk78: the section map needs a fixed"),
                             (["8:1=bm6", "8:1=si"], "8:1 is given twice")):  # fmt: skip
        with pytest.raises(EplabError, match=message):
            recipes.resolve(recipe, {"resonance_methods": methods})
    cut = recipes.resolve(recipe, {"resonances": ["2:3", "8:1"]})
    assert cut["resonance_methods"] == ["8:1=bm6"]
    assert {(t.resonance, t.method) for t, _ in deps_fit.pairs(cut)} == {("2:3", "si"), ("8:1", "bm6")}
    # the table names each fit's method once the resonances' methods differ, and not otherwise
    fits = {"4:1": {"method": "si"}, "8:1": {"method": "bm6"}}
    for fit in fits.values():
        fit.update(exponent=None, reason="measured at 2 of 5 eps, 3 needed", resonant_part="H_5", analytic=0.5,
                   paper=None, points=[], failures=[], local_slopes=[])  # fmt: skip
    report = {"resonances": fits, "layer": {"threshold": 4.0, "t": 1e4}}
    assert deps_fit.table(report).splitlines()[0].split()[:2] == ["resonance", "method"]
    assert "bm6" in deps_fit.table(report).splitlines()[2]
    fits["8:1"]["method"] = "si"
    assert deps_fit.table(report).splitlines()[0].split()[:2] == ["resonance", "part"]


def test_a_deps_fit_point_reports_the_failure_that_stopped_its_pair():
    from eplab.studies import deps_fit

    task = {"resonance": "8:1", "eps": 0.12}
    failed = {"task": task, "error": "8:1: the chain needs M = P^(k q) with k = 211909 > k_max = 100000", "wall_s": 2.0}
    called_off = {"task": task, "error": "not run: its check failed", "skipped": True, "crashed": True}
    assert deps_fit.point(called_off, failed)["error"] == failed["error"]
    assert deps_fit.point({**failed, "task": task}, {**called_off, "error": "not run: the task it checks failed"}
                          )["error"] == failed["error"]  # fmt: skip
    assert deps_fit.point(called_off, failed)["wall_s"] == 2.0
