"""The chaos map of the section Sigma = {Z = 0, P_z > 0} on H = E0: MEGNO <Y> and FLI of every
point of a grid, computed with the method's own tangent map (eplab.analysis.chaos), with the
resonance domain's chain, its periodic points and separatrices, and a few orbits' section
points drawn over it.

A grid point is a start (Phi, P_phi) on Sigma with P_z > 0 solved from H = E0 of the integrated
model; points off that level are left out (NaN). A point counts as chaotic where <Y> exceeds
`threshold`: on an invariant torus <Y> tends to 2 from below, at an elliptic periodic orbit
to 0, and on a chaotic orbit it grows like lambda t / 2.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from eplab import tables
from eplab.analysis.chaos import indicators, steps_of
from eplab.analysis.resonance_domain import resonance_domain
from eplab.analysis.section_map import SectionMap, lift
from eplab.errors import EplabError
from eplab.integration import integrate_ensemble, system_of
from eplab.methods import get_method
from eplab.methods.base import Scipy
from eplab.pendulum import Model
from eplab.studies.base import (
    COMMON,
    SECTION_PROBE,
    Panel,
    Parameter,
    Raster,
    Shape,
    Study,
    StudyResult,
    check_model,
    model_of,
)
from eplab.studies.poincare_section import TEX, coordinates, drawn, in_slice
from eplab.style import ELLIPTIC, GREY, HYPERBOLIC, orbit_colour

if TYPE_CHECKING:  # the figure's types; matplotlib loads only when it is drawn
    from matplotlib.figure import Figure

    from eplab.recorded import Recorded

COMMON_KEYS = ("resonance", "w_z", "w_phi", "model", "degree", "eps", "t_end", "dt", "methods", "rtol", "atol")
PARAMETERS = {
    **{k: COMMON[k] for k in COMMON_KEYS},
    "E0": Parameter("the energy level H = E0 of the section", positive=True),
    "grid": Parameter("[n_phi, n_p_phi]: grid points across the box", list, item=float),
    "extent": Parameter("half-width of the square box, in units of sqrt(2 E0 / w_phi)", positive=True),
    "direction": Parameter("start (Z, Phi, P_z, P_phi) of the tangent vectors, put on the energy surface", list,
                           item=float),
    "threshold": Parameter("<Y> above which a point counts as chaotic", positive=True),
    "points": Parameter("start points [[phi, p_phi], ...] of orbits whose section points are drawn", list, item=list),
    "slice": Parameter("a system's other section coordinates (q[2:], p[2:]), fixed over the grid and the points: [] "
                       "on two degrees of freedom; on more, the map is of this 2-D slice of the section", list,
                       item=float, belongs="system", empty=True),
    "domain": Parameter("find the chain with the resonance-domain code and draw it (true / false)", bool),
}

METRICS = {
    "chaotic_fraction": "share of the grid's points with <Y> above the threshold",
    "median_megno": "median <Y> over the grid",
    "escaped": "share of the grid's points whose orbit left finite values",
    "orbit_steps_per_s": "orbit-steps per wall second of the map (tangent vectors included)",
    "t_reached": "the time every point of the map reached (t_end unless interrupted)",
}
GRID_MAX = 2000  # per side


def check(params):
    model = check_model(params)
    grid = params["grid"]
    if len(grid) != 2 or not all(v == int(v) and 2 <= v <= GRID_MAX for v in grid):
        raise EplabError(f"grid = {grid} must be [n_phi, n_p_phi], whole numbers from 2 to {GRID_MAX}")
    params["grid"] = [int(v) for v in grid]
    pendulum = isinstance(model, Model)
    D = 4 if pendulum else model.dimension
    if len(params["direction"]) != D:
        state = "(Z, Phi, P_z, P_phi)" if pendulum else f"({', '.join(map(str, model.state))})"
        raise EplabError(f"direction = {params['direction']} must have {D} components {state}")
    for name in params["methods"]:
        if isinstance(get_method(name), Scipy):
            raise EplabError(f"method {name} has no tangent map (scipy's steps are its own)")
    steps_of(params["t_end"], params["dt"])
    if pendulum:
        model.check_energy(params["E0"])
    else:
        in_slice(model, np.zeros((0, 2)), params["slice"])  # a slice of the right length
        if params["domain"]:
            raise EplabError("domain = true finds the elastic pendulum's resonance chains; a system has none to find")
    if not np.all(np.isfinite(lifted(model, params, np.array(params["points"])))):
        raise EplabError(f"a start point of `points` is off the level H = {params['E0']}")
    return params


def box(model, params) -> tuple[float, float, float, float]:
    """The square box about the origin: half-width extent sqrt(2 E0 / w_phi), w_phi = 1 for a system."""
    w = model.frequencies[1] if isinstance(model, Model) else 1.0
    r = params["extent"] * math.sqrt(2.0 * params["E0"] / w)
    return (-r, r, -r, r)


def grid_points(model, params) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """The grid's (Phi, P_phi) at pixel centres, row by row from the lowest P_phi."""
    x0, x1, y0, y1 = box(model, params)
    nx, ny = params["grid"]
    phi = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
    p_phi = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
    return np.stack(np.meshgrid(phi, p_phi), axis=-1).reshape(-1, 2), (x0, x1, y0, y1)


