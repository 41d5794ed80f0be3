"""The work-precision study: its numbers against the methods' orders, its recording read back."""

import json
import time

import numpy as np
import pytest
from helpers import eplab, pixels_of, recorded_figure
from rerun.chunk import RrdReader

from eplab import review
from eplab.integration import evaluations_per_step
from eplab.methods import METHODS
from eplab.style import colour

SHORT = ["--set", "t_end=100", "--set", 'methods=["strang", "si", "saba2", "yoshida6", "rk4", "rk78", "dop853"]',
         "--set", "dts=[0.1, 0.05]", "--set", "tolerances=[1e-8, 1e-11]", "--set", "scipy_tolerances=[1e-7]",
         "--set", "repeats=1", "--set", "reference_tol=1e-18"]  # fmt: skip


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    out = tmp_path_factory.mktemp("wp")
    start = time.perf_counter()
    p = eplab("run", "work-precision", *SHORT, "--out", str(out), "--json")
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout) | {"elapsed_s": time.perf_counter() - start}


def runs_of(summary, orbit, method):
    return [r for r in summary["orbits"][orbit]["runs"] if r["method"] == method]


def test_every_method_runs_at_every_setting(short):
    # each run's own time: over 1 ns a step, and all of them together within the command's wall time
    assert sum(r["wall_s"] for o in short["orbits"].values() for r in o["runs"]) < short["elapsed_s"]
    for orbit in ("energy-drift", "normal-mode"):
        runs = short["orbits"][orbit]["runs"]
        assert [(r["method"], r["value"]) for r in runs] == [
            (m, v) for m in ("strang", "si", "saba2", "yoshida6", "rk4") for v in (0.1, 0.05)
        ] + [("rk78", 1e-8), ("rk78", 1e-11), ("dop853", 1e-7)]
        for r in runs:
            assert r["steps"] > 0 and r["wall_s"] / r["steps"] > 1e-9
            if r["method"] != "dop853":  # scipy counts its own (nfev)
                assert r["evaluations"] == evaluations_per_step(METHODS[r["method"]]) * (r["steps"] + r["rejected"])
        # and by hand: SI kicks 4 times a step (its merged Strang steps), RKF7(8) has 13 stages
        assert all(r["evaluations"] == 4 * r["steps"] for r in runs_of(short, orbit, "si"))
        assert all(r["evaluations"] == 13 * (r["steps"] + r["rejected"]) for r in runs_of(short, orbit, "rk78"))
        dop = runs_of(short, orbit, "dop853")[0]
        assert dop["evaluations"] >= 12 * dop["steps"]  # 12 stages a step, FSAL saves the 13th


def test_the_reference_reports_its_own_error(short):
    ref = short["orbits"]["energy-drift"]["reference"]
    # Taylor in long double over 100 s, checked at a thousandth of its tolerance: round-off to
    # double; rk78 at 1e-15 is the best double-precision run, some 1e-13 off
    assert ref["error"] <= 4.5e-16 and "long double" in ref["how"] and 1e-15 < ref["rk78_difference"] < 1e-11
    assert short["orbits"]["normal-mode"]["reference"]["error"] == 0.0  # exact


def test_final_errors_converge_at_each_methods_order(short):
    for name, order in (("strang", 2), ("si", 4), ("yoshida6", 6), ("rk4", 4)):
        errors = [r["final_error"] for r in runs_of(short, "energy-drift", name)]
        assert abs(np.log2(errors[0] / errors[1]) - order) < 0.5, (name, errors)
    rk78 = [r["final_error"] for r in runs_of(short, "energy-drift", "rk78")]
    assert rk78[1] < 1e-2 * rk78[0]  # tighter tolerance, smaller error


