"""The lab from Python: run a study, integrate an orbit, map a section, measure a resonance domain.

Everything here raises EplabError with the command line's one-line message on bad input.
The command line (eplab.cli) is a thin layer over `run` and `Result.write`.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from eplab import arguments, outputs, recipes, tasks
from eplab.errors import EplabError, WriteError
from eplab.integration import Probe, check_run, integrate_ensemble
from eplab.methods import get_method, register
from eplab.methods.base import Composition, RungeKutta
from eplab.pendulum import Model, Resonance
from eplab.provenance import provenance
from eplab.studies import STUDIES, report_table
from eplab.studies.base import Progress, StudyResult, summary

if TYPE_CHECKING:  # a system's layer loads sympy: only when one is made or run
    from eplab.system import System

# the paper's model of its figures: 4:1 at eps = 0.05, truncated at N = 5
PAPER_RESONANCE, PAPER_EPS = "4:1", 0.05


# the largest requests the API takes: what fits in memory, and what a study allows
MAX_ORBITS = 1_000_000  # orbits of one ensemble
MAX_TIMES = 1_000_000  # requested output times of an orbit
MAX_VALUES = 1 << 26  # section points a call returns (points x returns)
MAX_DEGREE = 24  # a truncation degree (as a recipe's)
MAX_K = 10**8  # M = P^(k q) of a resonance domain


@dataclass
class Result:
    """A study's run: its summary (what `eplab run --json` prints), its series and section
    points as numpy arrays, and the recording on demand (`save`)."""

    recipe: str
    overrides: dict[str, Any]
    computed: StudyResult
    summary: dict[str, Any]

    @property
    def parameters(self) -> dict[str, Any]:
        return self.computed.parameters

    @property
    def metrics(self) -> dict[str, dict[str, Any]]:
        """Per method: status, steps, cost and the study's headline numbers."""
        return self.summary["methods"]

    @property
    def series(self) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
        """Per method and quantity (e.g. "energy/tail"): the time axis t and the values."""
        out: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
        for s in self.computed.series:
            name = s.quantity if s.orbit is None else f"{s.quantity}/orbit_{s.orbit}"
            out.setdefault(s.method, {})[name] = (s.t, s.values)
        return out

    @property
    def points(self) -> dict[str, dict[str, np.ndarray]]:
        """Per method and quantity: section points (n, 2) in (phi, p_phi) of the study's panels."""
        out: dict[str, dict[str, np.ndarray]] = {}
        for p in self.computed.points:
            out.setdefault(p.method, {})[p.quantity] = p.xy
        return out

    @property
    def table(self) -> str | None:
        """The study's own table (deps-fit's, work-precision's, ...) as the command line prints
        it; None for a study whose results are a row per method (see `metrics`)."""
        return report_table(self.summary)

    def _repr_mimebundle_(self, include=None, exclude=None):
        """In Jupyter: the recording in rerun's viewer, inline (with eplab[notebook]), above the
        run's table; elsewhere, or without the viewer, the table alone."""
        import tempfile

        from eplab import recording

        text = {"text/plain": self.table or f"{self.recipe}: {self.summary['status']}, methods {list(self.metrics)}"}
        try:
            with tempfile.TemporaryDirectory() as folder:
                viewer = recording.notebook_viewer(self.write(Path(folder)))
        except EplabError:
            return text
        bundle = viewer._repr_mimebundle_(include=include, exclude=exclude)
        data, metadata = bundle if isinstance(bundle, tuple) else (bundle, {})  # anywidget gives both
        return {**data, **text}, metadata

    def save(self, folder: str | Path = "recordings", command: str | None = None) -> Path:
        """Write the recording into `folder` (created if need be) under the run's own name,
        never over another file, as `eplab run --out folder` does; returns its path. command:
        what the manifest says replays the run (default: its `eplab run` line).

        Examples:
            >>> import tempfile
            >>> with tempfile.TemporaryDirectory() as folder:
            ...     print(run("energy-drift", dt=0.05, t_end=10.0, methods=["si"]).save(folder).name)
            energy-drift_dt=0.05_t_end=10.0_methods=si.rrd
        """
        folder = Path(folder)
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise WriteError(f"{folder}: cannot write there ({e.strerror})") from None
        return self.write(folder, command)

    def write(self, folder: Path, command: str | None = None) -> Path:
        """save() into a folder that must exist: the command line's, checked before the run,
        which may have vanished since (WriteError, as every failed write)."""
        from eplab import recording  # rerun loads here: computing needs none of it

        paths = frozenset(k for k, p in STUDIES[self.computed.study].parameters.items() if p.path)
        target = Path(folder) / f"{outputs.recording_stem(self.recipe, self.overrides, paths)}.rrd"
        command = command or " ".join(["eplab", "run", self.recipe,
                                       *(f"--set '{k}={_toml(v)}'" for k, v in self.overrides.items())])  # fmt: skip
        return recording.write(self.computed, target, self.summary, command)


