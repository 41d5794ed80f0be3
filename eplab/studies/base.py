"""What every study shares: typed parameters, running its methods side by side, its results.

A study turns resolved parameters into a StudyResult (numbers only, nothing of rerun); the
recording layer draws it. Methods of one run integrate in parallel threads: the compiled
drivers release the GIL.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from eplab.arguments import shown
from eplab.errors import EplabError
from eplab.integration import (
    Probe,
    Trajectory,
    check_run,
    integrate,
    prepare,
)
from eplab.methods import get_method
from eplab.pendulum import MODELS, Model, Resonance

if TYPE_CHECKING:  # a system's layer loads sympy: only when a recipe names one
    from eplab.system import System

Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class Parameter:
    """One recipe parameter: its type, what it means, and what values make sense."""

    help: str
    kind: type = float
    positive: bool = False
    item: type = str  # for kind=list: names (str), numbers (float), or [x, y] pairs (list)
    at_most: float | None = None  # a count's bound: what fits in memory and on a screen
    # whose it is: "pendulum" (resonance, eps, ...: no system of eplab.models has it), "system", or "any"
    belongs: str = "any"
    # where the run keeps things (a cache's folder), not what it computes: left out of its recording's name
    path: bool = False
    empty: bool = False  # a list that may be empty (deps-fit's floors)

    def coerce(self, name: str, value: Any) -> Any:
        if self.kind is list and self.item is str:
            items = (value.split(",") if value else []) if isinstance(value, str) else value
            if self.empty and items == []:
                return []
            if not isinstance(items, list) or not items or not all(isinstance(v, str) and v.strip() for v in items):
                raise EplabError(f"{name} must be a non-empty list of names, got {shown(value)}")
            return [v.strip() for v in items]
        if self.kind is list:
            number = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)
            fits = (lambda v: number(v)) if self.item is float else (lambda v: isinstance(v, list) and len(v) == 2
                                                                     and all(map(number, v)))  # fmt: skip
            if self.empty and value == []:
                return []
            if not isinstance(value, list) or not value or not all(map(fits, value)):
                what = "numbers" if self.item is float else "[x, y] pairs"
                raise EplabError(f"{name} must be a{'' if self.empty else ' non-empty'} list of {what}, got {shown(value)}")
            return [float(v) if self.item is float else [float(v[0]), float(v[1])] for v in value]
        accepted = (int, float) if self.kind is float else self.kind  # TOML's 1 is a fine float
        if isinstance(value, bool) != (self.kind is bool) or not isinstance(value, accepted):
            raise EplabError(f"{name} must be {self.kind.__name__}, got {shown(value)}")
        value = self.kind(value)
        if self.positive and not value > 0:
            raise EplabError(f"{name} = {value} must be positive")
        if self.at_most is not None and not value <= self.at_most:
            raise EplabError(f"{name} = {value} exceeds its bound {self.at_most:g}")
        return value


COMMON = {
    "resonance": Parameter("w_z : w_phi as m:n", str, belongs="pendulum"),
    "w_z": Parameter("spring frequency; 0 means m of the resonance m:n", belongs="pendulum"),
    "w_phi": Parameter("swing frequency; 0 means n of the resonance m:n", belongs="pendulum"),
    "model": Parameter("truncated: the expansion to `degree` (the paper); full: the untruncated H; or a system of "
                       "`eplab models`", str),
    "degree": Parameter("truncation degree of the expansion; 0 means the resonance order N", int, at_most=24,
                        belongs="pendulum"),
    "eps": Parameter("the small parameter (scaled amplitude), in (0, 1)", belongs="pendulum"),
    "t_end": Parameter("integration time", positive=True),
    "dt": Parameter("step of the fixed-step methods", positive=True),
    "methods": Parameter("integrators to compare", list),
    "rtol": Parameter("relative tolerance of the adaptive methods", positive=True),
    "atol": Parameter("absolute tolerance of the adaptive methods", positive=True),
    "h0": Parameter("first trial step of the adaptive methods", positive=True),
    "h_max": Parameter("largest step of the adaptive methods (inf: no bound)", positive=True),
    "bins": Parameter("bins of the min/max envelope over the whole run", int, positive=True, at_most=1e6),
}


@dataclass
class StudyResult:
    """Everything a run computed: per-method orbits and metrics, and the study's figure."""

    study: str
    parameters: dict[str, Any]
    trajectories: dict[str, list[Trajectory]]  # method -> its orbits (one, or an ensemble)
    metrics: dict[str, dict[str, float | int]]
    figure: list[Panel]
    series: list[Series] = field(default_factory=list)
    points: list[PointSet] = field(default_factory=list)
    report: dict[str, Any] = field(default_factory=dict)  # study-specific results, JSON-ready, in the summary
    shapes: list[Shape] = field(default_factory=list)
    rasters: list[Raster] = field(default_factory=list)
    interrupted: bool = False  # a study without trajectories says so itself

    @property
    def complete(self) -> bool:
        return not self.interrupted and all(
            t.status != "interrupted" for orbits in self.trajectories.values() for t in orbits
        )