def lifted(model, params, xy) -> np.ndarray:
    """States on the level H = E0 above points (Phi, P_phi) of Sigma, or (q[1], p[1]) of a
    system's section in its slice; NaN rows off the level."""
    return lift(model, params["E0"], xy if isinstance(model, Model) else in_slice(model, xy, params["slice"]))


def chain_shapes(view: str, domain) -> list[Shape]:
    shapes = [Shape(f"{view}/separatrices", "strips", [s.points for s in domain.separatrices], GREY, 0.8)]
    for kind, colour in (("elliptic", ELLIPTIC), ("hyperbolic", HYPERBOLIC)):
        mine = getattr(domain.chain, kind)
        if mine:
            shapes.append(Shape(f"{view}/{kind}", "points", [np.array([p.xy for p in mine])], colour, 4.0,
                                [f"{kind} tr {p.trace:.4f}" for p in mine]))  # fmt: skip
    return shapes


def map_warms(model, methods, params) -> list:
    """What each method's part of the map calls (eplab.engine.Warm): its tangents, its drawn
    orbits and, for a fixed-step method, the chain's section map and sampled symmetric orbits."""
    from eplab.engine import Warm

    system, warms = system_of(model), []
    for m in methods:
        uses = ("tangents", "returns") if params["domain"] and not m.adaptive else ("tangents",)
        warms.append(Warm(system, m, uses, tolerance=params["rtol"]))
        if params["points"]:
            warms.append(Warm(system, m, ("orbits",), len(params["points"]), tolerance=params["rtol"]))
        if params["domain"] and not m.adaptive:
            warms.append(Warm(system, m, ("orbits",), samples=True))
    return warms