def _toml(value) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return f'"{value}"' if isinstance(value, str) else repr(value)


def run(recipe: str | recipes.Recipe, *, progress: Progress | None = None, stop: threading.Event | None = None,
        scheduler: str | None = None, **overrides) -> Result:  # fmt: skip
    """Run a recipe (a shipped name, see `eplab list`, a path to a .toml file, or a
    recipes.Recipe) with any of its parameters overridden, as `eplab run` does. `methods` may
    hold your own Composition or RungeKutta beside names: it is registered under its name
    (eplab.methods.register).

    progress(method, fraction) is called as the integrators advance; setting `stop` ends
    them at their next chunk (the result is then partial). scheduler: the address of a dask
    scheduler (tcp://HOST:PORT) for a study that runs tasks (deps-fit); default
    $EPLAB_SCHEDULER, else a local cluster.

    Examples:
        >>> r = run("energy-drift", dt=0.05, t_end=100.0, methods=["si", "rk4"])
        >>> r.metrics["si"]["max_abs_energy_error"] < 1e-5 < r.metrics["rk4"]["max_abs_energy_error"]
        True
        >>> t, dH = r.series["si"]["energy/tail"]
        >>> bool(t[-1] == 100.0 and abs(dH).max() < 1e-5)
        True
    """
    arguments.instance("recipe", recipe, (str, recipes.Recipe), "a recipe's name or path, or a recipes.Recipe")
    if progress is not None and not callable(progress):
        raise arguments.ArgumentTypeError(f"progress must be a function (method, fraction), "
                                          f"got {arguments.shown(progress)}")
    if stop is not None and not callable(getattr(stop, "is_set", None)):
        raise arguments.ArgumentTypeError(f"stop must be a threading.Event, got {arguments.shown(stop)}")
    if scheduler is not None:
        arguments.text("scheduler", scheduler)
    if isinstance(overrides.get("methods"), (list, tuple)):  # a user's own methods by their names
        overrides = {**overrides, "methods": [m if isinstance(m, str) else register(m) for m in overrides["methods"]]}
    r = recipe if isinstance(recipe, recipes.Recipe) else recipes.load(recipe)
    params = recipes.resolve(r, overrides)
    on = {"scheduler": tasks.scheduler_address(scheduler)} if r.study.cluster else {}
    if scheduler is not None and not r.study.cluster:
        raise EplabError(f"study {r.study.name} runs in this process: a scheduler is for deps-fit and sweeps")
    wall0 = time.perf_counter()
    computed = r.study.run(params, progress=progress, stop=stop, **on)
    report = {"recipe": r.name, **summary(computed), "wall_s": round(time.perf_counter() - wall0, 3)}
    if stop is not None and stop.is_set():
        report["status"] = "partial"
    report["versions"] = provenance()
    return Result(r.name, overrides, computed, report)


@dataclass(frozen=True)
class Orbit:
    """One integrated orbit: its states at the requested times, where it ended, and the
    largest |H - H(0)| over every step it took."""

    times: np.ndarray  # (k,)
    states: np.ndarray  # (k, 2 d): (Z, Phi, P_z, P_phi), or a system's (q..., p...), at each time
    final: np.ndarray  # (2 d,) at t
    t: float  # where the orbit ended: t_end, or where it left finite values
    status: str  # complete, nonfinite, step_underflow
    steps: int
    max_energy_error: float


