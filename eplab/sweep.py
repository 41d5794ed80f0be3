"""A recipe at every point of a grid of its parameters: each point a task on the dask cluster,
its recording written here as it arrives, and a summary of the headline metrics against the
swept parameters (with the fitted power, the measured order when dt is swept).

A point finished and recorded is cached (eplab.tasks), so an interrupted sweep, run again,
computes only the points it lacks.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from eplab import outputs, recipes, tables
from eplab.errors import EplabError, WriteError
from eplab.studies.base import fit_line
from eplab.style import colour
from eplab.tasks import TaskCache, run_tasks

if TYPE_CHECKING:  # the figure's types; matplotlib loads only when it is drawn
    from matplotlib.figure import Figure

    from eplab.recorded import Recorded


@dataclass(frozen=True)
class Point:
    """One run of the sweep: the recipe with these overrides."""

    recipe: str  # the recipe's file
    text: str  # its contents: an edited recipe is another sweep
    overrides: str  # JSON of every override, the grid's and the command line's
    label: str
    parts: int  # progress labels of the run (its methods)
    cost: float

    def key(self) -> str:
        return json.dumps([self.text, self.overrides])


@dataclass
class SweepResult:
    recipe: str
    study: str
    grid: dict[str, list]
    overrides: dict[str, Any]  # the command line's, the same at every point
    metrics: dict[str, str]  # the study's headline metrics and their meaning
    points: list[dict[str, Any]]  # per point: parameters, status, recording, methods' metrics or error
    powers: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)  # method -> metric -> fit
    lost: str | None = None

    @property
    def complete(self) -> bool:
        return self.lost is None and all(p["status"] == "complete" for p in self.points)

    @property
    def swept(self) -> str | None:
        """The one numeric parameter of a one-dimensional grid, against which powers are fitted."""
        if len(self.grid) != 1:
            return None
        (key, values), = self.grid.items()
        return key if all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in values) else None

    def summary(self) -> dict[str, Any]:
        from eplab.provenance import provenance

        return {"recipe": self.recipe, "study": "sweep", "swept_study": self.study,
                "status": "complete" if self.complete else "partial", "grid": self.grid, "overrides": self.overrides,
                "metrics": self.metrics, "swept": self.swept, "points": self.points, "powers": self.powers,
                **({"cluster_lost": self.lost} if self.lost else {}), "versions": provenance()}  # fmt: skip

    def table(self) -> str:
        """The sweep's table (`table`), as eplab sweep prints it."""
        return table(self.summary())

    @staticmethod
    def figure(recordings: list[Recorded]) -> Figure:
        """The sweep's figure (`draw`), which its recording shows as an image."""
        return draw(recordings)


def grid_points(grid: dict[str, list]) -> list[dict[str, Any]]:
    """The product of the grids, the first key varying slowest."""
    return [dict(zip(grid, values)) for values in itertools.product(*grid.values())]


def compute(point: Point, report):
    """On a worker: the run (api.Result), its progress the mean over its methods. The recipe
    comes as its text, so that a worker on another machine needs no copy of the file."""
    import tempfile

    from eplab import api

    fractions: dict[str, float] = {}

    def progress(label: str, fraction: float) -> None:
        fractions[label] = fraction
        report(sum(fractions.values()) / point.parts)

    with tempfile.TemporaryDirectory() as folder:
        recipe = Path(folder) / Path(point.recipe).name
        recipe.write_text(point.text, encoding="utf-8")
        return api.run(str(recipe), progress=progress, **json.loads(point.overrides))


