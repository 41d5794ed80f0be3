"""Energy against time (Tuwankotta & Quispel sec. 4.2, their Fig. 3).

4:1, eps = 0.05, start z = 0, phi = 1.55, p_phi = 0 with p_z > 0 from H^3 = H2 = 5;
H(t) - H(0) for t up to 1e5, at full resolution over the last 10 s and as a min/max
envelope over the whole run. The paper: RK4's energy decays, SI's stays bounded and close
to RK78's (dt = 0.01, and dt = 0.05 for its second panel). On a system of eplab.models the
orbit starts at its x0.
"""

from __future__ import annotations

import numpy as np

from eplab.integration import Probe
from eplab.pendulum import Model
from eplab.studies.base import (
    COMMON,
    PENDULUM_START,
    START_STATE,
    Panel,
    Parameter,
    Series,
    Study,
    StudyResult,
    check_methods,
    check_model,
    check_start,
    envelope_series,
    max_abs,
    model_of,
    run_methods,
)

PARAMETERS = {
    **COMMON,
    **PENDULUM_START,
    "x0": START_STATE,
    "tail": Parameter("seconds at the end kept at every step", positive=True),
}


def check(params):
    model = check_model(params)
    if not isinstance(model, Model):
        check_start(model, params["x0"])
    check_methods(params)
    return params


def start(model, params) -> np.ndarray:
    """The paper's start point on E0, or a system's x0."""
    if isinstance(model, Model):
        return model.on_surface(params["E0"], params["z0"], params["phi0"], params["p_phi0"], params["surface"])
    return np.array(params["x0"], dtype=float)


# the paper's CPU seconds for t = 1e5, by dt (its sec. 4.2); RK78 ran with its own steps
PAPER_CPU_S = {0.01: {"rk78": 667.42, "rk4": 377.35, "si": 807.01}, 0.05: {"si": 149.74, "rk4": 76.07}}


def run(params, progress=None, stop=None) -> StudyResult:
    model = model_of(params)
    methods = check_methods(params)
    x0 = start(model, params)
    h0 = float(model.energy(x0)[0])
    t_end, tail = params["t_end"], min(params["tail"], params["t_end"])  # a tail longer than the run is the run
    probe = Probe("energy", bins=params["bins"], tail=tail)
    trajectories = run_methods(model, methods, x0, params, probe, progress, stop)
    metrics, series = {}, []
    for name, (tr,) in trajectories.items():
        metrics[name] = {
            "max_abs_energy_error": max_abs(tr.envelope),
            "final_energy_error": float(model.energy(tr.state)[0] - h0),
        }
        series.append(Series(name, "energy/tail", tr.tail[:, 0], tr.tail[:, -1], name))
        series += envelope_series(name, tr, "energy/envelope")
    figure = [
        Panel(f"H - H(0), last {tail:g} s", "energy/tail", (t_end - tail, t_end)),
        Panel("H - H(0), min/max over the run", "energy/envelope", (0.0, t_end)),
    ]
    return StudyResult("energy-drift", dict(params), trajectories, metrics, figure, series)


METRICS = {"max_abs_energy_error": "max |H - H(0)| over the run", "final_energy_error": "H - H(0) at the end"}

def draw(recordings: list):
    """Fig. 3: a column per recording (the paper's panels side by side), a row per method."""
    from eplab.figures import time_figure

    return time_figure(recordings, "energy")


STUDY = Study("energy-drift", "Energy against time (paper Fig. 3)", PARAMETERS, METRICS, run, check=check,
              figure=draw, figure_of_several=True)