def model(hamiltonian, q, p, *, parameters: dict | None = None, section=None, direction: int = 1,
          name: str = "model", splitting: str = "auto") -> System:
    """A system from its Hamiltonian: a sympy expression in the coordinates q and momenta p
    (lists of sympy symbols, as many of each), the state laid out (q..., p...). Every other
    symbol of H is a parameter, given a value in `parameters` ({symbol or its name: value});
    parameters stay symbols in the compiled code, so a new value compiles nothing.

    section: the Poincare section g(q, p) = 0 (default q[0] = 0), crossed with dg/dt of the
    sign of `direction`. splitting: how the compositions split H (eplab.system): "rotation"
    (uncoupled oscillators plus shears), "kinetic" (T(p) plus shears) or "auto", the first
    that fits.

    Examples:
        >>> import sympy as sp
        >>> x, y, px, py = sp.symbols("x y p_x p_y")
        >>> hh = model((px**2 + py**2)/2 + (x**2 + y**2)/2 + x**2*y - y**3/3, q=[x, y], p=[px, py])
        >>> [part.name for part in hh.splitting.parts]
        ['rotation', 'kick']
    """
    import sympy as sp

    from eplab.system import System

    arguments.text("name", name)
    if not isinstance(q, (list, tuple)) or not isinstance(p, (list, tuple)):
        raise arguments.ArgumentTypeError(f"q and p must be lists of sympy symbols, got {arguments.shown(q)} and "
                                          f"{arguments.shown(p)}")  # fmt: skip
    if parameters is not None and not isinstance(parameters, dict):
        raise arguments.ArgumentTypeError(f"parameters must be a dict {{symbol: value}}, got {arguments.shown(parameters)}")
    free = {str(s): s for s in getattr(hamiltonian, "free_symbols", ())}
    given = []
    for key, value in (parameters or {}).items():
        symbol = free.get(key) if isinstance(key, str) else key
        if not isinstance(symbol, sp.Symbol):
            raise arguments.ArgumentValueError(f"parameter {arguments.shown(key)} is no symbol of H")
        given.append((symbol, arguments.real(f"parameter {key}", value)))
    given.sort(key=lambda item: str(item[0]))
    if section is not None and not isinstance(section, sp.Expr):
        raise arguments.ArgumentTypeError(f"section must be a sympy expression g(q, p), got {arguments.shown(section)}")
    if isinstance(direction, bool) or direction not in (1, -1):
        raise arguments.ArgumentValueError(f"direction must be +1 or -1, got {arguments.shown(direction)}")
    return System(name, hamiltonian, tuple(q), tuple(p), tuple(given), section, int(direction), splitting)


def paper_model(resonance: str = PAPER_RESONANCE, eps: float = PAPER_EPS, degree: int = 0) -> Model:
    """The truncated model of a resonance m:n at eps; degree 0 means its order N.

    Examples:
        >>> model = paper_model("6:1", 0.05)
        >>> model.degree, [float(w) for w in model.frequencies]
        (7, [6.0, 1.0])
    """
    res = Resonance.parse(arguments.text("resonance", resonance))
    eps = arguments.real("eps", eps, positive=True, below=1.0)
    degree = arguments.whole("degree", degree, at_most=MAX_DEGREE)
    return Model(res, eps, degree or res.degree)


def method_of(method) -> Composition | RungeKutta:
    """A method by name (see eplab.methods.METHODS), or a user's own Composition or RungeKutta.

    Examples:
        >>> method_of("si").order, method_of(method_of("rk4")).name
        (4, 'rk4')
    """
    if isinstance(method, (Composition, RungeKutta)):
        return method
    return get_method(arguments.instance("method", method, str, "a method's name, a Composition or a RungeKutta"))