@dataclass(frozen=True)
class Series:
    """One curve: a quantity of one method against time (a tail, samples, or an envelope edge)."""

    method: str
    quantity: str
    t: np.ndarray
    values: np.ndarray
    label: str
    orbit: int | None = None  # drawn in the orbit's colour, as its section points are


@dataclass(frozen=True)
class PointSet:
    """Section points of one method: (x, y) with the orbit each belongs to and its time."""

    method: str
    quantity: str
    xy: np.ndarray  # (n, 2)
    orbit: np.ndarray  # (n,) orbit index
    t: np.ndarray  # (n,) crossing time


@dataclass(frozen=True)
class Shape:
    """A drawing in a 2-D view: points, or line strips, at /<study>/<path>."""

    path: str
    kind: str  # points | strips
    xy: list[np.ndarray]  # points: one (n, 2) array; strips: one array per strip
    colour: tuple[int, int, int]
    radius: float = 1.5  # in UI points
    labels: list[str] | None = None
    show_labels: bool | None = None  # None: the viewer decides (points: hidden, on hover)


@dataclass(frozen=True)
class Raster:
    """Values on a grid over the box (x_lo, x_hi, y_lo, y_hi), row 0 at y_lo; NaN where none."""

    path: str  # drawn at /<study>/<path>
    values: np.ndarray  # (rows, columns)
    box: tuple[float, float, float, float]
    label: str
    value_range: tuple[float, float]  # the colour map's span


@dataclass(frozen=True)
class Panel:
    """One plot of the paper's figure: a quantity for every method, over a time range or,
    for point sets, over a box (x_lo, x_hi, y_lo, y_hi). With `views`, one 2-D view per entry
    (a path of shapes), side by side, each over the box or its own of `boxes`."""

    title: str
    quantity: str
    t_range: tuple[float, float] = (0.0, 0.0)
    box: tuple[float, float, float, float] | None = None
    views: tuple[str, ...] = ()
    boxes: tuple[tuple[float, float, float, float], ...] = ()  # per view, in place of box
    names: tuple[str, ...] = ()  # per view, in place of its path
    share: int = 3  # the row's height, relative


def is_system(params: dict[str, Any]) -> bool:
    """Whether the recipe's model is a system of eplab.models, not the elastic pendulum."""
    from eplab.models import MODELS as SYSTEMS

    model = params.get("model")
    return isinstance(model, str) and model in SYSTEMS  # any other value is refused by its type later


