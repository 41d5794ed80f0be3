"""Work against precision: every method over a range of steps or tolerances.

For each start point (the energy-drift orbit, the normal mode) and each run, the cost
(median wall seconds of `repeats` runs, steps, force evaluations) against the accuracy:
the final-state error against a reference and the largest energy error over the run.

The reference is eplab's own: the normal mode's exact solution (the H2 flow of x0: phi =
p_phi = 0 is invariant and linear, for the truncated and the full model alike), and for the
other orbits Taylor's method in extended precision (eplab.extended) at reference_tol, whose
own error is estimated by the same run at reference_tol / 1000; RKF7(8) at tolerance 1e-15
is reported beside it, the best a double-precision run does. scipy's
solve_ivp(DOP853) runs with eplab's compiled vector field (the kindest baseline for scipy);
its wall time is solve_ivp's alone.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from eplab import extended, tables
from eplab.arguments import shown
from eplab.errors import EplabError
from eplab.integration import Probe, check_run, integrate
from eplab.methods import get_method
from eplab.methods.base import Scipy
from eplab.pendulum import Model
from eplab.studies.base import (
    COMMON,
    PENDULUM_START,
    START_STATE,
    Parameter,
    Study,
    StudyResult,
    check_model,
    check_start,
    model_of,
)
from eplab.style import colour

if TYPE_CHECKING:  # the figure's types; matplotlib loads only when it is drawn
    from matplotlib.figure import Figure

    from eplab.recorded import Recorded

PARAMETERS = {
    **{k: COMMON[k] for k in ("resonance", "w_z", "w_phi", "model", "degree", "eps", "t_end", "h0", "h_max")},
    "orbits": Parameter("start points: energy-drift (z0, phi0, p_phi0 on E0) and/or normal-mode; x0 on a system",
                        list),
    **PENDULUM_START,
    "x0": START_STATE,
    "methods": Parameter("integrators to compare", list),
    "dts": Parameter("steps of the fixed-step methods", list, item=float),
    "tolerances": Parameter("rtol = atol of the adaptive methods", list, item=float),
    "scipy_tolerances": Parameter("rtol = atol of scipy's methods (a Python loop: keep them loose)", list, item=float),
    "repeats": Parameter("timed runs per point; the median wall time is the cost", int, positive=True),
    "reference_tol": Parameter("tolerance of the extended-precision Taylor reference (checked at a thousandth of it)",
                               positive=True),
    "reference_digits": Parameter("0: the reference in long double; 20 to 60: in mpmath at that many digits (minutes)",
                                  int),
    "cost": Parameter("x axis of the figure: wall_s, evaluations or steps", str),
}
ORBITS = ("energy-drift", "normal-mode")
COSTS = {"wall_s": "wall s", "evaluations": "force evaluations", "steps": "steps"}
MEASURES = {"final_error": "final-state error", "energy_error": "max |H - H(0)|"}
CHECK_TOL = 1e-15
TARGETS = (1e-4, 1e-6, 1e-8, 1e-10)


def check(params: dict[str, Any]) -> dict[str, Any]:
    model = check_model(params)
    known = ORBITS if isinstance(model, Model) else ("x0",)
    for name in params["orbits"]:
        if name not in known:
            raise EplabError(f"orbit {shown(name)} is not one of {', '.join(known)}")
    if not isinstance(model, Model):
        check_start(model, params["x0"])
    if params["cost"] not in COSTS:
        raise EplabError(f"cost = {shown(params['cost'])} must be one of {', '.join(COSTS)}")
    for values in ("dts", "tolerances", "scipy_tolerances"):
        if not all(v > 0 for v in params[values]):
            raise EplabError(f"{values} must all be positive")
    for method in map(get_method, params["methods"]):
        for setting in settings(method, params):
            check_run(method, params["t_end"], setting if not method.adaptive else None, params["h_max"])
    digits = params["reference_digits"]
    if digits != 0 and not 20 <= digits <= 60:
        raise EplabError(f"reference_digits = {digits} must be 0 (long double) or 20 to 60 (mpmath)")
    floor = 10.0 ** -(digits - 2) if digits else 1e-30
    if not floor <= params["reference_tol"] <= 1e-16:
        raise EplabError(f"reference_tol = {params['reference_tol']:g} must lie in [{floor:g}, 1e-16]: better than "
                         "double precision, within the reference's own")  # fmt: skip
    return params


def settings(method, params) -> list[float]:
    """What a method's runs vary: its step, or its tolerance."""
    if not method.adaptive:
        return sorted(params["dts"], reverse=True)
    return sorted(params["scipy_tolerances" if isinstance(method, Scipy) else "tolerances"], reverse=True)