def integrate(method, x0, t_end: float, *, dt: float | None = None, model: Model | None = None, times=(),
              rtol: float = 1e-12, atol: float = 1e-12) -> Orbit | list[Orbit]:  # fmt: skip
    """Integrate x0 = (Z, Phi, P_z, P_phi), or the rows of an (n, 4) array, from t = 0 to t_end;
    on a system of eplab.model, x0 = (q..., p...).

    method: a name ("si", "rk4", "rk78", ...) or your own Composition or RungeKutta; dt for the
    fixed-step ones, rtol/atol for the adaptive ones. model: default the paper's 4:1 model at
    eps = 0.05 (see `paper_model`). times: where to report the states (within [0, t_end]);
    t_end is always reported. An ensemble runs on every core.

    Examples:
        >>> x0 = paper_model().on_h2_surface(5.0, 0.0, 1.55, 0.0)
        >>> orbit = integrate("si", x0, 100.0, dt=0.05, times=[50.0])
        >>> orbit.states.shape, orbit.status
        ((2, 4), 'complete')
        >>> bool(orbit.max_energy_error < 1e-5)
        True
    """
    method = method_of(method)
    model = _model(model)
    X = arguments.rows("x0", x0, _dimension(model), at_most=MAX_ORBITS)
    t_end = arguments.real("t_end", t_end, positive=True)
    dt, rtol, atol = _steps(method, dt, rtol, atol)
    times = _times(times, t_end)
    check_run(method, t_end, dt, math.inf)  # a step count that fits, before anything compiles
    samples = np.unique(np.append(np.asarray(times, dtype=float), t_end))
    orbits = integrate_ensemble(model, method, X, t_end, dt=dt, rtol=rtol, atol=atol,
                                probe=Probe("energy", bins=1, tail=0.0, samples=samples))  # fmt: skip
    out = [Orbit(samples, tr.sampled, tr.state, tr.t, tr.status, tr.steps, float(np.nanmax(np.abs(tr.envelope))))
           for tr in orbits]  # fmt: skip
    return out[0] if np.ndim(x0) == 1 else out


