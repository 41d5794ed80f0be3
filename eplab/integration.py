"""Run one method on one model, as the studies read it: Probe in, a Trajectory per orbit out.

Every model runs on the engine of its system (eplab.engine): the elastic pendulum's
Hamiltonian as Model.system, or a system of eplab.model. The engine advances in chunks, so
progress shows and a stop request is honoured between them; what every chunk observed is
kept, so a stopped or failed run still returns everything it computed. Here: the checks
before a run, compiling ahead on every core, and scipy's solve_ivp as an independent
cross-check on the same compiled field.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from eplab.errors import EplabError
from eplab.methods.base import Composition, Scipy
from eplab.pendulum import Model

log = logging.getLogger(__name__)

OBSERVABLES = ("none", "energy", "normal_mode")
WATCHES = {"none": "none", "energy": "energy", "normal_mode": "mode"}  # the engine's watch of each observable
SCIPY_RTOL_FLOOR = 100 * np.finfo(float).eps  # scipy's explicit Runge-Kutta methods take no smaller rtol
MAX_STEPS = 1 << 53  # of a fixed-step run: every step count is an exact double
ADAPTIVE_TAIL_ROWS = 1 << 18


@dataclass(frozen=True)
class Probe:
    """What a run keeps: an envelope of one observable, a full-resolution tail, samples.

    observable: "energy" (H - H(0)), "normal_mode" (q[0] against its linear oscillation: on
        the pendulum Z minus the exact normal mode; eplab.system.System.mode), or
        "none" (only the final state and samples, as in benchmarks and convergence tests).
    bins: min/max envelope bins over the whole run.
    tail: the last `tail` seconds are kept at every step.
    samples: times at which the state is wanted exactly (sorted, within the run).
    section: keep every crossing of the system's section (on the pendulum Z = 0 going up,
        the paper's Sigma), located to the method's own accuracy on its partial steps.
    """

    observable: str = "energy"
    bins: int = 5000
    tail: float = 10.0
    samples: np.ndarray = field(default_factory=lambda: np.empty(0))
    section: bool = False


@dataclass
class Trajectory:
    method: str
    status: str  # complete | interrupted | nonfinite | step_underflow
    t: float
    state: np.ndarray
    steps: int
    rejected: int
    step_min: float
    step_max: float
    cpu_s: float
    wall_s: float  # for an ensemble, this orbit's share of the ensemble's wall time
    bin_width: float
    envelope: np.ndarray  # (bins, 2): min, max of the observable per bin; NaN where not reached
    tail: np.ndarray  # (n, 2 d + 2): t, state, observable
    sample_t: np.ndarray
    sampled: np.ndarray  # (len(sample_t), 2 d); NaN rows where the run never got there
    crossings: np.ndarray  # (n, 2 d): t, the coordinates but q[0] and p[0], H - H(0) at each crossing
    failed_at: float | None = None
    evaluations: int = 0  # of the force: vector fields (Runge-Kutta, scipy), H^1 kicks (splittings)

    @property
    def complete(self) -> bool:
        return self.status == "complete"


def evaluations_per_step(method) -> int:
    """Force evaluations a step costs: its stages, or its kicks by H^1 (the costly part of a
    splitting; its rotations and g(Z) are cheaper)."""
    if isinstance(method, Composition):
        return sum(part == "H1" for part, _ in method.flows)
    return method.stages


def check_run(method, t_end: float, dt: float | None, h_max: float = np.inf) -> None:
    """Refuse a run before it starts: non-positive lengths, a t_end that is not a whole
    number of fixed steps, more than 2^53 steps (fixed, or adaptive at most h_max long), a
    run too long for scipy's Python loop."""
    if not 0 < t_end < np.inf:
        raise EplabError(f"t_end = {t_end} must be positive and finite")
    if method.adaptive and not t_end / h_max <= MAX_STEPS:
        raise EplabError(f"h_max = {h_max:g} allows t_end / h_max = {t_end / h_max:.3g} steps; at most 2^53 = {MAX_STEPS:.3g}")
    if not method.adaptive:
        if dt is None or not dt > 0:
            raise EplabError(f"dt = {dt} must be positive")
        if not t_end / dt <= MAX_STEPS:
            raise EplabError(f"t_end / dt = {t_end / dt:.3g} steps; at most 2^53 = {MAX_STEPS:.3g} (where t = n dt is exact)")
        n_end = round(t_end / dt)
        if n_end < 1 or abs(n_end * dt - t_end) > 1e-9 * t_end:
            raise EplabError(f"t_end = {t_end:g} is not a whole number of steps of dt = {dt:g}")
    limit = getattr(method, "max_t_end", None)
    if limit is not None and t_end > limit:
        raise EplabError(
            f"{method.name} is scipy's Python-loop cross-check for short runs: "
            f"t_end = {t_end:g} exceeds its limit {limit:g}"
        )