def plan(recipe: str, grid: dict[str, list], overrides: dict[str, Any],
         max_points: int = recipes.MAX_POINTS) -> tuple[recipes.Recipe, dict, list[Point]]:  # fmt: skip
    """The recipe, its grid (default: the recipe's [sweep]) and the points, every one checked
    as `eplab run` checks its parameters, before any runs; at most max_points of them."""
    r = recipes.load(recipe)
    if r.study.cluster:
        raise EplabError(f"study {r.study.name} runs tasks of its own: sweep it through its own parameters")
    grid = grid or r.sweep
    if not grid:
        raise EplabError(f"{r.name}: no --grid given and the recipe declares no [sweep]")
    count = math.prod(len(v) for v in grid.values())
    if count > max_points:
        raise EplabError(f"the grid has {count} points, more than {max_points}: raise --max-points to run them all")
    clash = sorted(set(grid) & set(overrides))
    if clash:
        raise EplabError(f"{clash[0]} is both swept (--grid) and set")
    text = r.path.read_text(encoding="utf-8")
    points = []
    for values in grid_points(grid):
        these = {**overrides, **values}
        params = recipes.resolve(r, these)
        steps = params["t_end"] / params["dt"] if "t_end" in params and "dt" in params else 1.0
        label = " ".join(f"{k}={short(v)}" for k, v in values.items())
        points.append(Point(str(r.path), text, json.dumps(these, sort_keys=True), label, len(r.study.labels(params)),
                            steps * len(params.get("methods", [None]))))  # fmt: skip
    return r, grid, points


def short(v) -> str:
    return ",".join(map(str, v)) if isinstance(v, list) else f"{v:g}" if isinstance(v, float) else str(v)


def run(planned: tuple[recipes.Recipe, dict, list[Point]], overrides: dict[str, Any], out: Path, *, workers: int = 0,
        scheduler: str | None = None, progress=None, stop=None) -> SweepResult:  # fmt: skip
    """Every point of a planned sweep (see plan), each recorded into `out` as it finishes;
    cached under out/.cache/sweep, so a second call computes only the points that lack a recording."""
    r, grid, points = planned

    def keep(point: Point, result) -> dict[str, Any]:
        try:
            path = result.write(out)
        except WriteError as e:  # not cached: the point runs again next time
            return {"error": str(e), "crashed": True}
        return {"summary": result.summary, "recording": str(path)}

    cache = TaskCache(out / ".cache" / "sweep", valid=lambda v: Path(v["recording"]).is_file())
    results, lost = run_tasks(compute, points, cache, workers=workers or len(os.sched_getaffinity(0)),
                              scheduler=scheduler, progress=progress, stop=stop, keep=keep)  # fmt: skip
    rows = []
    for values, p in zip(grid_points(grid), points):
        value = results.get(p)
        if value is None:
            rows.append({"parameters": values, "status": "not run", "recording": None, "methods": {}})
        elif "summary" not in value:
            rows.append({"parameters": values, "status": "failed", "error": value["error"], "recording": None,
                         "methods": {}})  # fmt: skip
        else:
            s = value["summary"]
            rows.append({"parameters": values, "status": s["status"], "recording": value["recording"],
                         "cached": bool(value.get("cached")),
                         "methods": {m: {k: row.get(k) for k in r.study.metrics} for m, row in s["methods"].items()}})
    result = SweepResult(r.name, r.study.name, grid, overrides, dict(r.study.metrics), rows, lost=lost)
    result.powers = powers(result)
    return result


SLOPE_SPREAD = 0.5  # local slopes of one asymptotic range differ by at most this


def powers(result: SweepResult) -> dict[str, dict[str, dict[str, Any]]]:
    """Per method and metric, when one numeric parameter x is swept: the local slopes of
    ln |metric| against ln x between neighbouring points, and the power p of |metric| ~ C x^p
    fitted over the asymptotic range, the longest run of at least 3 points whose local slopes
    lie within SLOPE_SPREAD of each other (none where round-off or a pre-asymptotic regime
    leaves no such run)."""
    key = result.swept
    if key is None:
        return {}
    out: dict[str, dict[str, dict[str, Any]]] = {}
    methods = dict.fromkeys(m for p in result.points for m in p["methods"])
    for m in methods:
        for metric in result.metrics:
            xy = sorted((p["parameters"][key], p["methods"][m].get(metric)) for p in result.points if m in p["methods"])
            xy = [(x, abs(y)) for x, y in xy if isinstance(y, (int, float)) and math.isfinite(y) and y != 0]
            if len(xy) < 3:
                continue
            x, y = np.log(np.array(xy).T)
            local = np.diff(y) / np.diff(x)
            best = None  # the longest run local[i:j] within the spread
            for i in range(len(local)):
                for j in range(i + 2, len(local) + 1):
                    if np.ptp(local[i:j]) > SLOPE_SPREAD:
                        break
                    if best is None or j - i > best[1] - best[0]:
                        best = (i, j)
            fit: dict[str, Any] = {"local_slopes": local.round(4).tolist(), "power": None, "stderr": None, "range": None}
            if best is not None:
                i, j = best
                coef, err = fit_line(x[i : j + 1], y[i : j + 1])
                fit.update(power=float(coef[1]), stderr=float(err[1]), range=[xy[i][0], xy[j][0]])
            out.setdefault(m, {})[metric] = fit
    return out


