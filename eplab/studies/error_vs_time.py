"""Error against time on the normal mode (Tuwankotta & Quispel sec. 4.2, their Fig. 2).

4:1, H2 = 5, eps = 0.05, start (0, 0, sqrt(5/2), 0): the exact solution is the normal mode
Z = sqrt(5/2) sin 4t (phi = p_phi = 0 is invariant and linear there). Integrate to 1e5 and
compare zbar(s_n) - z(s_n) on s_n = 99990 + 0.05 n, n = 0..200. Sample times between grid
points are reached by a partial step of the method itself (fixed step) or by landing on
them (adaptive), never by interpolation; time is n*dt, never an accumulated sum.
"""

from __future__ import annotations

import math

import numpy as np

from eplab.errors import EplabError
from eplab.integration import Probe
from eplab.studies.base import (
    COMMON,
    Panel,
    Parameter,
    Series,
    Study,
    StudyResult,
    check_integration,
    check_methods,
    envelope_series,
    is_system,
    max_abs,
    model_of,
    run_methods,
)

PARAMETERS = {
    **COMMON,
    "E0": Parameter("H2 of the normal mode", positive=True),
    "window": Parameter("the error is sampled over the last `window` seconds", positive=True),
    "sample_dt": Parameter("spacing of the sample times s_n", positive=True),
}

# the paper's CPU seconds (t = 1e5, dt = 0.025) and its reported errors (sec. 4.2)
PAPER_CPU_S = {0.025: {"rk78": 667.75, "si": 446.72, "rk4": 149.83}}
PAPER_ERROR = {"rk78": 1e-7, "si": 1e-5}


def check(params):
    if is_system(params):
        raise EplabError(f"error-vs-time measures the elastic pendulum's normal mode against its exact solution; "
                         f"model = {params['model']!r} is a system of `eplab models`")  # fmt: skip
    return check_integration(params)


def sample_times(params) -> np.ndarray:
    count = params["window"] / params["sample_dt"]
    if abs(count - round(count)) > 1e-9 or params["window"] > params["t_end"]:
        raise EplabError("window must be a whole number of sample_dt and no longer than t_end")
    return params["t_end"] - params["window"] + params["sample_dt"] * np.arange(round(count) + 1)


def run(params, progress=None, stop=None) -> StudyResult:
    model = model_of(params)
    methods = check_methods(params)
    model.check_energy(params["E0"])
    amplitude = math.sqrt(2.0 * params["E0"] / model.frequencies[0])
    x0 = np.array([0.0, 0.0, amplitude, 0.0])
    s = sample_times(params)
    exact = amplitude * np.sin(model.frequencies[0] * s)
    probe = Probe("normal_mode", bins=params["bins"], tail=0.0, samples=s)
    trajectories = run_methods(model, methods, x0, params, probe, progress, stop)
    metrics, series = {}, []
    for name, (tr,) in trajectories.items():
        error = tr.sampled[:, 0] - exact
        reached = np.isfinite(error)
        metrics[name] = {"max_abs_error": max_abs(error), "max_abs_error_run": max_abs(tr.envelope)}
        series.append(Series(name, "error/samples", s[reached], error[reached], name))
        series += envelope_series(name, tr, "error/envelope")
    t_end, window = params["t_end"], params["window"]
    figure = [
        Panel(f"zbar(s_n) - z(s_n), last {window:g} s", "error/samples", (t_end - window, t_end)),
        Panel("zbar - z, min/max over the run", "error/envelope", (0.0, t_end)),
    ]
    return StudyResult("error-vs-time", dict(params), trajectories, metrics, figure, series)


METRICS = {
    "max_abs_error": "max |zbar(s_n) - z(s_n)| over the sample times",
    "max_abs_error_run": "max |zbar - z| over every step of the run",
}

def draw(recordings: list):
    """Fig. 2: a column per recording (the paper's panels side by side), a row per method."""
    from eplab.figures import time_figure

    return time_figure(recordings, "error")


STUDY = Study("error-vs-time", "Error against time on the normal mode (paper Fig. 2)", PARAMETERS, METRICS, run,
              check=check, figure=draw, figure_of_several=True)