def run(params, progress=None, stop=None) -> StudyResult:
    model = model_of(params)
    progress = progress or (lambda label, fraction: None)
    xy, extent = grid_points(model, params)
    nx, ny = params["grid"]
    trajectories, metrics, rasters, shapes, chains = {}, {}, [], [], {}
    interrupted = False
    methods = [get_method(name) for name in params["methods"]]
    from eplab.engine import compile_ahead

    compile_ahead(map_warms(model, methods, params))
    for method in methods:
        X = lifted(model, params, xy)
        inside = np.all(np.isfinite(X), axis=1)
        t0 = time.perf_counter()
        found = indicators(model, method, X[inside], params["t_end"], params["dt"], direction=params["direction"],
                           rtol=params["rtol"], atol=params["atol"],
                           progress=lambda f, m=method.name: progress(m, 0.9 * f), stop=stop)  # fmt: skip
        wall = time.perf_counter() - t0
        interrupted |= bool(found.steps.size and found.t.min() < params["t_end"] * (1 - 1e-12))
        megno, fli = np.full(len(xy), np.nan), np.full(len(xy), np.nan)
        megno[inside], fli[inside] = found.megno, found.fli
        accessible = np.count_nonzero(inside)
        metrics[method.name] = {
            "chaotic_fraction": float(np.count_nonzero(megno > params["threshold"]) / max(accessible, 1)),
            "median_megno": float(np.nanmedian(megno)) if np.isfinite(megno).any() else float("nan"),
            "escaped": float(np.count_nonzero(~found.finite) / max(accessible, 1)),
            "orbit_steps_per_s": float(found.steps.sum() / wall) if wall > 0 else float("nan"),
            "t_reached": float(found.t.min()) if found.t.size else 0.0,
        }
        view = f"{method.name}/map"
        rasters += [Raster(f"{view}/megno", megno.reshape(ny, nx), extent, "<Y>", (0.0, 2.0 * params["threshold"])),
                    Raster(f"{method.name}/fli/fli", fli.reshape(ny, nx), extent, "FLI",
                           (0.0, float(np.nanmax(fli)) if np.isfinite(fli).any() else 1.0))]  # fmt: skip
        orbits = []
        if params["points"] and not interrupted:
            X0 = lifted(model, params, np.array(params["points"]))
            orbits = integrate_ensemble(model, method, X0, params["t_end"], dt=params["dt"], rtol=params["rtol"],
                                        atol=params["atol"], stop=stop,
                                        probe=SECTION_PROBE)  # fmt: skip
            for k, tr in enumerate(orbits):
                shapes += [Shape(f"{v}/orbit_{k}", "points", [drawn(model, tr.crossings)], orbit_colour(k), 1.0)
                           for v in (view, f"{method.name}/fli")]  # fmt: skip
        trajectories[method.name] = orbits
        if params["domain"] and method.adaptive:
            chains[method.name] = {"found": False, "reason": "the resonance-domain code needs a fixed-step method"}
        elif params["domain"] and not interrupted:
            progress(method.name, 0.95)
            try:
                domain = resonance_domain(SectionMap(model, method, params["dt"], params["E0"]), model.resonance)
            except EplabError as e:
                chains[method.name] = {"found": False, "reason": str(e)}
            else:
                chains[method.name] = {"found": True, "d_eps": domain.d_eps, "d_check": domain.d_check,
                                       "flags": domain.flags, "k": domain.chain.k}  # fmt: skip
                shapes += chain_shapes(view, domain) + chain_shapes(f"{method.name}/fli", domain)
        if not interrupted:
            progress(method.name, 1.0)
    views = tuple(v for m in params["methods"] for v in (f"{m}/map", f"{m}/fli"))
    x, y = coordinates(model)
    names = tuple(n for m in params["methods"] for n in (f"{m}: MEGNO <Y> in ({x}, {y}), colours 0..{2 * params['threshold']:g}",
                                                         f"{m}: FLI in ({x}, {y})"))  # fmt: skip
    what = f"{params['resonance']} at eps = {params['eps']:g}" if isinstance(model, Model) else model.name
    figure = [Panel(f"{what}: <Y> and FLI on Sigma, H = {params['E0']:g}", "map", box=extent, views=views, names=names,
                    share=6)]  # fmt: skip
    report = {"chaos": {"indicator": "MEGNO <Y> (Cincotta & Simo 2000), FLI (Froeschle et al. 1997)",
                        "threshold": params["threshold"], "direction": params["direction"], "t_end": params["t_end"],
                        "dt": params["dt"], "grid": params["grid"], "box": list(extent), "chains": chains}}  # fmt: skip
    return StudyResult("chaos-map", dict(params), trajectories, metrics, figure, shapes=shapes, rasters=rasters,
                       report={**report, "coordinates": [x, y]}, interrupted=interrupted)  # fmt: skip