def model_of(params: dict[str, Any]) -> Model | System:
    """The recipe's model: the elastic pendulum at its resonance, eps and degree, or a system."""
    if is_system(params):
        from eplab import models

        return models.get(params["model"])
    resonance = Resonance.parse(params["resonance"])
    given = params["w_z"] or params["w_phi"]
    w = (params["w_z"] or resonance.m, params["w_phi"] or resonance.n) if given else None
    return Model(resonance, params["eps"], params["degree"] or resonance.degree, w, full=is_full(params["model"]))


def is_full(model: str) -> bool:
    if model not in MODELS:
        from eplab.models import MODELS as SYSTEMS

        raise EplabError(f"model = {shown(model)} must be one of {', '.join([*MODELS, *SYSTEMS])}")
    return model == "full"


def check_model(params: dict[str, Any]) -> Model | System:
    """The recipe's model, checked; for the pendulum, degree 0 becomes the resonance's order N."""
    model = model_of(params)  # checks resonance, eps, degree, frequencies
    if isinstance(model, Model):
        params["degree"] = model.degree
    return model


START_STATE = Parameter("the start state (q..., p...) of a system's orbit", list, item=float, belongs="system")
# the elastic pendulum's energy-drift orbit (paper sec. 4.1), for the studies that integrate it
PENDULUM_START = {
    "E0": Parameter("energy of the start point: H2 (the paper's H^3), or H with surface = H", belongs="pendulum"),
    "surface": Parameter("H2: p_z from H2 = E0 (the paper); H: from H = E0 of the integrated model", str,
                         belongs="pendulum"),
    "z0": Parameter("start z of the energy-drift orbit", belongs="pendulum"),
    "phi0": Parameter("start phi of the energy-drift orbit", belongs="pendulum"),
    "p_phi0": Parameter("start p_phi of the energy-drift orbit", belongs="pendulum"),
}


def check_start(system: System, x0: list[float]) -> None:
    """A system's start state x0: one value for each coordinate of its state."""
    if len(x0) != system.dimension:
        raise EplabError(f"x0 = {x0} must have {system.dimension} entries ({', '.join(map(str, system.state))})")


def check_integration(params: dict[str, Any]) -> dict[str, Any]:
    """The checks of a study that integrates one model: degree 0 -> N, methods against t_end, dt."""
    check_model(params)
    check_methods(params)
    return params


def check_methods(params: dict[str, Any]) -> list:
    methods = [get_method(name) for name in params["methods"]]
    for m in methods:
        check_run(m, params["t_end"], params["dt"], params["h_max"])
    return methods


def run_methods(
    model: Model,
    methods: list,
    x0: np.ndarray,
    params: dict[str, Any],
    probe: Probe,
    progress: Progress | None = None,
    stop: threading.Event | None = None,
) -> dict[str, Trajectory]:
    """Integrate x0 with every method, two at a time (one per core)."""
    progress = progress or (lambda method, fraction: None)

    def one(method):
        return integrate(
            model, method, x0, params["t_end"], dt=params["dt"], rtol=params["rtol"], atol=params["atol"],
            h0=params["h0"], h_max=params["h_max"], probe=probe, progress=lambda f: progress(method.name, f), stop=stop,
        )  # fmt: skip

    prepare(model, methods, x0, probe, params["rtol"])  # compile before the threads start
    with ThreadPoolExecutor(max_workers=2) as pool:  # adaptive methods first: they take longest
        futures = {m.name: pool.submit(one, m) for m in sorted(methods, key=lambda m: not m.adaptive)}
        return {m.name: [futures[m.name].result()] for m in methods}


SECTION_PROBE = Probe("energy", bins=10, tail=0.0, section=True)  # an ensemble drawn by its section points


def envelope_series(method: str, trajectory: Trajectory, quantity: str) -> list[Series]:
    """The min and max edges of a trajectory's envelope at the bin centres it reached."""
    centres = (np.arange(trajectory.envelope.shape[0]) + 0.5) * trajectory.bin_width
    reached = np.isfinite(trajectory.envelope[:, 0])
    return [
        Series(method, f"{quantity}/{edge}", centres[reached], trajectory.envelope[reached, i], f"{method} {edge}")
        for i, edge in enumerate(("min", "max"))
    ]