def start(model, name: str, params) -> np.ndarray:
    if name == "x0":
        return np.array(params["x0"], dtype=float)
    if name == "normal-mode":
        return model.on_surface(params["E0"], 0.0, 0.0, 0.0, params["surface"])
    return model.on_surface(params["E0"], params["z0"], params["phi0"], params["p_phi0"], params["surface"])


def reference(model, name: str, x0: np.ndarray, params, stop=None, progress=None) -> dict[str, Any] | None:
    """The state at t_end every run is measured against, and how good it is; None if stopped.
    progress(fraction) as it goes (an mpmath reference takes minutes)."""
    t_end = params["t_end"]
    if name == "normal-mode":
        c, s = math.cos(model.frequencies[0] * t_end), math.sin(model.frequencies[0] * t_end)
        state = np.array([c * x0[0] + s * x0[2], 0.0, c * x0[2] - s * x0[0], 0.0])
        return {"state": state, "how": "exact: the H2 flow of x0 (the normal mode)", "error": 0.0}
    system = model.system if isinstance(model, Model) else model
    estimated = extended.estimate(system, x0, t_end, params["reference_tol"], stop, params["reference_digits"], progress)
    if estimated is None:
        return None
    ref, error, error_how = estimated
    check = integrate(model, get_method("rk78"), x0, t_end, rtol=CHECK_TOL, atol=CHECK_TOL, probe=Probe("none"))
    return {
        "state": ref.state,
        "how": ref.how,
        "error": error,
        "error_how": error_how,
        "rk78_difference": float(np.abs(ref.state - check.state).max()),
        "rk78_how": f"against rk78 at rtol = atol = {CHECK_TOL:g}",
    }


def measure(model, method, x0, setting, ref, params, stop) -> dict[str, Any] | None:
    """One point of a curve: cost and accuracy of `method` at one step or tolerance."""
    kw = {"dt": setting} if not method.adaptive else {"rtol": setting, "atol": setting}
    run = lambda probe: integrate(model, method, x0, params["t_end"], h0=params["h0"], h_max=params["h_max"],
                                  probe=probe, stop=stop, **kw)  # fmt: skip
    observed = run(Probe("energy", bins=1, tail=0.0))
    # scipy's clock leaves out the observing; eplab's runs again unobserved, `repeats` times
    timed = [observed] if isinstance(method, Scipy) else [run(Probe("none")) for _ in range(params["repeats"])]
    if any(not t.complete for t in (observed, *timed)):
        return None if stop is not None and stop.is_set() else failure(method, setting, observed)
    return {
        "method": method.name,
        "setting": "dt" if not method.adaptive else "tol",
        "value": setting,
        "steps": observed.steps,
        "rejected": observed.rejected,
        "evaluations": observed.evaluations,
        "wall_s": float(np.median([t.wall_s for t in timed])),
        "final_error": float(np.abs(observed.state - ref["state"]).max()),
        "energy_error": float(np.nanmax(np.abs(observed.envelope))),
    }


def failure(method, setting, trajectory) -> dict[str, Any]:
    return {"method": method.name, "value": setting, "failed": f"{trajectory.status} at t = {trajectory.t:.6g}"}


def run(params, progress=None, stop=None) -> StudyResult:
    progress = progress or (lambda label, fraction: None)
    model = model_of(params)
    methods = [get_method(n) for n in params["methods"]]
    report: dict[str, Any] = {"orbits": {}, "cost": params["cost"]}
    interrupted = False
    for name in params["orbits"]:
        x0 = start(model, name, params)
        k = params["orbits"].index(name)
        ref = reference(model, name, x0, params, stop, lambda f, k=k: progress("reference", (k + f) / len(params["orbits"])))
        if ref is None:
            interrupted = True
            break
        progress("reference", (k + 1) / len(params["orbits"]))
        runs = []
        for method in methods:
            points = settings(method, params)
            for i, setting in enumerate(points):
                row = measure(model, method, x0, setting, ref, params, stop)
                if row is None:
                    interrupted = True
                    break
                runs.append(row)
                progress(method.name, (params["orbits"].index(name) + (i + 1) / len(points)) / len(params["orbits"]))
            if interrupted:
                break
        # keyed by the cost: a ranking by the clock is left out of a replay's comparison, as wall times are
        report["orbits"][name] = {"x0": x0.tolist(), "reference": {**ref, "state": ref["state"].tolist()},
                                  "runs": runs, f"cheapest_by_{params['cost']}": cheapest(runs, params["cost"])}  # fmt: skip
        if interrupted:
            break
    # its figure (log-log, per orbit and measure) is drawn from the report by eplab.figures
    return StudyResult("work-precision", dict(params), {}, {}, [], report=report,
                       interrupted=interrupted)  # fmt: skip


