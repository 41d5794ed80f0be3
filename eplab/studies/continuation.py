"""The resonance manifold followed as the energy grows (the paper's closing question).

From E0 on up, every symmetric periodic orbit of the chain (eplab.analysis.symmetric_orbits)
is followed in E0 at fixed eps (eplab.analysis.continuation): its position on Sigma, tr DP^q
and the multipliers, the libration (or escape) rate, the spring's shortest length. Where a
trace crosses 2 or -2 the crossing is located by bisection and classified:

- period doubling: tr = -2;
- exchange of stability: two branches cross tr = 2 in opposite senses at nearly the same E0
  (within EXCHANGE, relative): the chain's elliptic and hyperbolic orbits swap roles;
- tr = 2: one branch alone (a pitchfork, or another chain of the same period touching it);
- saddle-node: two branches end together, traces near 2, where they meet and vanish.

At domain_points energies along the way, d_eps and the chaotic layer through a saddle are
measured as deps-fit measures them; the first energy where the layer shows is the onset.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from eplab import tables
from eplab.analysis.continuation import Branch, Continuer, OrbitPoint
from eplab.analysis.periodic_orbits import distinct_orbits
from eplab.analysis.section_map import SectionMap
from eplab.analysis.symmetric_orbits import FAMILIES, symmetric_orbits
from eplab.errors import EplabError
from eplab.methods import get_method
from eplab.pendulum import Model, Resonance
from eplab.studies.base import Panel, Parameter, Shape, Study, StudyResult, is_full, is_system
from eplab.studies.deps_fit import Task, compile_tasks, measure
from eplab.style import CHAOTIC, ELLIPTIC, GREY, HYPERBOLIC, TRACE_VIEW

if TYPE_CHECKING:  # the figure's types; matplotlib loads only when it is drawn
    from matplotlib.figure import Figure

    from eplab.recorded import Recorded

CONVERGENCE = 0.01  # a bifurcation's E0 at dt and at dt/2 agree to this, relative, or it is flagged
EXCHANGE = 0.05  # two crossings of tr = 2 this close in E0 (relative) are one exchange of stability
MEET = 1e-3  # two branch ends this close in E0 (relative), with |tr - 2| < MEET_TRACE: a saddle-node
MEET_TRACE = 0.1

PARAMETERS = {
    "resonances": Parameter("resonances m:n whose chains are followed", list),
    "eps": Parameter("the small parameter, in (0, 1), fixed along the branches"),
    "model": Parameter("full: the untruncated H; truncated: the expansion to `degree`", str),
    "degree": Parameter("truncation degree; 0 means each resonance's order N", int, at_most=24),
    "E0": Parameter("the energy the branches start from", positive=True),
    "E0_max": Parameter("the energy they stop at, unless something ends them sooner", positive=True),
    "dt": Parameter("step of the section map's method", positive=True),
    "method": Parameter("the fixed-step method of the section map", str),
    "max_points": Parameter("most orbits per branch", int, positive=True, at_most=100000),
    "domain_points": Parameter("energies, geometric from E0 to the branches' end, where d_eps and the chaotic "
                               "layer are measured (as deps-fit does; 0: none)", int, at_most=1000),
    "k_max": Parameter("largest k of M = P^(k q) a d_eps measurement may need", int, positive=True),
    "layer_t": Parameter("time of MEGNO <Y> along the line through a saddle (the chaotic layer)", positive=True),
    "layer_threshold": Parameter("<Y> above which a point of that line counts as chaotic", positive=True),
}

METRICS: dict[str, str] = {}


def check(params: dict[str, Any]) -> dict[str, Any]:
    if is_system(params):
        raise EplabError(f"continuation follows the elastic pendulum's resonance chains; model = "
                         f"{params['model']!r} is a system of `eplab models`")  # fmt: skip
    for name in params["resonances"]:
        r = Resonance.parse(name)
        Model(r, params["eps"], params["degree"] or r.degree, full=is_full(params["model"])).check_energy(params["E0"])
    if not params["E0_max"] > params["E0"]:
        raise EplabError(f"E0_max = {params['E0_max']:g} must exceed E0 = {params['E0']:g}")
    if params["domain_points"] < 0:
        raise EplabError(f"domain_points = {params['domain_points']} must be 0 or more")
    if get_method(params["method"]).adaptive:
        raise EplabError(f"method {params['method']}: the section map needs a fixed-step method")
    return params


def labels(params: dict[str, Any]) -> list[str]:
    return list(params["resonances"])


def start_angle(orbit) -> float:
    slots, _ = FAMILIES[orbit.family]
    return float(np.arctan2(orbit.start[slots[1]], orbit.start[slots[0]]))


def follow_chain(params: dict[str, Any], name: str, progress, stop) -> tuple[list[Branch], list[dict]]:
    """Every branch of the chain of one resonance, and its bifurcations."""
    r = Resonance.parse(name)
    model = Model(r, params["eps"], params["degree"] or r.degree, full=is_full(params["model"]))
    method = get_method(params["method"])
    orbits = distinct_orbits(symmetric_orbits(SectionMap(model, method, params["dt"], params["E0"]), r), 1e-4)
    if not orbits:
        raise EplabError(f"{name}: no symmetric periodic orbit of period {r.period} at E0 = {params['E0']:g}")
    continuer, half = Continuer(model, method, params["dt"]), Continuer(model, method, params["dt"] / 2)
    branches = []
    for i, o in enumerate(orbits):
        if stop is not None and stop.is_set():
            break
        branches.append(continuer.follow(o.family, params["E0"], start_angle(o), o.half_period, params["E0_max"],
                                         params["max_points"], stop))  # fmt: skip
        progress(name, (i + 1) / len(orbits))
    return branches, bifurcations(branches, half)


def domain_task(params: dict[str, Any], name: str, E0: float) -> Task:
    r = Resonance.parse(name)
    return Task(name, params["eps"], params["model"], params["degree"] or r.degree, E0, params["dt"], params["method"],
                params["k_max"], params["layer_t"], params["layer_threshold"])  # fmt: skip


def domains(params: dict[str, Any], name: str, branches: list[Branch], progress, stop) -> dict[str, Any]:
    """d_eps and the chaotic layer through a saddle (deps-fit's measurement) at domain_points
    energies from E0 to where the first branch ends, and the chaotic onset: the first of them
    where the layer shows."""
    top = min(b.points[-1].E0 for b in branches)
    energies = np.geomspace(params["E0"], top, params["domain_points"]) if params["domain_points"] else []
    points, onset = [], None
    for i, E0 in enumerate(energies):
        if stop is not None and stop.is_set():
            break
        got = measure(domain_task(params, name, float(E0)))
        row = {"E0": float(E0), "error": got["error"]}
        if got["error"] is None:
            row.update(d_eps=got["d_eps"], flags=got["flags"], layer=got["layer"]["fraction"], k=got["k"])
            if onset is None and row["layer"] > 0:
                onset = {"E0": float(E0), "after": points[-1]["E0"] if points else None}
        points.append(row)
        progress(name, (i + 1) / len(energies))
    return {"points": points, "chaotic_onset": onset, "layer_t": params["layer_t"]}


def bifurcations(branches: list[Branch], half: Continuer) -> list[dict]:
    """The crossings of every branch, classified and located again at dt/2 (flagged where the
    two differ by more than CONVERGENCE), and the saddle-nodes where two branches end."""
    found = []
    twos = [(i, c) for i, b in enumerate(branches) for c in b.crossings if c.kind == "tr = 2"]
    for i, b in enumerate(branches):
        for c in b.crossings:
            kind = c.kind
            if kind == "tr = 2":
                sense = np.sign(c.after.trace - c.before.trace)
                partner = [j for j, d in twos if j != i and abs(d.E0 / c.E0 - 1) < EXCHANGE
                           and np.sign(d.after.trace - d.before.trace) != sense]  # fmt: skip
                kind = "exchange of stability" if partner else "tr = 2"
            check = half.relocate(b.family, c)
            moved = None if isinstance(check, str) else check.E0 / c.E0 - 1
            flags = ([f"at dt/2: {check}"] if moved is None else
                     [f"E0 at dt/2 differs by {100 * moved:+.2f}%"] if abs(moved) > CONVERGENCE else [])  # fmt: skip
            found.append({"type": kind, "E0": c.E0, "bracket": [c.before.E0, c.after.E0], "branch": i,
                          **({"partner": partner[0]} if kind == "exchange of stability" else {}),
                          "E0_half_dt": None if moved is None else check.E0, "flags": flags,
                          "before": orbit_json(c.before), "after": orbit_json(c.after)})  # fmt: skip
    ends = [(i, b.points[-1]) for i, b in enumerate(branches) if b.end.startswith("ends")]
    for n, (i, p) in enumerate(ends):
        for j, q in ends[n + 1:]:
            if abs(q.E0 / p.E0 - 1) < MEET and max(abs(p.trace - 2), abs(q.trace - 2)) < MEET_TRACE:
                found.append({"type": "saddle-node", "E0": 0.5 * (p.E0 + q.E0), "bracket": sorted([p.E0, q.E0]),
                              "branch": i, "partner": j, "E0_half_dt": None, "flags": ["not checked at dt/2"],
                              "before": orbit_json(p), "after": orbit_json(q)})  # fmt: skip
    return sorted(found, key=lambda f: f["E0"])


def orbit_json(p: OrbitPoint) -> dict[str, Any]:
    return {"E0": p.E0, "kind": p.kind, "trace": p.trace, "k": p.k,
            "multipliers": [[float(np.real(v)), float(np.imag(v))] for v in p.multipliers],
            "points": p.points.tolist(), "radius": radius(p), "half_period": p.half_period,
            "libration": p.libration, "spring": p.spring, "closure": p.closure, "residual": p.residual}  # fmt: skip


def radius(p: OrbitPoint) -> float:
    """The orbit's position on Sigma: the mean distance of its returns from the origin."""
    return float(np.mean(np.hypot(*p.points.T)))


def branch_json(b: Branch) -> dict[str, Any]:
    first = b.points[0]
    return {"family": b.family, "starts": first.kind, "end": b.end, "E0": [first.E0, b.points[-1].E0],
            "points": [orbit_json(p) for p in b.points]}  # fmt: skip


def stability_strips(x: np.ndarray, y: np.ndarray, stable: np.ndarray) -> dict[bool, list[np.ndarray]]:
    """The curve (x, y) cut where its stability changes, each piece under its kind."""
    out: dict[bool, list[np.ndarray]] = {True: [], False: []}
    cuts = np.flatnonzero(stable[1:] != stable[:-1]) + 1
    for lo, hi in zip([0, *cuts], [*cuts, len(x)]):
        piece = np.column_stack([x[max(lo - 1, 0):hi], y[max(lo - 1, 0):hi]])  # joined to the previous piece
        if len(piece) > 1:
            out[bool(stable[lo])].append(piece)
    return out


def drawing(name: str, branches: list[Branch], found: list[dict], domain: dict) -> tuple[Panel, list[Shape]]:
    """Position and trace against ln E0, elliptic and hyperbolic stretches in their colours;
    ln d_eps against ln E0, the chaotic onset marked."""
    slug = name.replace(":", "_")
    shapes = []
    for quantity, value in (("radius", radius), ("trace", lambda p: p.trace)):
        for i, b in enumerate(branches):
            x = np.log([p.E0 for p in b.points])
            y = np.array([value(p) for p in b.points])
            stable = np.array([p.kind == "elliptic" for p in b.points])
            for kind, pieces in stability_strips(x, y, stable).items():
                if pieces:
                    shapes.append(Shape(f"{slug}/{quantity}/branch_{i}_{'elliptic' if kind else 'hyperbolic'}",
                                        "strips", pieces, ELLIPTIC if kind else HYPERBOLIC, 1.2))  # fmt: skip
        if found:
            xy = np.array([[np.log(f["E0"]), f["before"][quantity]] for f in found])
            shapes.append(Shape(f"{slug}/{quantity}/bifurcations", "points", [xy], CHAOTIC, 5.0,
                                [f"{f['type']} at E0 = {f['E0']:.7g}" for f in found], True))  # fmt: skip
    E = np.log([p.E0 for b in branches for p in b.points])
    radii = [radius(p) for b in branches for p in b.points]
    box_x = (float(E.min()), float(E.max()))
    views = [f"{slug}/radius", f"{slug}/trace"]
    boxes = [(*box_x, 0.0, 1.05 * max(radii)), (*box_x, *TRACE_VIEW)]
    names = [f"{name}: mean radius on Sigma", f"{name}: tr DP^q"]
    measured = [p for p in domain["points"] if p["error"] is None]
    if measured:
        xy = np.log([[p["E0"], p["d_eps"]] for p in measured])
        chaotic = np.array([p["layer"] > 0 for p in measured])
        for part, mask, rgb in (("regular", ~chaotic, GREY), ("chaotic", chaotic, CHAOTIC)):
            if mask.any():
                shapes.append(Shape(f"{slug}/d_eps/{part}", "points", [xy[mask]], rgb, 4.0,
                                    [f"E0 = {p['E0']:.5g}: d_eps = {p['d_eps']:.4g}" for p, c in zip(measured, mask) if c]))  # fmt: skip
        views.append(f"{slug}/d_eps")
        boxes.append((*box_x, float(xy[:, 1].min()) - 0.5, float(xy[:, 1].max()) + 0.5))
        names.append(f"{name}: ln d_eps (orange: a chaotic layer at t = {domain['layer_t']:g})")
    panel = Panel(f"{name}: the chain's orbits against ln E0 (green elliptic, red hyperbolic)", name,
                  views=tuple(views), boxes=tuple(boxes), names=tuple(names))  # fmt: skip
    return panel, shapes


def run(params, progress=None, stop=None) -> StudyResult:
    progress = progress or (lambda label, fraction: None)
    report: dict[str, Any] = {}
    figure, shapes, interrupted = [], [], False
    for name in params["resonances"]:
        try:
            compile_tasks([domain_task(params, name, params["E0"])])  # what it runs, one driver a core
            branches, found = follow_chain(params, name, progress, stop)
        except EplabError as e:
            report[name] = {"error": str(e)}
            continue
        domain = domains(params, name, branches, progress, stop)
        interrupted |= any(b.end == "interrupted" for b in branches)
        report[name] = {"branches": [branch_json(b) for b in branches], "bifurcations": found, "domain": domain}
        panel, drawn = drawing(name, branches, found, domain)
        figure.append(panel)
        shapes += drawn
        if stop is not None and stop.is_set():
            interrupted = True
            break
    return StudyResult("continuation", dict(params), {}, {}, figure, shapes=shapes,
                       report={"continuation": report}, interrupted=interrupted)  # fmt: skip

def table(summary: dict[str, Any]) -> str:
    """Per resonance: each branch, where and why it ends; then every bifurcation."""
    branches = [("resonance", "branch", "starts", "orbits", "E0 from", "to", "end")]
    found = [("resonance", "bifurcation", "E0", "bracket", "E0 at dt/2", "tr before", "tr after", "multipliers after",
              "flags")]  # fmt: skip
    for name, r in summary["continuation"].items():
        if "error" in r:
            branches.append((name, "-", "-", "-", "-", "-", r["error"]))
            continue
        for i, b in enumerate(r["branches"]):
            branches.append((name, f"{i} ({b['family']})", b["starts"], str(len(b["points"])), f"{b['E0'][0]:.6g}",
                             f"{b['E0'][1]:.7g}", b["end"]))  # fmt: skip
        for f in r["bifurcations"]:
            mult = ", ".join(f"{re:.6f}{im:+.2g}i" if im else f"{re:.6f}" for re, im in f["after"]["multipliers"])
            half = "-" if f["E0_half_dt"] is None else f"{f['E0_half_dt']:.7g}"
            found.append((name, f"{f['type']} (branch {f['branch']})", f"{f['E0']:.7g}",
                          f"{f['bracket'][1] - f['bracket'][0]:.1e}", half, f"{f['before']['trace']:.7f}",
                          f"{f['after']['trace']:.7f}", mult, "; ".join(f["flags"]) or "-"))  # fmt: skip
    domain = [("resonance", "E0", "d_eps", "chaotic layer", "flags or why not measured")]
    onsets = []
    for name, r in summary["continuation"].items():
        for p in r.get("domain", {}).get("points", []):
            domain.append((name, f"{p['E0']:.6g}", *(("-", "-", p["error"]) if p["error"] else (
                f"{p['d_eps']:.5g}", tables.percent(p["layer"]), "; ".join(p["flags"]) or "-"))))  # fmt: skip
        onset = r.get("domain", {}).get("chaotic_onset")
        if onset:
            onsets.append(f"{name}: a chaotic layer first at E0 = {onset['E0']:.6g}"
                          + (f", none at {onset['after']:.6g}" if onset["after"] else ""))  # fmt: skip
    return "\n".join([tables.columns(branches), "", tables.columns(found) if len(found) > 1 else "no bifurcation found",
                      *(["", tables.columns(domain), *onsets] if len(domain) > 1 else [])])  # fmt: skip


def draw(recordings: list[Recorded]) -> Figure:
    """Per resonance, against E0 (log): each branch's mean radius on Sigma and tr DP^q, green
    where elliptic and red where hyperbolic, the bifurcations marked; d_eps (log) with the
    energies where a chaotic layer shows."""
    from matplotlib.figure import Figure

    from eplab import figures as fg

    (rec,) = recordings
    chains = {name: r for name, r in rec.summary["continuation"].items() if "branches" in r}
    if not chains:
        raise EplabError(f"{rec.path}: no branch was followed: there is nothing to draw")
    fig = Figure(figsize=(fg.PAGE_IN, 1.9 * len(chains) + 0.3), layout="constrained")
    axes = fig.subplots(len(chains), 3, squeeze=False)
    for row, (name, r) in zip(axes, chains.items()):
        for ax, key in zip(row[:2], ("radius", "trace")):
            for b in r["branches"]:
                E0 = np.array([p["E0"] for p in b["points"]])
                y = np.array([p[key] for p in b["points"]])
                stable = np.array([p["kind"] == "elliptic" for p in b["points"]])
                for kind, rgb in ((True, ELLIPTIC), (False, HYPERBOLIC)):
                    ax.plot(E0, np.where(stable == kind, y, np.nan), "-", color=np.array(rgb) / 255)
            for f in r["bifurcations"]:
                ax.plot(f["E0"], f["before"][key], "o", ms=3.5, mfc="none", color="k")
            ax.set_xscale("log")
            ax.set_xlabel("$E_0$")
        row[0].set_ylabel(r"mean radius on $\Sigma$")
        row[1].set_ylabel("tr $DP^q$")
        row[1].set_ylim(*TRACE_VIEW)
        row[1].set_title(rf"{name}, $\varepsilon = {rec.summary['parameters']['eps']:g}$")
        measured = [p for p in r["domain"]["points"] if p["error"] is None]
        if measured:
            E0, d = np.array([[p["E0"], p["d_eps"]] for p in measured]).T
            chaotic = np.array([p["layer"] > 0 for p in measured])
            row[2].loglog(E0, d, "-", color=np.array(GREY) / 255)
            row[2].loglog(E0[~chaotic], d[~chaotic], "o", ms=3.5, color=np.array(GREY) / 255, label="regular")
            if chaotic.any():
                row[2].loglog(E0[chaotic], d[chaotic], "o", ms=3.5, color="tab:orange", label="chaotic layer")
            row[2].legend(loc="upper left", frameon=False)
        row[2].set_xlabel("$E_0$")
        row[2].set_ylabel(r"$d_\varepsilon$")
    return fig


STUDY = Study("continuation", "The chain's periodic orbits followed in E0, and their bifurcations", PARAMETERS,
              METRICS, run, check=check, progress_labels=labels, table=table, figure=draw)  # fmt: skip