def fit_line(x: np.ndarray, y: np.ndarray, *extra: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of y against (1, x, *extra): the coefficients and their standard errors
    (NaN with no degree of freedom left)."""
    A = np.column_stack([np.ones_like(x), x, *extra])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    dof = len(x) - A.shape[1]
    if dof <= 0:
        return coef, np.full(A.shape[1], np.nan)
    residual = y - A @ coef
    return coef, np.sqrt(np.diag(residual @ residual / dof * np.linalg.inv(A.T @ A)))


def max_abs(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(np.max(np.abs(values))) if values.size else float("nan")


@dataclass(frozen=True)
class Study:
    """A named kind of computation: its parameters and the function that runs it."""

    name: str
    title: str
    parameters: dict[str, Parameter]
    metrics: dict[str, str]  # headline numbers per method, and what each means
    run: Callable[..., StudyResult]
    check: Callable[[dict[str, Any]], dict[str, Any]] | None = None  # None: check_integration
    progress_labels: Callable[[dict[str, Any]], list[str]] | None = None  # None: the methods
    cluster: bool = False  # runs its tasks on a dask cluster: run(..., scheduler=address or None)
    # its own table of a summary, for results that are not per method (None: a row per method)
    table: Callable[[dict[str, Any]], str] | None = None
    # its figure from recordings (matplotlib, loaded when it draws): eplab figure, eplab report
    figure: Callable[[list], Any] | None = None
    figure_of_several: bool = False  # draws several recordings side by side (the paper's panels)
    figure_in_recording: bool = False  # its recording shows the figure as an image (log axes rerun lacks)

    def resolve(self, params: dict[str, Any]) -> dict[str, Any]:
        return (self.check or check_integration)(params)

    def labels(self, params: dict[str, Any]) -> list[str]:
        return self.progress_labels(params) if self.progress_labels else list(params["methods"])

    def summary_table(self, summary: dict[str, Any]) -> str:
        """The table `eplab run` prints: the study's own, or a row per method with its metrics."""
        from eplab import tables

        return self.table(summary) if self.table else tables.methods(summary, list(self.metrics))


def _finite_or_none(v):
    return v if not isinstance(v, float) or np.isfinite(v) else None


def _json_value(v):
    return str(v) if isinstance(v, float) and not np.isfinite(v) else v  # JSON has no inf: "inf"


def summary(result: StudyResult) -> dict[str, Any]:
    """The run in plain JSON-ready values: status, parameters, per-method cost and metrics."""
    methods = {}
    for name, orbits in result.trajectories.items():
        if not orbits:  # a study that computed no trajectory of its own for this method
            methods[name] = {"status": "interrupted" if result.interrupted else "complete", "orbits": 0,
                             **{k: _finite_or_none(v) for k, v in result.metrics[name].items()}}  # fmt: skip
            continue
        failures = [t.failed_at for t in orbits if t.failed_at is not None]
        statuses = [t.status for t in orbits]
        row = {
            "status": next((s for s in ("interrupted", "nonfinite", "step_underflow") if s in statuses), "complete"),
            "orbits": len(orbits),
            "t_reached": min(t.t for t in orbits),
            "failed_at": min(failures) if failures else None,
            "steps": sum(t.steps for t in orbits),
            "rejected": sum(t.rejected for t in orbits),
            "step_min": min(t.step_min for t in orbits),
            "step_max": max(t.step_max for t in orbits),
            "cpu_s": round(sum(t.cpu_s for t in orbits), 4),
            **result.metrics[name],
        }
        methods[name] = {k: _finite_or_none(v) for k, v in row.items()}
    return {
        "study": result.study,
        "status": "complete" if result.complete else "partial",
        "parameters": {k: _json_value(v) for k, v in result.parameters.items()},
        "methods": methods,
        **result.report,
    }