def stem(recipe, grid: dict[str, list], overrides: dict[str, Any]) -> str:
    paths = frozenset(k for k, p in recipe.study.parameters.items() if p.path)
    return "sweep_" + outputs.recording_stem(recipe.name, {**grid, **overrides}, paths)

def table(summary: dict[str, Any]) -> str:
    """One row per point: the swept values, its status, each method's first headline metric;
    then the fitted powers."""
    metric = next(iter(summary["metrics"]), None)
    swept = summary["swept"]
    methods = list(dict.fromkeys(m for p in summary["points"] for m in p["methods"])) if metric else []
    rows = [(*summary["grid"], "status", *(f"{m} {metric}" for m in methods))]
    for p in summary["points"]:
        cells = [tables.short_number(p["methods"].get(m, {}).get(metric)) for m in methods]
        rows.append((*(short(v) for v in p["parameters"].values()), p["status"] + (" (cached)" if p.get("cached")
                                                                                    else ""), *cells))  # fmt: skip
    lines = [tables.columns(rows)]
    if summary["powers"]:
        lines += ["", (f"{metric} ~ C {swept}^p over each method's asymptotic range "
                       f"(local slopes within {SLOPE_SPREAD} of each other)")]  # fmt: skip
        rows = [("method", "p", "+-", f"{swept} range", "local slopes")]
        for m, fits in summary["powers"].items():
            f = fits.get(metric)
            if f is not None:
                where = "-" if f["range"] is None else f"{f['range'][0]:g}..{f['range'][1]:g}"
                rows.append((m, tables.short_number(f["power"]), tables.short_number(f["stderr"]), where,
                             " ".join(f"{v:.2f}" for v in f["local_slopes"])))  # fmt: skip
        lines.append(tables.columns(rows))
    return "\n".join(lines)


def draw(recordings: list[Recorded]) -> Figure:
    """A sweep: each headline metric against the swept parameter (log-log where it is one
    positive number), a line per method, its fitted power in the legend."""
    from matplotlib.figure import Figure

    from eplab import figures as fg

    (rec,) = recordings
    s = rec.summary
    metrics = list(s["metrics"])
    key = s["swept"]  # the one numeric parameter swept, else None: drawn against the points' order
    numeric = key is not None
    if not metrics:
        raise EplabError(f"{rec.path}: a sweep of {s['swept_study']}, which has no headline metrics to draw")
    fig = Figure(figsize=(fg.COLUMN_IN * len(metrics), 2.4), layout="constrained")
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    methods = list(dict.fromkeys(m for p in s["points"] for m in p["methods"]))
    for ax, metric in zip(axes, metrics):
        for k, m in enumerate(methods):
            xy = [(p["parameters"][key] if numeric else i, p["methods"][m].get(metric))
                  for i, p in enumerate(s["points"]) if m in p["methods"]]  # fmt: skip
            xy = [(x, abs(y)) for x, y in xy if isinstance(y, (int, float)) and y]
            fit = s.get("powers", {}).get(m, {}).get(metric)
            label = m if not fit or fit["power"] is None else f"{m}: $p = {fit['power']:.2f}$"
            if xy:
                ax.plot(*np.array(xy).T, "-o", ms=2.5, color=np.array(colour(m, k)) / 255, label=label)
        ax.set_yscale("log")
        if numeric:
            ax.set_xscale("log")
        ax.set_xlabel(fg.symbol(key) if numeric else "point of the grid")
        ax.set_ylabel(s["metrics"][metric].split(" over ")[0])
        ax.legend(frameon=False)
    return fig
