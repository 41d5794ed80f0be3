"""The stepwise precession of the resonant swinging spring (Holm & Lynch, SIAM J. Appl. Dyn.
Syst. 1 (2002) 44), measured against its three-wave prediction.

At its 2:1 resonance a swinging spring trades its energy between the swing and the spring,
and the swing plane turns in steps, one per exchange. From the start state, the three-wave
modulation equations (eplab.analysis.precession) predict the period T of the exchange and the
step of the azimuth; every method integrates the orbit, and the period and step are read off
its samples between the minima of the spring's action. The averaging is first order: the
measured step departs from the prediction by O(A), relative, at amplitude A.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from eplab.analysis.precession import Measured, Modulation, Spring, measure
from eplab.arguments import shown
from eplab.errors import EplabError
from eplab.integration import Probe
from eplab.studies.base import (
    COMMON,
    Panel,
    Parameter,
    Series,
    Study,
    StudyResult,
    check_methods,
    check_start,
    is_system,
    max_abs,
    model_of,
    run_methods,
)

PARAMETERS = {
    **{k: COMMON[k] for k in ("model", "t_end", "dt", "methods", "rtol", "atol", "h0", "h_max", "bins")},
    "x0": Parameter("the start state (x, y, z, p_x, p_y, p_z), near the hanging equilibrium", list, item=float,
                    belongs="system"),
    "sample_dt": Parameter("spacing of the samples the period and the step are read from", positive=True),
}


def check(params: dict[str, Any]) -> dict[str, Any]:
    if not is_system(params):
        raise EplabError(f"model = {shown(params['model'])} is not a swinging spring: the precession is measured on "
                         "a system of `eplab models` (swinging-spring)")  # fmt: skip
    system = model_of(params)
    spring = Spring.of(system)
    check_start(system, params["x0"])
    period = Modulation.of(spring, params["x0"]).period  # refuses the equilibrium itself
    check_methods(params)
    if not params["t_end"] > 2 * period:
        raise EplabError(f"t_end = {params['t_end']:g} holds fewer than two periods of the exchange "
                         f"(predicted T = {period:.4g}); the step is read between minima")  # fmt: skip
    if not params["sample_dt"] < params["t_end"] / 10:
        raise EplabError(f"sample_dt = {params['sample_dt']:g} must be below t_end / 10")
    return params


def run(params, progress=None, stop=None) -> StudyResult:
    system = model_of(params)
    spring = Spring.of(system)
    methods = check_methods(params)
    x0 = np.array(params["x0"], dtype=float)
    predicted = Modulation.of(spring, x0)
    t_end = params["t_end"]
    s = params["sample_dt"] * np.arange(int(t_end / params["sample_dt"] * (1 + 1e-12)) + 1)
    probe = Probe("energy", bins=params["bins"], tail=0.0, samples=s)
    trajectories = run_methods(system, methods, x0, params, probe, progress, stop)
    period, step = predicted.period, predicted.step
    metrics, series = {}, []
    for name, (tr,) in trajectories.items():
        reached = np.all(np.isfinite(tr.sampled), axis=1)
        t, states = s[reached], tr.sampled[reached]
        try:
            found = measure(spring, t, states)
        except EplabError:  # an orbit stopped or failed before two minima: nothing to read, the run kept
            found = Measured(float("nan"), float("nan"), 0)
        metrics[name] = {
            "period": found.period,
            "step": found.step,
            "periods": found.periods,
            "period_error": (found.period - period) / period,
            "step_error": (found.step - step) / step,
            "max_abs_energy_error": max_abs(tr.envelope),
        }
        series.append(Series(name, "azimuth/phi", t, spring.azimuth(states), name))
        series.append(Series(name, "springing/share", t, 2 * spring.springing(states) / predicted.N, name))
    figure = [
        Panel(f"the swing plane's azimuth phi: predicted steps of {step:.5f} every {period:.2f}", "azimuth/phi",
              (0.0, t_end)),
        Panel("the spring's share of the action, 2 |c|^2 / N", "springing/share", (0.0, t_end)),
    ]  # fmt: skip
    report = {
        "predicted": {"period": period, "step": step, "N": predicted.N, "J": predicted.J, "H_bar": predicted.H_bar,
                      "Z_range": list(predicted.roots[:2])},
        "spring": {"w": spring.w, "lam": spring.lam, "kappa": spring.kappa, "hanging": spring.hanging},
    }  # fmt: skip
    return StudyResult("precession", dict(params), trajectories, metrics, figure, series, report=report)


METRICS = {
    "period": "period of the spring's action |c|^2, mean over whole periods",
    "step": "the azimuth's advance per period (radians)",
    "periods": "whole periods the means are over",
    "period_error": "(measured - predicted) / predicted period",
    "step_error": "(measured - predicted) / predicted step",
    "max_abs_energy_error": "max |H - H(0)| over the run",
}

def table(summary: dict[str, Any]) -> str:
    """A row per method, and the three-wave prediction they are measured against."""
    from eplab import tables

    p = summary["predicted"]
    return (tables.methods(summary, list(METRICS))
            + f"\npredicted (three-wave): period {p['period']:.6g}, step {p['step']:.6g} rad, J = {p['J']:.4g}")


STUDY = Study("precession", "Stepwise precession of the resonant swinging spring (Holm & Lynch 2002)", PARAMETERS,
              METRICS, run, check=check, table=table)
