"""Poincare sections Sigma = {z = 0, p_z > 0} in the (phi, p_phi) plane (paper sec. 4.3, Fig. 4).

Start points lie in Sigma on H2 = E0 (the paper's choice) or, with surface = "H", on the energy
surface of the integrated Hamiltonian (the paper's open question). Every method integrates
the same ensemble of orbits, in parallel over orbits; each crossing is located to the
method's own accuracy (eplab/orbits.py: crossing) and the orbit continues from its
full step. The paper: SI draws the 4:1 island chain as RK78 does, at half the cost; RK4
fails everywhere, and RK78 fails for 4:3 and 3:1, whose slower dynamics need longer runs.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from eplab.analysis.mid_line import mid_line
from eplab.arguments import shown
from eplab.errors import EplabError
from eplab.integration import Probe, integrate_ensemble, prepare, system_of
from eplab.pendulum import Model
from eplab.studies.base import (
    COMMON,
    Panel,
    Parameter,
    PointSet,
    Series,
    Study,
    StudyResult,
    check_methods,
    max_abs,
    model_of,
)
from eplab.style import orbit_colour

if TYPE_CHECKING:  # the figure's types; matplotlib loads only when it is drawn
    from matplotlib.figure import Figure

    from eplab.recorded import Recorded

PARAMETERS = {
    **COMMON,
    "E0": Parameter("energy of the start points", positive=True),
    "surface": Parameter("H2: start on H2 = E0 (the paper); H: on H = E0 of the integrated model", str, belongs="pendulum"),
    "start": Parameter("ray: `orbits` points along p_phi = 0 over `ray`; points: the list `points`", str),
    "orbits": Parameter("number of orbits on the ray", int, positive=True, at_most=1e5),
    "ray": Parameter("[phi_lo, phi_hi] of the start points on p_phi = 0", list, item=float),
    "points": Parameter("start points [[phi, p_phi], ...] when start = points", list, item=list),
    "slice": Parameter("a system's other section coordinates (q[2:], p[2:]), fixed for every start point: [] on two "
                       "degrees of freedom; on more, the start points lie in this 2-D slice and the section is drawn "
                       "projected onto (q[1], p[1])", list, item=float, belongs="system", empty=True),
    "zoom": Parameter("[phi_lo, phi_hi, p_phi_lo, p_phi_hi] of the zoom panel (the paper's blow-up)", list,
                      item=float),
}

METRICS = {
    "crossings": "section points, all orbits",
    "max_abs_energy_error": "max |H - H(0)| over every step of every orbit",
    "orbit_steps_per_s": "orbit-steps per wall second (orbits run in parallel)",
}

# the paper's CPU seconds for the 4:1 section over 5e3 s (sec. 4.3)
PAPER_CPU_S = {"rk78": 34.92, "si": 16.35}


def start_points(model, params) -> np.ndarray:
    if not isinstance(model, Model):  # a system: points (q[1], p[1]) of its section q[0] = 0 on H = E0
        return system_start_points(model, params)
    if params["start"] == "ray":
        lo, hi = _pair(params, "ray")
        planar = [[phi, 0.0] for phi in np.linspace(lo, hi, params["orbits"])]
    elif params["start"] == "points":
        planar = params["points"]
    else:
        raise EplabError(f"start = {shown(params['start'])} must be 'ray' or 'points'")
    if params["surface"] not in ("H2", "H"):
        raise EplabError(f"surface = {shown(params['surface'])} must be 'H2' or 'H'")
    X0 = []
    for k, (phi, p_phi) in enumerate(planar):
        try:
            X0.append(model.in_section(params["E0"], phi, p_phi, params["surface"]))
        except EplabError as e:
            raise EplabError(f"start point {k}: {e}") from None
    return np.array(X0)


def in_slice(system, pairs, rest) -> np.ndarray:
    """Points of a system's section in all its coordinates (q[1:], p[1:]): the pairs (q[1], p[1])
    given, the others (q[2:], p[2:]) fixed at `rest` (the recipe's slice)."""
    d = system.degrees
    if len(rest) != 2 * d - 4:
        others = ", ".join(map(str, (*system.q[2:], *system.p[2:])))
        raise EplabError(f"slice = {list(rest)} must have {2 * d - 4} values" + (f" ({others})" if others else "")
                         + f": {system.name} has {d} degrees of freedom")  # fmt: skip
    xy = np.asarray(pairs, dtype=float).reshape(-1, 2)
    rest = np.broadcast_to(np.asarray(rest, dtype=float), (len(xy), 2 * d - 4))
    return np.column_stack([xy[:, :1], rest[:, : d - 2], xy[:, 1:], rest[:, d - 2 :]])


def drawn(model, crossings: np.ndarray) -> np.ndarray:
    """The crossing rows' (q[1], p[1]), the section's drawn plane: (Phi, P_phi) on the pendulum."""
    d = system_of(model).degrees
    return crossings[:, [1, d]]


def system_start_points(system, params) -> np.ndarray:
    if params["start"] != "points":
        raise EplabError("a system's section starts from its `points` (start = points)")
    X0 = system.lift(in_slice(system, params["points"], params["slice"]), params["E0"])
    off = np.flatnonzero(~np.all(np.isfinite(X0), axis=1))
    if off.size:
        raise EplabError(f"start point {off[0]} {params['points'][off[0]]} is off the level H = {params['E0']:g}")
    return X0


def _pair(params, name):
    if len(params[name]) != 2:
        raise EplabError(f"{name} must be [lo, hi], got {params[name]}")
    return params[name]


TEX = {"phi": r"\phi", "p_phi": r"p_\phi"}  # axis labels of the pendulum's coordinates
SERIES_POINTS = 4096  # per orbit; a longer run logs a min/max envelope of H - H(0), not a thinned copy


def energy_series(method: str, k: int, c: np.ndarray, t_end: float) -> list[Series]:
    """H - H(0) at orbit k's crossings: every one, or min and max in SERIES_POINTS / 2 time bins."""
    if len(c) <= SERIES_POINTS:
        return [Series(method, f"energy/orbit_{k}", c[:, 0], c[:, -1], f"orbit {k}", orbit=k)] if len(c) else []
    bins = SERIES_POINTS // 2
    which = np.minimum((c[:, 0] / (t_end / bins)).astype(int), bins - 1)
    starts = np.flatnonzero(np.r_[True, np.diff(which) != 0])  # crossing times are sorted
    centres = (which[starts] + 0.5) * (t_end / bins)
    return [
        Series(method, f"energy/orbit_{k}/{edge}", centres, reduce.reduceat(c[:, -1], starts), f"orbit {k} {edge}", orbit=k)
        for edge, reduce in (("min", np.minimum), ("max", np.maximum))
    ]


def unroll(zoom, metrics: dict, points: list[PointSet]) -> tuple[list[PointSet], list[Panel], dict]:
    """The zoom unrolled: the orbits through the zoom box in (theta, h) about the chain's
    mid-line, fitted to the regular ones among them of the method that keeps the energy best;
    every method's points of those orbits drawn on that one line, so a drift shows as a smear.
    The view spans the chain's orbits and the invariant curve next to them on either side; h
    is drawn as (h - centre) / half, the view's middle and half its height."""
    error = lambda m: metrics[m]["max_abs_energy_error"] if math.isfinite(metrics[m]["max_abs_energy_error"]) else math.inf
    reference = min(points, key=lambda p: error(p.method))
    x0, x1, y0, y1 = zoom
    x, y = reference.xy[:, 0], reference.xy[:, 1]
    near = np.unique(reference.orbit[(x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)])
    mine = np.isin(reference.orbit, near)
    try:
        line = mid_line(reference.xy[mine], reference.orbit[mine])
    except EplabError as e:
        return [], [], {"reference": reference.method, "reason": str(e)}
    h, which = line.level(reference.xy[mine]), reference.orbit[mine]
    chain = ~np.isin(which, line.orbits)  # the orbits in the islands (or chaotic), if any
    lo, hi = (h[chain].min(), h[chain].max()) if chain.any() else (h.min(), h.max())
    if chain.any():  # framed by the nearest invariant curve on either side
        levels = np.array([np.median(h[which == k]) for k in line.orbits])
        lo, hi = max(levels[levels < lo], default=lo), min(levels[levels > hi], default=hi)
    centre, half = 0.5 * (lo + hi), 0.6 * (hi - lo)  # a tenth of the span free at either edge
    unrolled = []
    for p in points:  # (theta, (h - centre) / half): a view in rerun keeps x and y at one scale
        keep = np.isin(p.orbit, near) & np.all(np.isfinite(p.xy), axis=1)
        theta_h = line.unrolled(p.xy[keep])
        theta_h[:, 1] = (theta_h[:, 1] - centre) / half
        unrolled.append(PointSet(p.method, "unrolled", theta_h, p.orbit[keep], p.t[keep]))
    panel = Panel(f"unrolled: theta, (h - {centre:.3g}) / {half:.2g}", "unrolled", box=(-math.pi, math.pi, -1.0, 1.0))
    report = {"reference": reference.method, "orbits": near.tolist(), "regular": list(line.orbits), "r0": line.r0,
              "centre": float(centre), "half": float(half)}  # fmt: skip
    return unrolled, [panel], report


def run(params, progress=None, stop=None) -> StudyResult:
    model = model_of(params)
    methods = check_methods(params)
    if len(params["zoom"]) != 4:
        raise EplabError(f"zoom must be [phi_lo, phi_hi, p_phi_lo, p_phi_hi], got {params['zoom']}")
    X0 = start_points(model, params)
    probe = Probe("energy", bins=params["bins"], tail=0.0, section=True)
    trajectories, metrics, series, points = {}, {}, [], []
    prepare(model, methods, X0, probe, params["rtol"])  # compile before the clocks start
    for method in methods:  # one after the other: each ensemble already uses every core
        orbits = integrate_ensemble(
            model, method, X0, params["t_end"], dt=params["dt"], rtol=params["rtol"], atol=params["atol"],
            h0=params["h0"], h_max=params["h_max"], probe=probe, stop=stop,
            progress=(lambda f, name=method.name: progress(name, f)) if progress else None,
        )  # fmt: skip
        trajectories[method.name] = orbits
        crossings = [tr.crossings for tr in orbits]
        metrics[method.name] = {
            "crossings": sum(len(c) for c in crossings),
            "max_abs_energy_error": max(max_abs(tr.envelope) for tr in orbits),
            "orbit_steps_per_s": sum(tr.steps for tr in orbits) / sum(tr.wall_s for tr in orbits),
        }
        every = np.concatenate(crossings)
        orbit = np.concatenate([np.full(len(c), k) for k, c in enumerate(crossings)])
        order = np.argsort(every[:, 0], kind="stable")
        points.append(PointSet(method.name, "section", drawn(model, every[order]), orbit[order], every[order, 0]))
        series += [s for k, c in enumerate(crossings) for s in energy_series(method.name, k, c, params["t_end"])]
    if isinstance(model, Model):
        radius = 1.05 * math.sqrt(2.0 * params["E0"] / model.frequencies[1])
    else:  # the points drawn, with a margin
        every = np.concatenate([p.xy for p in points]) if points else np.zeros((1, 2))
        radius = 1.05 * float(np.nanmax(np.abs(every), initial=1e-3))
    # the unrolled view is about the pendulum's chain round the origin
    unrolled, unrolled_panel, report = unroll(params["zoom"], metrics, points) if isinstance(model, Model) else (
        [], [], {"reason": "a system's section is not unrolled"})  # fmt: skip
    x, y = coordinates(model)
    projected = "" if system_of(model).degrees == 2 else ", projected"
    figure = [
        Panel("zoom", "section", box=tuple(params["zoom"])),
        *unrolled_panel,
        Panel(f"section ({x}, {y}){projected}", "section", box=(-radius, radius, -radius, radius)),
        Panel("H - H(0) at the crossings", "energy", t_range=(0.0, params["t_end"])),
    ]
    return StudyResult("poincare-section", dict(params), trajectories, metrics, figure, series, points + unrolled,
                       report={"unrolled": report, "coordinates": [x, y]})  # fmt: skip


def coordinates(model) -> tuple[str, str]:
    """The section's two coordinates: (phi, p_phi) of the pendulum's Sigma, (q[1], p[1]) of a system's."""
    return ("phi", "p_phi") if isinstance(model, Model) else (str(model.q[1]), str(model.p[1]))

def draw(recordings: list[Recorded]) -> Figure:
    """Fig. 4 and 5: a column per method; the section in (phi, p_phi), the zoom, and the zoom
    unrolled about the chain's mid-line (where the study could fit one)."""
    from matplotlib.figure import Figure

    from eplab import figures as fg

    (rec,) = recordings
    methods = fg.methods_of(rec)
    zoom = rec.summary["parameters"]["zoom"]
    unrolled = rec.summary.get("unrolled", {})
    rows = 3 if "half" in unrolled else 2
    fig = Figure(figsize=(fg.PAGE_IN, fg.PAGE_IN / len(methods) * rows + 0.4), layout="constrained")
    axes = fig.subplots(rows, len(methods), squeeze=False)
    for j, m in enumerate(methods):
        panels = [("section", axes[0, j], None), ("section", axes[1, j], zoom)]
        if rows == 3:
            c, w = unrolled["centre"], unrolled["half"]
            panels.append(("unrolled", axes[2, j], (-math.pi, math.pi, c - w, c + w)))
        for quantity, ax, box in panels:
            xy, orbit = rec.points[f"{fg.root_of(rec.study)}/{m}/{quantity}"]
            if quantity == "unrolled":  # recorded as (h - centre) / half
                xy = np.column_stack([xy[:, 0], c + w * xy[:, 1]])
            if box is not None:  # what the panel shows: a zoom holds a small part of a million points
                inside = (xy[:, 0] >= box[0]) & (xy[:, 0] <= box[1]) & (xy[:, 1] >= box[2]) & (xy[:, 1] <= box[3])
                xy, orbit = xy[inside], orbit[inside]
            for k in np.unique(orbit):  # markers of one Line2D per orbit: ten times faster than a scatter
                ax.plot(*xy[orbit == k].T, linestyle="none", marker=".", markersize=0.4, markeredgewidth=0,
                        color=np.array(orbit_colour(int(k))) / 255, rasterized=True)  # fmt: skip
            if quantity == "unrolled":
                ax.set_xlabel(r"$\theta = \arg(\phi + i p_\phi)$")
                ax.set_ylabel(r"$h$ (about the mid-line)")
            else:
                x, y = rec.summary.get("coordinates", ["phi", "p_phi"])
                ax.set_xlabel(f"${TEX.get(x, x)}$")
                ax.set_ylabel(f"${TEX.get(y, y)}$")
            if box is not None:
                ax.set_xlim(box[0], box[1])
                ax.set_ylim(box[2], box[3])
            else:
                ax.set_aspect("equal")
        axes[0, j].set_title(m)
        axes[0, j].indicate_inset((zoom[0], zoom[2], zoom[1] - zoom[0], zoom[3] - zoom[2]), edgecolor="0.4")
    return fig


STUDY = Study("poincare-section", "Poincare section z = 0, p_z > 0 (paper Fig. 4)", PARAMETERS, METRICS, run, figure=draw)