def table(summary: dict[str, Any]) -> str:
    """Per method: the share of chaotic points, the median <Y>, and the chain drawn on the map."""
    chaos = summary["chaos"]
    rows = [("method", "status", "t", "chaotic", "median <Y>", "escaped", "orbit-steps/s", "chain")]
    for m, row in summary["methods"].items():
        chain = chaos["chains"].get(m)
        drawn = ("-" if chain is None else f"d_eps = {chain['d_eps']:.4g}" + "".join(f"; {f}" for f in chain["flags"])
                 if chain["found"] else f"not found: {chain['reason']}")  # fmt: skip
        rows.append((m, row["status"], f"{row['t_reached']:g}", tables.percent(row["chaotic_fraction"]),
                     tables.short_number(row["median_megno"]),
                     tables.percent(row["escaped"]), tables.number(row["orbit_steps_per_s"]), drawn))  # fmt: skip
    nx, ny = chaos["grid"]
    settings = (f"chaotic: <Y> > {chaos['threshold']:g} at t (of t_end = {chaos['t_end']:g}, dt = {chaos['dt']:g}), "
                f"{nx} x {ny} grid; tangent vectors start along {chaos['direction']} with their component along "
                "grad H removed")
    return "\n".join([tables.columns(rows), "", settings])


def draw(recordings: list[Recorded]) -> Figure:
    """Per method, <Y> and FLI over Sigma in (phi, p_phi), each with its colour bar, and over
    them the chain (elliptic points green, saddles red, separatrices grey) and the orbits."""
    from matplotlib.figure import Figure

    from eplab import figures as fg

    (rec,) = recordings
    methods = fg.methods_of(rec)
    chaos = rec.summary["chaos"]
    x0, x1, y0, y1 = chaos["box"]
    fig = Figure(figsize=(fg.PAGE_IN, fg.PAGE_IN / 2 * len(methods) * 0.9), layout="constrained")
    axes = fig.subplots(len(methods), 2, squeeze=False)
    for i, m in enumerate(methods):
        for ax, (view, quantity, label, top) in zip(axes[i], (("map", "megno", r"$\langle Y \rangle$",
                                                                 2 * chaos["threshold"]), ("fli", "fli", "FLI", None))):  # fmt: skip
            base = f"{fg.root_of(rec.study)}/{m}/{view}"
            values = rec.images[f"{base}/{quantity}"].astype(float)
            values[values == 0.0] = np.nan  # off the level H = E0 (a depth image's no value)
            image = ax.imshow(values, origin="lower", extent=(x0, x1, y0, y1), cmap="viridis", vmin=0.0,
                              vmax=top if top is not None else np.nanmax(values), interpolation="nearest")  # fmt: skip
            fig.colorbar(image, ax=ax, label=label, shrink=0.85)
            for strip in rec.strips.get(f"{base}/separatrices", []):
                ax.plot(strip[:, 0], strip[:, 1], color=np.array(GREY) / 255, lw=0.5)
            for key, xy in rec.points.items():
                if key.startswith(f"{base}/orbit_"):
                    ax.scatter(*xy[0].T, s=0.1, color=np.array(orbit_colour(int(key.rsplit("_", 1)[1]))) / 255,
                               linewidths=0, rasterized=True)  # fmt: skip
            for kind, rgb in (("elliptic", ELLIPTIC), ("hyperbolic", HYPERBOLIC)):
                if f"{base}/{kind}" in rec.points:
                    ax.scatter(*rec.points[f"{base}/{kind}"][0].T, s=6, color=np.array(rgb) / 255, zorder=3)
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
            ax.set_aspect("equal")
            x, y = rec.summary.get("coordinates", ["phi", "p_phi"])
            ax.set_xlabel(f"${TEX.get(x, x)}$")
            ax.set_ylabel(f"${TEX.get(y, y)}$")
            ax.set_title(f"{m}: {label}, t = {chaos['t_end']:g}")
    return fig


STUDY = Study("chaos-map", "Chaos map of the section: MEGNO and FLI with the resonance domain", PARAMETERS, METRICS,
              run, check=check, table=table, figure=draw)  # fmt: skip