def crossing_capacity(model, t_end: float, dt: float | None) -> int:
    """Room for an orbit's crossings of its section, with margin: for the elastic pendulum one
    per spring period 2 pi / w_z; a system names no frequency to count by, so one per unit of
    time or per ten steps, whichever is more."""
    if isinstance(model, Model):
        return int(1.25 * t_end * model.frequencies[0] / (2 * np.pi)) + 64
    return int(1.25 * t_end * max(1.0, 0.1 / (dt or 0.1))) + 64


def system_of(model):
    """The system a model runs on: the elastic pendulum's Hamiltonian as a system of
    eplab.model (Model.system), or a system itself."""
    return model.system if isinstance(model, Model) else model


def prepare(model, methods, X0, probe: Probe, rtol: float = 1e-12) -> None:
    """Before a run of these methods from the start points X0 with this probe: compile, or
    load, what it calls (eplab.engine.compile_ahead: a first run compiles one method per core)."""
    from eplab.engine import Warm, compile_ahead

    system = system_of(model)
    n = np.reshape(X0, (-1, system.dimension)).shape[0]
    compile_ahead([Warm(system, m, ("orbits",), n, len(probe.samples) > 0, rtol) for m in methods
                   if not isinstance(m, Scipy)])  # fmt: skip


def integrate(model, method, x0, t_end: float, **options) -> Trajectory:
    """Integrate x0 from t = 0 to t_end with `method`, keeping what `probe` asks for.

    Options as for integrate_ensemble; one orbit runs on the calling thread.
    """
    return integrate_ensemble(model, method, np.asarray(x0, dtype=float)[None, :], t_end, **options)[0]


def integrate_ensemble(
    model,
    method,
    X0,
    t_end: float,
    *,
    dt: float | None = None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    h0: float = 0.01,
    h_max: float = np.inf,
    probe: Probe = Probe(),
    progress: Callable[[float], None] | None = None,
    stop: threading.Event | None = None,
) -> list[Trajectory]:
    """Integrate every row of X0 (orbits, 2 d) to t_end on the engine of the model's system;
    an ensemble runs on every core. The section's crossings are rows (t, the coordinates but
    q[0] and p[0], H - H(0)): for the elastic pendulum (t, Phi, P_phi, H - H(0)) on Z = 0.

    For an ensemble each Trajectory's cpu_s is its share of the process CPU time.
    """
    from eplab.engine import Engine

    system = system_of(model)
    X = np.array(X0, dtype=float).reshape(-1, system.dimension)
    check_run(method, t_end, dt, h_max)
    if probe.observable not in OBSERVABLES:
        raise EplabError(f"unknown observable {probe.observable!r}; known: {', '.join(OBSERVABLES)}")
    samples = np.asarray(probe.samples, dtype=float)
    if samples.size and (np.any(np.diff(samples) < 0) or samples[0] < 0 or samples[-1] > t_end * (1 + 1e-12)):
        raise EplabError("sample times must be sorted and lie within [0, t_end]")
    if isinstance(method, Scipy):
        if probe.section:
            raise EplabError(f"{method.name} does not draw Poincare sections (its steps are scipy's)")
        return [_integrate_scipy(system, method, x, t_end, rtol, atol, h0, h_max, probe, samples) for x in X]
    engine = Engine(system, method)
    watch = WATCHES[probe.observable]
    if watch == "mode":
        system.mode  # noqa: B018 -- a system without oscillators says so before anything runs
    capacity = crossing_capacity(model, t_end, dt) if probe.section else 0
    clock_of = time.thread_time if len(X) == 1 else time.process_time
    engine.warm(("orbits",), len(X), samples.size > 0, rtol)  # so that cpu_s never counts compiling
    cpu0, wall0 = clock_of(), time.perf_counter()
    rows = (int(np.ceil(min(probe.tail, t_end) / dt)) + 2 if dt else ADAPTIVE_TAIL_ROWS) if probe.tail > 0 else 0
    run = engine.integrate(X, t_end, dt=dt, rtol=rtol, atol=atol, h0=h0, h_max=h_max, times=samples, crossings=capacity,
                           bins=probe.bins, watch=watch, tail=(t_end - probe.tail, rows), progress=progress,
                           stop=stop)  # fmt: skip
    n = len(X)
    cpu, wall = (clock_of() - cpu0) / n, (time.perf_counter() - wall0) / n
    d = system.degrees
    others = [k for k in range(system.dimension) if k not in (0, d)]
    out = []
    for i in range(n):
        record = run.orbit[i]
        kept = run.crossings[i][: record["crossings"]]
        crossings = np.column_stack([kept["t"], kept["state"][:, others], engine.energy(kept["state"]) - record["h0"]]
                                    ) if len(kept) else np.empty((0, len(others) + 2))  # fmt: skip
        status = run.status(i, t_end)
        steps = int(record["accepted"])
        out.append(Trajectory(
            method=method.name, status=status, t=run.t(i), state=run.X[i].copy(), steps=steps,
            rejected=int(record["rejected"]), step_min=float(record["h_min"]) if method.adaptive else dt,
            step_max=float(record["h_max"]) if method.adaptive else dt, cpu_s=cpu, wall_s=wall,
            bin_width=t_end / probe.bins, envelope=run.envelope[i], tail=run.tail[i][: record["tail"]].copy(),
            sample_t=run.sample_t, sampled=run.sampled[i], crossings=crossings,
            failed_at=float(record["failed_at"]) if status in ("nonfinite", "step_underflow") else None,
            evaluations=evaluations_per_step(method) * (steps + int(record["rejected"])),
        ))  # fmt: skip
    return out


