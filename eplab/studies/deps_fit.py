"""The size of the resonance domain d_eps against eps, and the fit of its exponent (paper
sec. 4.4, Table 1 and Fig. 6).

Each (resonance, eps, method) is two tasks: eplab.analysis.resonance_domain at dt and at dt/2
(they must agree to CONVERGENCE or the point is flagged). Tasks are independent: they run on a
dask cluster (eplab.tasks), and each finished task is cached on disk, so an interrupted fit
resumes. A task that fails is a message for that (resonance, eps); the fit goes on.

The fit. At the larger eps of the paper's window the domain is not asymptotic (it saturates,
or a chaotic layer thickens it), and a straight line through ln d_eps against ln eps misses
the exponent. Only eps^2 E0 enters the dynamics (H_eps(sY) = s^2 H_(eps s)(Y), docs/model.md), so
d_eps = A eps^p (1 + c eps^2 + ...): the headline exponent p is the least-squares fit of
ln d_eps = ln A + p ln eps + c eps^2 over the `fit_points` smallest eps with a measured
d_eps. Beside it: the plain power law over the same window and over the whole grid, and every
local slope between neighbouring eps.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from eplab import tables
from eplab.analysis.periodic_orbits import wrap
from eplab.arguments import shown
from eplab.errors import EplabError
from eplab.methods import get_method
from eplab.pendulum import Model, Resonance
from eplab.studies.base import Panel, Parameter, Shape, Study, StudyResult, fit_line, is_full
from eplab.style import CHAOTIC, ELLIPTIC, GREY, HYPERBOLIC
from eplab.tasks import TaskCache, run_tasks

if TYPE_CHECKING:  # the figure's types; matplotlib loads only when it is drawn
    from matplotlib.figure import Figure

    from eplab.recorded import Recorded

CONVERGENCE = 0.01  # d_eps at dt and at dt/2 agree to this, relative, or the point is flagged
STRIP_POINTS = 1500  # points kept per separatrix branch for the recording
LAYER_SPAN = 1.5  # the chaotic layer is measured on the radial line through a saddle, +-1.5 d_eps

# Tuwankotta & Quispel, Table 1: the numerical log_eps(d_eps) they fitted by hand-tuned orbits
PAPER_EXPONENT = {"4:1": 0.5091568, "6:1": 1.5079998, "4:3": 1.4478968, "3:1": 2.0898136}

PARAMETERS = {
    "resonances": Parameter("resonances m:n to measure", list),
    "eps": Parameter("the eps grid, every value in (0, 1)", list, item=float),
    "floors": Parameter("m:n=eps: no point of that resonance below that eps (its cost grows like eps^(-N/2))",
                        list, empty=True),
    "model": Parameter("truncated: the expansion to `degree` (the paper); full: the untruncated H; both: each, "
                       "side by side", str),
    "degree": Parameter("truncation degree; 0 means each resonance's order N", int, at_most=24),
    "E0": Parameter("the energy level H = E0 of the section map", positive=True),
    "dt": Parameter("step of the section map's method (the check reruns at dt/2)", positive=True),
    "methods": Parameter("fixed-step methods to measure with", list),
    "resonance_methods": Parameter("m:n=method: that resonance measured with this method in place of `methods` "
                                   "(one whose libration SI's step spoils)", list, empty=True),
    "fit_points": Parameter("the headline fit uses this many of the smallest eps measured", int, positive=True),
    "k_max": Parameter("largest k of M = P^(k q) a task may need (cost ~ k ~ eps^(-N/2))", int, positive=True),
    "layer_t": Parameter("time of MEGNO <Y> along the line through a saddle (the chaotic layer)", positive=True),
    "layer_threshold": Parameter("<Y> above which a point of that line counts as chaotic", positive=True),
    "workers": Parameter("worker processes of the local cluster (0: one per core)", int, at_most=512),
    "cache": Parameter("directory of finished tasks (empty: no cache)", str, path=True),
}

METRICS: dict[str, str] = {}


def check(params: dict[str, Any]) -> dict[str, Any]:
    if params["model"] not in ("truncated", "full", "both"):
        raise EplabError(f"model = {shown(params['model'])} must be truncated, full or both")
    resonances = [Resonance.parse(r) for r in params["resonances"]]
    for eps in params["eps"]:
        for r in resonances:
            for m in models(params):
                model = Model(r, eps, params["degree"] or r.degree, full=is_full(m))  # checks eps, degree
                model.check_energy(params["E0"])
    params["resonances"] = [str(r) for r in resonances]
    params["floors"] = [f"{r}={float(eps):g}" for r, eps in per_resonance(params, "floors", "eps, such as 3:1=0.03",
                                                                             float).items()]  # fmt: skip
    params["resonance_methods"] = [f"{r}={m}" for r, m in per_resonance(params, "resonance_methods",
                                                                        "method, such as 8:1=bm6", get_method).items()]  # fmt: skip
    for name in {m for r in params["resonances"] for m in methods_of(params, r)}:
        if get_method(name).adaptive:
            raise EplabError(f"method {name}: the section map needs a fixed-step method")
    if params["workers"] < 0:
        raise EplabError(f"workers = {params['workers']} must be 0 (one per core) or more")
    if params["fit_points"] < 3:
        raise EplabError(f"fit_points = {params['fit_points']} must be at least 3 (ln A, p and c are fitted)")
    params["eps"] = sorted(set(params["eps"]))
    return params


def per_resonance(params: dict[str, Any], key: str, what: str, parse) -> dict[str, Any]:
    """A list of m:n=value (floors, resonance_methods) by resonance, each at most once, its value
    one that parse reads. A resonance the run does not measure has nothing to set: its entry is
    left out (`--set resonances=4:1` on a recipe that sets 6:1's floor)."""
    out: dict[str, Any] = {}
    for item in params[key]:
        name, _, value = item.partition("=")
        try:
            r = str(Resonance.parse(name.strip()))
            parse(value.strip())
        except ValueError:
            raise EplabError(f"{key}: {shown(item)} is not m:n={what}") from None
        except EplabError as e:
            raise EplabError(f"{key}: {shown(item)} is not m:n={what}: {e}") from None
        if r in out:
            raise EplabError(f"{key}: {r} is given twice")
        out[r] = value.strip()
    return {r: v for r, v in out.items() if r in params["resonances"]}


def given_for(params: dict[str, Any], key: str, resonance: str) -> str | None:
    return next((item.split("=")[1] for item in params[key] if item.split("=")[0] == resonance), None)


def floor_of(params: dict[str, Any], resonance: str) -> float:
    return float(given_for(params, "floors", resonance) or 0.0)


def methods_of(params: dict[str, Any], resonance: str) -> list[str]:
    """The methods a resonance is measured with: its own from resonance_methods, else `methods`."""
    own = given_for(params, "resonance_methods", resonance)
    return [own] if own else params["methods"]


@dataclass(frozen=True)
class Task:
    """d_eps of one resonance at one eps, measured with one method at one step dt."""

    resonance: str
    eps: float
    model: str
    degree: int
    E0: float
    dt: float
    method: str
    k_max: int
    layer_t: float
    layer_threshold: float

    @property
    def cost(self) -> float:
        return self.eps ** (-Resonance.parse(self.resonance).order / 2) / self.dt  # M's k grows like eps^(-N/2)

    @property
    def label(self) -> str:
        full = " full" if self.model == "full" else ""
        return f"{self.method} {self.resonance}{full} eps={self.eps:.4g} dt={self.dt:g}"

    def key(self) -> str:
        # the method's data, not only its name: a user's own method may reuse a name
        return json.dumps([asdict(self), repr(get_method(self.method))], sort_keys=True)


def models(params: dict[str, Any]) -> list[str]:
    return ["truncated", "full"] if params["model"] == "both" else [params["model"]]


def pairs(params: dict[str, Any]) -> list[tuple[Task, Task]]:
    """Per (model, method, resonance, eps): its task at dt and its check at dt/2."""
    out = []
    for model in models(params):
        for r in params["resonances"]:
            for m in methods_of(params, r):
                for eps in (e for e in params["eps"] if e >= floor_of(params, r) * (1 - 1e-12)):
                    task = Task(r, eps, model, params["degree"] or Resonance.parse(r).degree, params["E0"],
                                params["dt"], m, params["k_max"], params["layer_t"], params["layer_threshold"])  # fmt: skip
                    out.append((task, replace(task, dt=task.dt / 2, layer_t=0.0)))  # the check: no layer
    return out


def fit_key(name: str, method: str, params: dict[str, Any], model: str | None = None) -> str:
    """A fit's name in the report: the resonance, and its method and model where there are several."""
    return " ".join([name, *([method] if len(params["methods"]) > 1 else []),
                     *([model] if model and params["model"] == "both" else [])])  # fmt: skip


def labels(params: dict[str, Any]) -> list[str]:
    return [t.label for pair in pairs(params) for t in pair]


def measure(task: Task, report=None) -> dict[str, Any]:
    """d_eps at the task's dt with everything a reviewer needs to see how."""
    from eplab.analysis.chaos import layer_across
    from eplab.analysis.resonance_domain import resample, resonance_domain
    from eplab.analysis.section_map import SectionMap

    t0 = time.perf_counter()
    resonance = Resonance.parse(task.resonance)
    model = Model(resonance, task.eps, task.degree, full=task.model == "full")
    out: dict[str, Any] = {"task": asdict(task), "error": None}
    P = SectionMap(model, get_method(task.method), task.dt, task.E0)
    try:
        d = resonance_domain(P, resonance, k_max=task.k_max, progress=report)
    except EplabError as e:
        out.update(error=f"{e} (dt = {task.dt:g})", wall_s=time.perf_counter() - t0)
        return out
    chain = d.chain
    if task.layer_t > 0:
        layer = layer_across(P, chain.hyperbolic[0].xy, LAYER_SPAN * d.d_eps, task.layer_t, task.layer_threshold)
        inward, outward = layer.extent
        out["layer"] = {"inward": inward / d.d_eps, "outward": outward / d.d_eps, "fraction": layer.width / d.d_eps,
                        "s": layer.s.tolist(), "xy": layer.xy.tolist(), "megno": layer.megno.tolist(),
                        "chaotic": layer.chaotic.tolist()}  # fmt: skip
    out.update(
        d_eps=d.d_eps, d_eps_check=d.d_check, island_widths=d.widths, flags=list(d.flags),
        k=chain.k, libration=chain.libration, twist_radius=chain.twist.radius, twist_slope=chain.twist.slope,
        periodic_points=[
            {"kind": p.kind, "xy": p.xy.tolist(), "trace": p.trace,
             "eigenvalues": [complex(v).real if abs(complex(v).imag) < 1e-14 else [complex(v).real, complex(v).imag]
                             for v in p.eigenvalues],
             "residuals": list(p.residuals)}
            for p in chain.elliptic + chain.hyperbolic
        ],
        separatrices=[{"side": s.side, "join": s.join, "points": resample(s.points, STRIP_POINTS).tolist()}
                      for s in d.separatrices],
        wall_s=time.perf_counter() - t0,
    )  # fmt: skip
    return out


def point(measured: dict[str, Any], check: dict[str, Any]) -> dict[str, Any]:
    """One (resonance, eps): the measurement at dt with its check at dt/2 (flagged where they
    differ by more than CONVERGENCE); a failure of either is the point's."""
    wall = measured.get("wall_s", 0.0) + check.get("wall_s", 0.0)  # a task lost with its worker has no clock
    # the failure that stopped the pair, not the "not run" of the one it called off
    failed = sorted((r for r in (measured, check) if r["error"] is not None), key=lambda r: bool(r.get("skipped")))
    if failed:
        return {"task": measured["task"], "error": failed[0]["error"], "wall_s": wall}
    change = check["d_eps"] / measured["d_eps"] - 1
    flags = measured["flags"] + ([f"d_eps at dt/2 differs by {100 * change:+.2f}%"] if abs(change) > CONVERGENCE else [])
    return {**measured, "d_eps_half_dt": check["d_eps"], "flags": flags, "wall_s": wall}


# ------------------------------------------------------------------------------ the fit


def couplings(resonance: Resonance, rows: list[dict]) -> list[float]:
    """The pendulum model's resonant coupling per measured eps (ascending), A = omega_0^2 / (n^2 nu)
    for M's H = nu J^2 / 2 + A cos(n theta) (so that d = 4 sqrt(A / nu)), signed against the
    smallest eps: negative where the chain's elliptic points stand where that chain's saddles
    stood, the coupling having changed sign between them (2:3, whose two couplings cancel)."""
    if not rows:
        return []
    angles = lambda r, kind: np.array([np.arctan2(p["xy"][1], p["xy"][0]) for p in r["periodic_points"]
                                       if p["kind"] == kind])  # fmt: skip
    near = lambda a, b: float(np.min(np.abs(wrap(a - b))))
    ref = rows[0]
    out = []
    for r in rows:
        e = angles(r, "elliptic")[0]
        same = near(e, angles(ref, "elliptic")) < near(e, angles(ref, "hyperbolic"))
        nu = 2 * np.pi * resonance.period * r["twist_slope"]
        sign = (1 if same else -1) * np.sign(nu) * np.sign(ref["twist_slope"])
        out.append(float(sign * r["libration"] ** 2 / (resonance.islands**2 * abs(nu))))
    return out


def crossover(resonance: Resonance, eps: np.ndarray, coupling: list[float]) -> dict[str, Any] | None:
    """Where the coupling changes sign: the root of A / eps^(N - 2) = alpha + beta eps^2 (the law's
    term, and the one two degrees up that the Phi^2 resonances keep alone), fitted over the two
    measured eps on either side of the first change of sign."""
    A = np.array(coupling)
    change = np.flatnonzero(np.sign(A[:-1]) != np.sign(A[1:]))
    if change.size == 0:
        return None
    i = int(change[0])
    window = slice(max(0, i - 1), i + 3)
    (alpha, beta), err = fit_line(eps[window] ** 2, A[window] / eps[window] ** (resonance.order - 2))
    root = -alpha / beta
    at = float(np.sqrt(root)) if root > 0 else None
    return {"between": [float(eps[i]), float(eps[i + 1])], "eps": at, "ln_eps": None if at is None else math.log(at),
            "alpha": float(alpha), "beta": float(beta), "stderr": [float(e) for e in err],
            "window": [float(e) for e in eps[window]]}  # fmt: skip


def fit_resonance(resonance: str, method: str, rows: list[dict], fit_points: int) -> dict[str, Any]:
    measured = sorted((r for r in rows if r.get("error") is None), key=lambda r: r["task"]["eps"])
    A = couplings(Resonance.parse(resonance), measured)
    points = [
        {"eps": r["task"]["eps"], "d_eps": r["d_eps"], "d_eps_check": r["d_eps_check"],
         "d_eps_half_dt": r["d_eps_half_dt"], "flags": r["flags"], "k": r["k"], "wall_s": r["wall_s"],
         "coupling": a, "layer": {k: r["layer"][k] for k in ("fraction", "inward", "outward")},
         "periodic_points": r["periodic_points"]}
        for r, a in zip(measured, A)
    ]  # fmt: skip
    out: dict[str, Any] = {
        "method": method,
        "analytic": Resonance.parse(resonance).analytic_exponent,
        "paper": PAPER_EXPONENT.get(resonance),
        "resonant_part": f"H_{Resonance.parse(resonance).order}",
        "points": points,
        "failures": [{"eps": r["task"]["eps"], "error": r["error"]} for r in rows if r.get("error") is not None],
    }
    eps = np.array([p["eps"] for p in points])
    out["crossover"] = crossover(Resonance.parse(resonance), eps, A)
    x, y = np.log(eps), np.log([p["d_eps"] for p in points])
    out["local_slopes"] = [
        {"log_eps": [float(x[i]), float(x[i + 1])], "slope": float((y[i + 1] - y[i]) / (x[i + 1] - x[i]))}
        for i in range(len(x) - 1)
    ]
    n = min(fit_points, len(x))
    if n < 3:
        why = f"measured at {len(x)} of {len(rows)} eps, 3 needed"
        failed = sorted(out["failures"], key=lambda f: f["eps"])
        out.update(exponent=None, stderr=None, window=None, coefficients=None, power_law=None, whole_grid=None,
                   reason=why + (f"; at eps = {failed[0]['eps']:.4g}: {failed[0]['error']}" if failed else ""))  # fmt: skip
        return out
    coef, err = fit_line(x[:n], y[:n], eps[:n] ** 2)
    plain, plain_err = fit_line(x[:n], y[:n])
    whole, whole_err = fit_line(x, y)
    out.update(
        exponent=float(coef[1]), stderr=float(err[1]), window=[float(x[0]), float(x[n - 1])],
        coefficients={"ln_A": float(coef[0]), "p": float(coef[1]), "c": float(coef[2])},
        power_law={"exponent": float(plain[1]), "stderr": float(plain_err[1])},
        whole_grid={"exponent": float(whole[1]), "stderr": float(whole_err[1])},
    )  # fmt: skip
    return out


def truncation(truncated: dict[str, Any], full: dict[str, Any]) -> dict[str, Any]:
    """d_eps of the full model against the truncated one per eps where both were measured, their
    relative difference, the power of eps it scales with (least squares of ln |difference|
    against ln eps), and the two fitted exponents side by side."""
    by_eps = {p["eps"]: p["d_eps"] for p in full["points"]}
    rows = [{"eps": p["eps"], "truncated": p["d_eps"], "full": by_eps[p["eps"]],
             "relative": by_eps[p["eps"]] / p["d_eps"] - 1} for p in truncated["points"] if p["eps"] in by_eps]  # fmt: skip
    nonzero = [r for r in rows if r["relative"] != 0]
    power = stderr = None
    if len(nonzero) >= 3:
        coef, err = fit_line(np.log([r["eps"] for r in nonzero]), np.log([abs(r["relative"]) for r in nonzero]))
        power, stderr = float(coef[1]), float(err[1])
    return {"points": rows, "power": power, "stderr": stderr, "exponents": {"truncated": truncated["exponent"],
                                                                             "full": full["exponent"]}}  # fmt: skip


def compile_tasks(tasks: list[Task]) -> None:
    """Compile what the tasks call, one use per core, before the workers start: then none of
    them compiles (a cluster on other machines compiles once per machine). A task's measure
    runs the section map, the sampled symmetric orbits and, with a layer time, MEGNO's tangents."""
    from eplab.engine import Warm, compile_ahead

    warms = {}
    for t in tasks:
        model = Model(Resonance.parse(t.resonance), t.eps, t.degree, full=t.model == "full")
        uses = ("returns", "tangents") if t.layer_t > 0 else ("returns",)
        for use, samples in ((uses, False), (("orbits",), True)):
            warms.setdefault((model.structure, t.method, use), Warm(model.system, get_method(t.method), use, samples=samples))
    compile_ahead(list(warms.values()))


def run(params, progress=None, stop=None, scheduler: str | None = None) -> StudyResult:
    tasks = [t for pair in pairs(params) for t in pair]
    t0 = time.perf_counter()
    compile_tasks(tasks)
    workers = params["workers"] or len(os.sched_getaffinity(0))
    results, lost = run_tasks(measure, tasks, TaskCache(params["cache"]), workers=workers, scheduler=scheduler,
                              progress=progress, stop=stop, checks=dict(pairs(params)))  # fmt: skip
    points = {a: point(results[a], results[b]) for a, b in pairs(params) if a in results and b in results}
    report: dict[str, Any] = {"resonances": {}, "E0": params["E0"], "tasks": len(tasks), "finished": len(results),
                              "layer": {"t": params["layer_t"], "threshold": params["layer_threshold"],
                                        "line": "radial through the chain's first saddle, out to 1.5 d_eps on each side, "
                                                "64 points a side spaced geometrically from 1.5e-4 d_eps"},
                              "cached": sum(bool(r.get("cached")) for r in results.values()),
                              "wall_s_tasks": time.perf_counter() - t0}  # fmt: skip
    report["task_wall_s"] = {t.label: round(r["wall_s"], 3) for t, r in results.items() if "wall_s" in r}
    if lost is not None:
        report["cluster_lost"] = lost
    for model in models(params):
        for name in params["resonances"]:
            for method in methods_of(params, name):
                rows = [row for t, row in points.items() if (t.resonance, t.method, t.model) == (name, method, model)]
                report["resonances"][fit_key(name, method, params, model)] = fit_resonance(name, method, rows,
                                                                                          params["fit_points"])  # fmt: skip
    if params["model"] == "both":
        fits = report["resonances"]
        report["truncation"] = {fit_key(name, method, params): truncation(fits[fit_key(name, method, params, "truncated")],
                                                                          fits[fit_key(name, method, params, "full")])
                                for name in params["resonances"] for method in methods_of(params, name)}  # fmt: skip
    figure, shapes = drawing(params, points)
    return StudyResult("deps-fit", dict(params), {}, {}, figure, report=report, shapes=shapes,
                       interrupted=len(results) < len(tasks))  # fmt: skip


# ------------------------------------------------------------------------------ the figure



@dataclass(frozen=True)
class Island:
    """One island's mid-line m(theta) between its outer and inner branch, about angle ref."""

    ref: float
    theta: np.ndarray  # relative to ref, increasing
    mid: np.ndarray

    def height(self, xy: np.ndarray, d_eps: float) -> np.ndarray:
        """-(r - m(theta)) / d_eps (minus: the view's y axis points down, outer up)."""
        theta = wrap(np.arctan2(xy[:, 1], xy[:, 0]) - self.ref)
        return -(np.hypot(xy[:, 0], xy[:, 1]) - np.interp(theta, self.theta, self.mid)) / d_eps

    def outside(self, xy: np.ndarray) -> float:
        """How far (in angle) a point lies outside the island's angular range: 0 inside."""
        theta = wrap(np.arctan2(xy[1], xy[0]) - self.ref)
        return float(max(0.0, self.theta[0] - theta, theta - self.theta[-1]))


def islands(separatrices: list[dict]) -> list[Island]:
    """The islands of a measured chain: its separatrices come as (outer, inner) per island."""
    out = []
    for outer, inner in zip(separatrices[::2], separatrices[1::2]):
        branches = [np.asarray(outer["points"]), np.asarray(inner["points"])]
        ref = float(np.arctan2(*branches[0][0, ::-1]))
        curves = []
        for xy in branches:
            theta = wrap(np.arctan2(xy[:, 1], xy[:, 0]) - ref)
            order = np.argsort(theta)
            curves.append((theta[order], np.hypot(xy[order, 0], xy[order, 1])))
        grid = np.linspace(min(c[0][0] for c in curves), max(c[0][-1] for c in curves), 512)
        out.append(Island(ref, grid, 0.5 * (np.interp(grid, *curves[0]) + np.interp(grid, *curves[1]))))
    return out


def unrolled(points: np.ndarray, island: Island, d_eps: float) -> np.ndarray:
    """Points of an island in (theta, height): the islands, thinner than the chain's deviation
    from a circle, drawn as eyes of height about 1."""
    return np.column_stack([np.arctan2(points[:, 1], points[:, 0]), island.height(points, d_eps)])


def _slug(name: str) -> str:
    return name.replace(":", "_").replace(" ", "_")  # entity paths: no colons


def _split_at_wrap(curve: np.ndarray) -> list[np.ndarray]:
    jumps = np.flatnonzero(np.abs(np.diff(curve[:, 0])) > np.pi) + 1
    return [c for c in np.split(curve, jumps) if len(c) > 1]


def drawing(params, results: dict[Task, dict]) -> tuple[list[Panel], list[Shape]]:
    """The measured islands, unrolled, per resonance and eps (the fit itself, Fig. 6, is drawn
    from the report by eplab.figures)."""
    shapes: list[Shape] = []
    figure = []
    for name in params["resonances"]:
        views = []
        for t, res in results.items():
            if t.resonance != name or res.get("error") is not None:
                continue
            view = f"{t.method}/{_slug(name)}{'_full' if t.model == 'full' else ''}/eps_{t.eps:.4g}"
            chain = islands(res["separatrices"])
            curves = [unrolled(np.asarray(b["points"]), chain[j // 2], res["d_eps"])
                      for j, b in enumerate(res["separatrices"])]  # fmt: skip
            strips = [piece for c in curves for piece in _split_at_wrap(c)]
            shapes.append(Shape(f"{view}/separatrices", "strips", strips, GREY, 0.8))
            for kind, colour in (("elliptic", ELLIPTIC), ("hyperbolic", HYPERBOLIC)):
                mine = [p for p in res["periodic_points"] if p["kind"] == kind]
                xy = np.array([p["xy"] for p in mine])
                home = [min(chain, key=lambda isl, x=x: isl.outside(x)) for x in xy]  # a saddle: either neighbour
                drawn = np.concatenate([unrolled(x[None], isl, res["d_eps"]) for x, isl in zip(xy, home)])
                names = [f"{kind} tr {p['trace']:.4f}" for p in mine]
                shapes.append(Shape(f"{view}/{kind}", "points", [drawn], colour, 4.0, names))
                shapes.append(Shape(f"section/{view}/{kind}", "points", [xy], colour, 4.0, names))
            # and in the section's own coordinates (Phi, P_phi)
            shapes.append(Shape(f"section/{view}/separatrices", "strips",
                                [np.asarray(b["points"]) for b in res["separatrices"]], GREY, 0.8))  # fmt: skip
            # the line through a saddle along which the chaotic layer was measured
            line, chaotic = np.asarray(res["layer"]["xy"]), np.asarray(res["layer"]["chaotic"], dtype=bool)
            home = min(chain, key=lambda isl: isl.outside(line[len(line) // 2]))
            for part, mask, rgb in (("chaotic", chaotic, CHAOTIC), ("regular", ~chaotic, GREY)):
                if mask.any():
                    shapes += [Shape(f"{view}/layer_{part}", "points", [unrolled(line[mask], home, res["d_eps"])], rgb),
                               Shape(f"section/{view}/layer_{part}", "points", [line[mask]], rgb)]  # fmt: skip
            views.append(view)
        if views:
            figure.append(Panel(f"{name}: islands unrolled, theta against (r - mid-line) / d_eps", name,
                                box=(-np.pi, np.pi, -1.0, 1.0), views=tuple(views)))  # fmt: skip
    return figure, shapes

def table(report: dict[str, Any]) -> str:
    """Table 1 of the paper beside eplab's fit, then d_eps per eps."""
    # the method beside each fit where the resonances were measured with different ones (resonance_methods)
    mixed = len({r.get("method") for r in report["resonances"].values()}) > 1
    method = lambda r: (r["method"],) if mixed else ()
    head = ("resonance", *(("method",) if mixed else ()), "part", "analytic", "paper", "eplab", "+-",
            "eplab - analytic", "window ln eps", "power law there", "whole grid")  # fmt: skip
    rows = [head]
    reasons = []
    for name, r in report["resonances"].items():
        if r["exponent"] is None:
            rows.append((name, *method(r), r["resonant_part"], f"{r['analytic']:g}", tables.fixed(r["paper"]), *["-"] * 6))
            reasons.append(f"{name}: not fitted: {r['reason']}")
            continue
        rows.append((name, *method(r), r["resonant_part"], f"{r['analytic']:g}", tables.fixed(r["paper"]),
                     tables.fixed(r["exponent"]), tables.fixed(r["stderr"]), f"{r['exponent'] - r['analytic']:+.4f}",
                     f"{r['window'][0]:.2f}..{r['window'][1]:.2f}", tables.fixed(r["power_law"]["exponent"]),
                     tables.fixed(r["whole_grid"]["exponent"])))  # fmt: skip
    for name, r in report["resonances"].items():
        c = r.get("crossover")
        if c is not None:
            where = "no root" if c["eps"] is None else f"eps = {c['eps']:.4g} (ln eps = {c['ln_eps']:.3f})"
            reasons.append(f"{name}: the coupling A changes sign between eps = {c['between'][0]:.4g} and "
                           f"{c['between'][1]:.4g}; A / eps^(N - 2) = {c['alpha']:.4g} + {c['beta']:.4g} eps^2 "
                           f"vanishes at {where}")  # fmt: skip
    lines = [tables.columns(rows), *reasons, ""]
    detail = [("resonance", "eps", "d_eps", "pendulum", "d at dt/2", "local slope", "coupling A", "layer/d", "k", "s",
               "flags")]  # fmt: skip
    for name, r in report["resonances"].items():
        slopes = [s["slope"] for s in r["local_slopes"]] + [None]
        for p, s in zip(r["points"], slopes):
            A = p.get("coupling")  # recordings made before it have none
            detail.append((name, f"{p['eps']:.5g}", f"{p['d_eps']:.6g}", f"{p['d_eps_check']:.6g}",
                           f"{p['d_eps_half_dt']:.6g}", "" if s is None else f"{s:.3f}",
                           "" if A is None else f"{A:+.4g}", f"{p['layer']['fraction']:.2g}",
                           str(p["k"]), f"{p['wall_s']:.0f}", "; ".join(p["flags"])))  # fmt: skip
        for f in r["failures"]:
            detail.append((name, f"{f['eps']:.5g}", "failed", "", "", "", "", "", "", "", f["error"]))
    lines.append(tables.columns(detail))
    if "truncation" in report:
        title = "truncated against full: d_eps, (full - truncated) / truncated, and the power q of eps it grows with"
        lines += ["", title]
        rows = [("resonance", "eps", "truncated", "full", "relative")]
        powers = [("resonance", "p truncated", "p full", "|relative| ~ eps^q: q", "+-")]
        for name, r in report["truncation"].items():
            rows += [(name, f"{p['eps']:.5g}", f"{p['truncated']:.6g}", f"{p['full']:.6g}", f"{p['relative']:+.3e}")
                     for p in r["points"]]  # fmt: skip
            powers.append((name, tables.fixed(r["exponents"]["truncated"]), tables.fixed(r["exponents"]["full"]),
                           tables.fixed(r["power"]), tables.fixed(r["stderr"])))  # fmt: skip
        lines += [tables.columns(rows), "", tables.columns(powers), ""]
    lines.append(f"layer/d: how far the chaotic points (<Y> > {report['layer']['threshold']:g} at t = "
                 f"{report['layer']['t']:g}) reach in and out from a saddle on its radial line, in units of d_eps "
                 "(resolved from 1.5e-4)")  # fmt: skip
    return "\n".join(lines)


def draw(recordings: list[Recorded]) -> Figure:
    """Fig. 6: per resonance ln d_eps against ln eps, the fitted curve over its window, the
    analytic slope through its small-eps end, flagged points open; then every local slope
    against ln eps beside (N - 4)/2."""
    from matplotlib.figure import Figure

    from eplab import figures as fg

    (rec,) = recordings
    fits = {name: r for name, r in rec.summary["resonances"].items() if r["points"]}
    if not fits:
        raise EplabError(f"{rec.path}: the fit measured no point: there is nothing to draw")
    cols = min(2 if len(fits) < 4 else 3, len(fits) + 1)
    rows = math.ceil((len(fits) + 1) / cols)
    fig = Figure(figsize=(fg.COLUMN_IN * cols, 2.3 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat[len(fits) + 1:]:
        ax.set_visible(False)
    slopes = axes.flat[len(fits)]
    for k, (ax, (name, r)) in enumerate(zip(axes.flat, fits.items())):
        c = np.array(fg.PALETTE[k % len(fg.PALETTE)]) / 255
        if r["local_slopes"]:  # each between neighbouring eps, drawn at their midpoint
            mid = [np.mean(s["log_eps"]) for s in r["local_slopes"]]
            slopes.plot(mid, [s["slope"] for s in r["local_slopes"]], "-", marker="os^vD<>ph*X"[k % 11], ms=3.5,
                        color=c, label=name)  # fmt: skip
            slopes.axhline(r["analytic"], ls="--", lw=0.8, color=c)
        x = np.log([p["eps"] for p in r["points"]])
        y = np.log([p["d_eps"] for p in r["points"]])
        flagged = np.array([bool(p["flags"]) for p in r["points"]])
        if (~flagged).any():
            ax.plot(x[~flagged], y[~flagged], "o", ms=3.5, color=c, label="measured")
        if flagged.any():
            ax.plot(x[flagged], y[flagged], "o", ms=3.5, mfc="none", color=c, label="flagged")
        if r["exponent"] is not None:
            lo, hi = r["window"]
            k_ = r["coefficients"]
            xf = np.linspace(lo, hi, 64)
            yf = k_["ln_A"] + k_["p"] * xf + k_["c"] * np.exp(2 * xf)
            finite = np.isfinite(r["stderr"]) and r["stderr"] > 0
            digits = max(3, -math.floor(math.log10(r["stderr"]))) if finite else 3  # the error's first digit
            spread = rf" \pm {r['stderr']:.{digits}f}" if finite else ""
            ax.plot(xf, yf, "-", color=c, label=rf"fit: $p = {r['exponent']:.{digits}f}{spread}$")
            ax.plot([x.min(), x.max()], [yf[0], yf[0] + r["analytic"] * (x.max() - lo)], "--", color="0.5",
                    label=f"analytic {r['analytic']:g}")  # fmt: skip
        ax.set_title(f"{name} (${r['resonant_part']}$)")
        ax.set_xlabel(r"$\ln \varepsilon$")
        ax.set_ylabel(r"$\ln d_\varepsilon$")
        ax.legend(loc="upper left", frameon=False)
    slopes.set_title(r"local slopes; dashed: $(N - 4)/2$")
    slopes.set_xlabel(r"$\ln \varepsilon$")
    slopes.set_ylabel(r"$\Delta \ln d_\varepsilon / \Delta \ln \varepsilon$")
    if slopes.get_legend_handles_labels()[0]:  # no slope where no resonance has two eps
        slopes.legend(loc="best", frameon=False, fontsize="x-small", ncol=2)
    return fig


STUDY = Study("deps-fit", "Size of the resonance domain against eps (paper Table 1, Fig. 6)", PARAMETERS, METRICS,
              run, check=check, progress_labels=labels, cluster=True, table=table, figure=draw,
              figure_in_recording=True)  # fmt: skip