def test_splittings_are_exact_on_the_normal_mode_and_runge_kutta_is_not(short):
    # every flow is exact on phi = p_phi = 0: only round-off remains (2000 steps x a few flows)
    for name in ("strang", "si", "saba2", "yoshida6"):
        assert max(r["final_error"] for r in runs_of(short, "normal-mode", name)) < 1e-12
    assert min(r["final_error"] for r in runs_of(short, "normal-mode", "rk4")) > 1e-6


def test_the_cheapest_runs_are_ranked_by_the_cost(short):
    energy = short["orbits"]["energy-drift"]["cheapest_by_wall_s"]["energy_error"]
    assert [e["target"] for e in energy] == [1e-4, 1e-6, 1e-8, 1e-10]
    for entry in energy:
        costs = [r["wall_s"] for r in entry["ranking"]]
        assert costs == sorted(costs)
        for r in entry["ranking"]:  # each reached the target
            value = float(r["setting"].split("=")[1])
            run = next(x for x in runs_of(short, "energy-drift", r["method"]) if x["value"] == value)
            assert run["energy_error"] <= entry["target"]


def test_the_recording_shows_the_log_log_figure_of_its_numbers(short):
    # the figure drawn from the recording carries the recorded numbers, a line per method and
    # panel; the image the recording shows is that figure (its size at 150 dpi) and draws every
    # method in its own colour
    fig = review.figure([review.read(short["recording"])])
    methods = short["parameters"]["methods"]
    for ax, (orbit, measure) in zip(fig.axes, [(o, m) for o in short["orbits"] for m in ("final_error", "energy_error")]):
        lines = [line for line in ax.get_lines() if line.get_xdata().size]
        assert len(lines) == len(methods)
        for line, method in zip(lines, methods):
            runs = [r for r in runs_of(short, orbit, method) if "failed" not in r]
            np.testing.assert_array_equal(line.get_xdata(), [r["wall_s"] for r in runs])
            np.testing.assert_array_equal(line.get_ydata(), [max(r[measure], 1e-16) for r in runs])
    image = recorded_figure(short["recording"], "/work_precision/figure")
    width, height = fig.get_size_inches() * 150
    assert abs(image.shape[1] - width) <= 1 and abs(image.shape[0] - height) <= 1
    assert all(pixels_of(image, colour(m, k)) > 50 for k, m in enumerate(methods))
    store = RrdReader(short["recording"]).store().stream().collect()
    text = store.reader(index=None, contents="/manifest").to_arrow_table()["/manifest:TextDocument:text"][0][0].as_py()
    assert "reference Taylor's method in long double" in text and "tolerance 1e-18" in text  # its provenance


def test_a_work_precision_recording_replays_its_numbers(short):
    p = eplab("replay", short["recording"])  # errors, steps, evaluations; never the clocks
    assert p.returncode == 0 and "replay: identical" in p.stdout, p.stdout + p.stderr


@pytest.mark.parametrize(
    "setting, message",
    [("orbits=[\"halo\"]", "orbit 'halo'"), ("cost=cpu", "cost = 'cpu'"), ("dts=[0.3]", "whole number of steps"),
     ("model=exact", "model = 'exact'"), ("scipy_tolerances=[-1]", "must all be positive"),
     ("reference_digits=12", "reference_digits = 12 must be 0"), ("reference_tol=1e-12", "better than double")],
)  # fmt: skip
def test_bad_input_is_one_line_and_exit_2(tmp_path, setting, message):
    p = eplab("run", "work-precision", "--set", setting, "--out", str(tmp_path))
    assert p.returncode == 2 and message in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not list(tmp_path.glob("*.rrd"))


@pytest.mark.slow
def test_the_full_model_runs_the_same_study(tmp_path):
    p = eplab("run", "work-precision", *SHORT, "--set", "model=full", "--set", 'methods=["si"]', "--set",
              'orbits=["energy-drift"]', "--out", str(tmp_path), "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    si = json.loads(p.stdout)["orbits"]["energy-drift"]["runs"]
    assert abs(np.log2(si[0]["final_error"] / si[1]["final_error"]) - 4) < 0.5