def step(model, method, x, h: float) -> np.ndarray:
    """One step of size h (negative h steps backwards) from x, with the compiled kernels."""
    from eplab.engine import Engine

    return Engine(system_of(model), method).step(x, h)


def _integrate_scipy(system, method, x0, t_end, rtol, atol, h0, h_max, probe, samples) -> Trajectory:
    """The same Trajectory from scipy's solve_ivp on the compiled field: every step observed,
    samples from its dense output."""
    from scipy.integrate import solve_ivp

    from eplab import codegen, engine

    library = codegen.library(system)
    c = library.coefficients(system.values)
    f = np.empty(system.dimension)

    def field(t, y):
        library.call("fields", np.ascontiguousarray(y, dtype=float), 1, c, f)
        return f.copy()

    if rtol < SCIPY_RTOL_FLOOR:  # scipy would raise it with a warning of two lines; one here
        log.info("%s: rtol = %g raised to scipy's floor %.3g", method.name, rtol, SCIPY_RTOL_FLOOR)
        rtol = SCIPY_RTOL_FLOOR
    cpu0, wall0 = time.thread_time(), time.perf_counter()
    sol = solve_ivp(field, (0.0, t_end), x0, method=method.scipy_name,
                    rtol=rtol, atol=atol, first_step=h0, max_step=h_max, dense_output=samples.size > 0)  # fmt: skip
    cpu, wall = time.thread_time() - cpu0, time.perf_counter() - wall0  # scipy's own work, not the observing
    t, states = sol.t[1:], np.ascontiguousarray(sol.y[:, 1:].T)
    envelope, tail = np.full((probe.bins, 2), np.nan), np.empty((0, system.dimension + 2))
    if probe.observable != "none" and t.size:
        seen = engine.watched(system, x0, t, states, t_end, bins=probe.bins, tail=(t_end - probe.tail, t.size),
                              watch=WATCHES[probe.observable])  # fmt: skip
        envelope, tail = seen.envelope[0], seen.tail[0][: seen.orbit[0]["tail"]].copy()
    steps = np.diff(sol.t)
    return Trajectory(
        method=method.name,
        status="complete" if sol.success else "step_underflow",
        t=float(sol.t[-1]),
        state=sol.y[:, -1].copy(),
        steps=int(steps.size),
        rejected=0,
        step_min=float(steps[:-1].min() if steps.size > 1 else steps.min()),
        step_max=float(steps.max()),
        cpu_s=cpu,
        wall_s=wall,
        bin_width=t_end / probe.bins,
        envelope=envelope,
        tail=tail,
        sample_t=samples,
        sampled=sol.sol(samples).T if samples.size else np.empty((0, system.dimension)),
        crossings=np.empty((0, system.dimension)),
        failed_at=None if sol.success else float(sol.t[-1]),
        evaluations=int(sol.nfev),
    )