def cheapest(runs: list[dict], cost: str) -> dict[str, list[dict]]:
    """Per accuracy measure and target: every method's cheapest measured run that reached the
    target, cheapest first (measured points only, no interpolation)."""
    out = {}
    for measure_ in MEASURES:
        out[measure_] = []
        for target in TARGETS:
            best: dict[str, dict] = {}
            for r in runs:
                if "failed" not in r and r[measure_] <= target and (r["method"] not in best
                                                                    or r[cost] < best[r["method"]][cost]):  # fmt: skip
                    best[r["method"]] = r
            ranked = sorted(best.values(), key=lambda r: r[cost])
            out[measure_].append({"target": target, "ranking": [
                {"method": r["method"], "setting": f"{r['setting']}={r['value']:g}", cost: r[cost]} for r in ranked]})
    return out

def table(report: dict[str, Any]) -> str:
    """Per orbit its reference, a row per run, and the cheapest run to reach each accuracy."""
    cost = report["cost"]
    lines = []
    for name, orbit in report["orbits"].items():
        ref = orbit["reference"]
        lines.append(f"{name}: x0 = {np.round(orbit['x0'], 6).tolist()}; reference {ref['how']}, "
                     f"its error {ref['error']:.1e}"
                     + (f" ({ref['error_how']}; {ref['rk78_difference']:.1e} {ref['rk78_how']})"
                        if "error_how" in ref else ""))  # fmt: skip
        rows = [("method", "setting", "steps", "evals", "wall ms", "final error", "max |dH|")]
        for r in orbit["runs"]:
            if "failed" in r:
                rows.append((r["method"], f"{r['value']:g}", "-", "-", "-", r["failed"], ""))
                continue
            rows.append((r["method"], f"{r['setting']}={r['value']:g}", str(r["steps"]), str(r["evaluations"]),
                         f"{1e3 * r['wall_s']:.3g}", f"{r['final_error']:.2e}", f"{r['energy_error']:.2e}"))  # fmt: skip
        lines += [tables.columns(rows), ""]
        for measure_, title in MEASURES.items():
            for entry in orbit[f"cheapest_by_{cost}"][measure_]:
                ranking = entry["ranking"]
                if not ranking:
                    lines.append(f"  {title} <= {entry['target']:g}: no run reached it")
                    continue
                first = ranking[0]
                text = f"  {title} <= {entry['target']:g}: {first['method']} ({first['setting']}, {first[cost]:.3g} {COSTS[cost]})"
                if len(ranking) > 1:
                    second = ranking[1]
                    text += f"; next {second['method']} at {second[cost] / first[cost]:.2g}x"
                lines.append(text)
        lines.append("")
    return "\n".join(lines).rstrip()


def draw(recordings: list[Recorded]) -> Figure:
    """Per orbit a row, per accuracy measure a column: log-log error against cost, a line per
    method with a marker per step or tolerance; the legend beside the panels."""
    from matplotlib.figure import Figure

    from eplab import figures as fg

    (rec,) = recordings
    report = rec.summary
    cost = report["cost"]
    measures = {"final_error": "final-state error", "energy_error": r"max $|H - H(0)|$"}
    orbits = {name: o for name, o in report["orbits"].items() if any("failed" not in r for r in o["runs"])}
    fig = Figure(figsize=(fg.PAGE_IN, 2.6 * len(orbits) + 0.3), layout="constrained")
    axes = fig.subplots(len(orbits), len(measures), squeeze=False)
    methods = rec.summary["parameters"]["methods"]
    for i, (name, orbit) in enumerate(orbits.items()):
        runs = [r for r in orbit["runs"] if "failed" not in r]
        for j, (measure, label) in enumerate(measures.items()):
            ax = axes[i, j]
            for k, m in enumerate(methods):
                mine = [r for r in runs if r["method"] == m]
                if mine:
                    ax.loglog([r[cost] for r in mine], [max(r[measure], 1e-16) for r in mine], "-o", ms=2.5,
                              color=np.array(colour(m, k)) / 255, label=m if i == j == 0 else None)  # fmt: skip
            ax.set_xlabel({"wall_s": "wall s", "evaluations": "force evaluations", "steps": "steps"}[cost])
            ax.set_ylabel(label)
            ax.set_title(f"{name} orbit")
    fig.legend(loc="outside right upper", frameon=False, handlelength=1.5)
    return fig


STUDY = Study(
    "work-precision",
    "Work against precision: every method, cost against final-state and energy error",
    PARAMETERS,
    {},
    run,
    check=check,
    progress_labels=lambda params: ["reference", *params["methods"]], table=table, figure=draw, figure_in_recording=True)