def section(method, points, returns: int, *, dt: float = 0.05, E0: float = 5.0, model: Model | None = None) -> np.ndarray:
    """The first `returns` returns of the points (phi, p_phi) of Sigma = {z = 0, p_z > 0} on
    H = E0 under the method's own map: an array (points, returns, 2), NaN where an orbit
    stopped. model: default the paper's 4:1 model at eps = 0.05; on a system of eplab.model
    the section q[0] = 0, points and returns in the other coordinates (q[1:]..., p[1:]...).

    Examples:
        >>> P = section("si", [[1.0, 0.0]], 20)
        >>> P.shape
        (1, 20, 2)
    """
    from eplab.analysis.section_map import SectionMap

    method = method_of(method)
    model = _model(model)
    points = arguments.rows("points", points, _dimension(model) - 2, at_most=MAX_ORBITS)
    returns = arguments.whole("returns", returns, at_least=1, at_most=MAX_VALUES // len(points))
    dt = arguments.real("dt", dt, positive=True)
    E0 = arguments.real("E0", E0, positive=isinstance(model, Model))
    if not isinstance(model, Model):
        return _system_section(model, method, points, returns, dt, E0)
    P = SectionMap(model, method, dt, E0)
    states = P.lift(points)
    return P.advance(states, returns)[0]


def chaos(method, points, t_end: float, *, dt: float | None = 0.05, E0: float = 5.0, model: Model | System | None = None,
          direction=None, rtol: float = 1e-12, atol: float = 1e-12):  # fmt: skip
    """MEGNO <Y>, FLI and the largest Lyapunov exponent of the orbits from the points (phi,
    p_phi) of Sigma on H = E0, with the method's own tangent map (eplab.analysis.chaos.
    Indicators). An embedded pair steps under rtol and atol. model: default the paper's 4:1
    model at eps = 0.05; on a system of eplab.model, points as for `section`. direction: the
    tangent vector's start before it is put on the energy surface, default all ones.

    Examples:
        >>> found = chaos("si", [[1.0, 0.0]], 1000.0)
        >>> bool(0 < found.megno[0] < 2)
        True
    """
    from eplab.analysis.chaos import indicators
    from eplab.analysis.section_map import lift

    method = method_of(method)
    model = _model(model)
    D = _dimension(model)
    points = arguments.rows("points", points, D - 2, at_most=MAX_ORBITS)
    t_end = arguments.real("t_end", t_end, positive=True)
    dt, rtol, atol = _steps(method, dt, rtol, atol)
    E0 = arguments.real("E0", E0, positive=isinstance(model, Model))
    direction = arguments.rows("direction", (1.0,) * D if direction is None else direction, D, at_most=1)[0]
    if not direction.any():
        raise arguments.ArgumentValueError("direction must not be zero")
    check_run(method, t_end, dt, math.inf)
    X = lift(model, E0, points) if isinstance(model, Model) else model.lift(points, E0)
    off = np.flatnonzero(~np.all(np.isfinite(X), axis=1))
    if off.size:
        raise EplabError(f"point {off[0]} {np.asarray(points, dtype=float).reshape(-1, D - 2)[off[0]].tolist()} is off "
                         f"the level H = {E0:g}")  # fmt: skip
    return indicators(model, method, X, t_end, None if method.adaptive else dt, direction=direction, rtol=rtol,
                      atol=atol)  # fmt: skip


def _model(model) -> Model | System:
    if model is None:
        return paper_model()
    if isinstance(model, Model):
        return model
    from eplab.system import System

    return arguments.instance("model", model, System, "a Model (see paper_model) or a system (see model)")


def _dimension(model: Model | System) -> int:
    return 4 if isinstance(model, Model) else model.dimension


def _system_section(system: System, method, points, returns: int, dt: float, E0: float) -> np.ndarray:
    """section() on a system: its returns to q[0] = 0 in the other coordinates."""
    from eplab.engine import Engine

    if method.adaptive:
        raise EplabError(f"the section map needs a fixed-step method; {method.name} is adaptive")
    X = system.lift(points, E0)
    d = system.degrees
    out = np.full((len(X), returns, system.dimension - 2), np.nan)
    live = np.all(np.isfinite(X), axis=1)
    if live.any():
        run = Engine(system, method).returns(X[live], returns, dt)
        rows = run.crossings["state"]
        kept = np.arange(returns)[None, :] < run.orbit["crossings"][:, None]
        others = [k for k in range(system.dimension) if k not in (0, d)]
        out[live] = np.where(kept[:, :, None], rows[:, :, others], np.nan)
    return out


def _steps(method, dt, rtol, atol) -> tuple[float | None, float, float]:
    """dt (required by a fixed-step method), rtol and atol, checked."""
    if dt is None and not method.adaptive:
        raise arguments.ArgumentValueError(f"dt must be given: {method.name} is a fixed-step method")
    dt = None if dt is None else arguments.real("dt", dt, positive=True)
    return dt, arguments.real("rtol", rtol, positive=True), arguments.real("atol", atol, positive=True)


def _times(times, t_end: float) -> np.ndarray:
    """The requested output times: a list of them within [0, t_end], perhaps empty."""
    if isinstance(times, (str, bytes)) or not isinstance(times, (list, tuple, np.ndarray)):
        raise arguments.ArgumentTypeError(f"times must be a list of times, got {arguments.shown(times)}")
    if len(times) == 0:
        return np.empty(0)
    t = arguments.values("times", times, at_most=MAX_TIMES)
    if t.min() < 0 or t.max() > t_end:
        raise arguments.ArgumentValueError(f"times must lie within [0, t_end = {t_end:g}]")
    return t


def resonance_domain(resonance: str, eps: float, *, E0: float = 5.0, dt: float = 0.025, method="si",
                     degree: int = 0, k_max: int = 10_000):  # fmt: skip
    """Measure the width d_eps of the resonance domain of m:n at eps on H = E0, as deps-fit
    does for one point: the chain's periodic points, its separatrices, d_eps and the
    pendulum-model check beside it (eplab.analysis.resonance_domain.ResonanceDomain).

    Examples:
        >>> d = resonance_domain("4:1", 0.05)
        >>> bool(0.1 < d.d_eps < 0.3 and abs(d.d_check / d.d_eps - 1) < 0.05)
        True
    """
    from eplab.analysis.resonance_domain import resonance_domain as measure
    from eplab.analysis.section_map import SectionMap

    model = paper_model(resonance, eps, degree)
    E0, dt = arguments.real("E0", E0, positive=True), arguments.real("dt", dt, positive=True)
    k_max = arguments.whole("k_max", k_max, at_least=1, at_most=MAX_K)
    return measure(SectionMap(model, method_of(method), dt, E0), model.resonance, k_max=k_max)
