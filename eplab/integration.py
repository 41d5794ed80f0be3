"""Run one method on one model: the Python side of the compiled drivers.

The drivers (eplab/drivers.py) advance in chunks so that progress can be shown and a stop
request honoured between chunks; what every chunk observed is kept, so a stopped or failed
run still returns everything it computed.
"""

from __future__ import annotations

import logging
import multiprocessing
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from eplab import drivers, kernels
from eplab.errors import EplabError
from eplab.flows import PARTS
from eplab.methods.base import Composition, RungeKutta, Scipy
from eplab.pendulum import Model

log = logging.getLogger(__name__)

OBSERVABLES = ("none", "energy", "normal_mode")
SCIPY_RTOL_FLOOR = 100 * np.finfo(float).eps  # scipy's explicit Runge-Kutta methods take no smaller rtol
MAX_STEPS = 1 << 53  # of a fixed-step run: every step count is an exact double
FIXED_CHUNK = 1 << 19  # steps per call: tens of milliseconds, so progress moves and stops are prompt
ADAPTIVE_CHUNKS = 400  # the first chunk's share of the run; a chunk quicker than CHUNK_S doubles the next
CHUNK_S = 0.02
ADAPTIVE_TAIL_ROWS = 1 << 18


@dataclass(frozen=True)
class Probe:
    """What a run keeps: an envelope of one observable, a full-resolution tail, samples.

    observable: "energy" (H - H(0)), "normal_mode" (Z minus the exact normal mode), or
        "none" (only the final state and samples, as in benchmarks and convergence tests).
    bins: min/max envelope bins over the whole run.
    tail: the last `tail` seconds are kept at every step.
    samples: times at which the state is wanted exactly (sorted, within the run).
    section: keep every upward crossing of Z = 0 (the paper's Sigma), located to the
        method's own accuracy by root-finding on its partial step.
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
    tail: np.ndarray  # (n, 6): t, Z, Phi, P_z, P_phi, observable
    sample_t: np.ndarray
    sampled: np.ndarray  # (len(sample_t), 4); NaN rows where the run never got there
    crossings: np.ndarray  # (n, 4): t, Phi, P_phi, H - H(0) at each upward crossing of Z = 0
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


def crossing_capacity(model: Model, t_end: float) -> int:
    """Room for the crossings of Z = 0: one per spring period 2 pi / w_z, with margin."""
    return int(1.25 * t_end * model.frequencies[0] / (2 * np.pi)) + 64


OBSERVABLE_CODES = {"none": drivers.NO_OBSERVABLE, "energy": drivers.ENERGY_ERROR, "normal_mode": drivers.NORMAL_MODE_ERROR}
STATUS = {drivers.RUNNING: "complete", drivers.NONFINITE: "nonfinite", drivers.STEP_UNDERFLOW: "step_underflow"}


def _probes(probe: Probe, model: Model, X: np.ndarray, t_end: float) -> np.ndarray:
    """The drivers' PROBE record of each orbit (row of X)."""
    out = np.zeros(X.shape[0], dtype=drivers.PROBE)
    out["observable"] = OBSERVABLE_CODES[probe.observable]
    out["h0"] = model.energy(X)
    out["bin_width"] = t_end / probe.bins
    out["tail_from"] = t_end - probe.tail
    out["section"] = probe.section
    out["x0"] = X
    return out


def prepare(model: Model, methods, X0, t_end: float, dt: float | None, probe: Probe) -> None:
    """Before a run of these methods from the start points X0 with this probe: say which
    methods must compile, and compile what the run calls, one method per core (numba compiles
    one function at a time in a process); a single one compiles at its first call."""
    if not isinstance(model, Model):  # a system compiles at its first call (eplab.engine)
        return
    todo = kernels.uncompiled(model.structure, [m for m in methods if isinstance(m, (Composition, RungeKutta))])
    if len(todo) < 2:
        return
    X = np.array(X0, dtype=float).reshape(-1, 4)
    model.energy(X)  # the model's own kernels first, which every worker then loads
    on_every_core(_compile, [(model, m, X, t_end, dt, probe) for m in todo])


_CORES = numba.config.NUMBA_NUM_THREADS


def on_every_core(function, jobs: list) -> None:
    """function(job) for every job in spawned processes, one per core: for compiling, which
    numba does one function at a time in a process. In this process if one core or job, or
    in a daemon process (a dask worker), which may have no children. A job whose function
    returns a name is said in the log as it finishes, so a first run's wait shows progress."""
    start = time.perf_counter()

    def finished(name) -> None:
        if name:
            log.info("compiled %s (%.1f s)", name, time.perf_counter() - start)

    if len(jobs) < 2 or _CORES < 2 or multiprocessing.current_process().daemon:
        for job in jobs:
            finished(function(job))
        return
    context = multiprocessing.get_context("spawn")
    # leaving the block terminates the processes: an interrupt stops their compiling at once
    with context.Pool(min(_CORES, len(jobs)), initializer=_quiet) as pool:
        for name in pool.imap_unordered(function, jobs):
            finished(name)


def _quiet() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what an interrupt stops


def _compile(job) -> str:
    model, method, X, t_end, dt, probe = job
    _warm_up(model, method, X, t_end, dt, probe, np.asarray(probe.samples, dtype=float))
    return method.name


def integrate(model: Model, method, x0, t_end: float, **options) -> Trajectory:
    """Integrate x0 from t = 0 to t_end with `method`, keeping what `probe` asks for.

    Options as for integrate_ensemble; one orbit runs on the calling thread.
    """
    return integrate_ensemble(model, method, np.asarray(x0, dtype=float)[None, :], t_end, **options)[0]


def integrate_ensemble(
    model: Model,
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
    """Integrate every row of X0 (orbits, 4) to t_end; more than one orbit runs on all cores.

    For an ensemble each Trajectory's cpu_s is its share of the process CPU time.
    """
    if isinstance(model, Model) and not isinstance(method, (Composition, RungeKutta, Scipy)):
        model = model.system  # a method of a kind the pendulum's kernels do not take: on its system twin
    if not isinstance(model, Model):  # a system of eplab.model: its engine
        return _integrate_system(model, method, X0, t_end, dt, rtol, atol, h0, h_max, probe, progress, stop)
    X = np.array(X0, dtype=float).reshape(-1, 4)
    n = X.shape[0]
    check_run(method, t_end, dt, h_max)
    if probe.observable not in OBSERVABLES:
        raise EplabError(f"unknown observable {probe.observable!r}; known: {', '.join(OBSERVABLES)}")
    samples = np.asarray(probe.samples, dtype=float)
    if samples.size and (np.any(np.diff(samples) < 0) or samples[0] < 0 or samples[-1] > t_end * (1 + 1e-12)):
        raise EplabError("sample times must be sorted and lie within [0, t_end]")
    if isinstance(method, Scipy):
        if probe.section:
            raise EplabError(f"{method.name} does not draw Poincare sections (its steps are scipy's)")
        return [_integrate_scipy(model, method, x, t_end, rtol, atol, h0, h_max, probe, samples) for x in X]
    kernel = kernels.method_module(model.structure, method)
    c, w = model.coefficients, model.frequencies
    probes = _probes(probe, model, X, t_end)
    env = np.full((n, probe.bins, 2), [np.inf, -np.inf])
    sampled = np.full((n, samples.size, 4), np.nan)
    counters = np.zeros(n, dtype=drivers.COUNTERS)
    crossings = np.empty((n, crossing_capacity(model, t_end) if probe.section else 0, 4))
    stop = stop or threading.Event()
    progress = progress or (lambda fraction: None)
    clock_of = time.thread_time if n == 1 else time.process_time
    _warm_up(model, method, X, t_end, dt, probe, samples)  # so that cpu_s never counts compiling
    cpu0, wall0 = clock_of(), time.perf_counter()
    running = lambda: np.any(counters["status"] == drivers.RUNNING)
    if method.adaptive:
        run = kernel.run_adaptive if n == 1 else kernel.run_adaptive_parallel
        tail = np.empty((n, ADAPTIVE_TAIL_ROWS if probe.tail > 0 else 0, 6))
        clocks = np.zeros(n, dtype=drivers.CLOCK)
        clocks["h"], clocks["h_min"], clocks["failed_at"] = h0, np.inf, np.nan
        control = drivers.Control(rtol=float(rtol), atol=float(atol), h_min=1e-12 * t_end, h_max=float(h_max),
                                  safety=0.9, factor_min=0.2, factor_max=5.0, exponent=1.0 / (method.order + 1))  # fmt: skip
        span = t_end / ADAPTIVE_CHUNKS
        t_stop = 0.0
        while t_stop < t_end and running() and not stop.is_set():
            t_stop = min(t_end, t_stop + span)
            chunk0 = time.perf_counter()
            run(X, clocks, t_stop, t_end, control, c, w, probes, env, tail, samples, sampled, counters, crossings)
            progress(float(clocks["t"].min()) / t_end)
            if time.perf_counter() - chunk0 < CHUNK_S:  # a call costs microseconds: not for short runs
                span *= 2
        t, steps = clocks["t"], counters["accepted"]
        step_min, step_max, failed_at = clocks["h_min"], clocks["h_max"], clocks["failed_at"]
    else:
        n_end = round(t_end / dt)
        tail = np.empty((n, int(np.ceil(min(probe.tail, t_end) / dt)) + 2, 6))  # a tail longer than the run is the run
        done = np.zeros(n, dtype=np.int64)
        blocks = n > 1 and isinstance(method, Composition) and not samples.size and probe.tail == 0
        block = -(-n // numba.get_num_threads())  # one block of orbits per core
        flows = flow_rows(method)
        n1 = 0
        while n1 < n_end and running() and not stop.is_set():
            n1 = min(n_end, n1 + max(1, FIXED_CHUNK // n))
            if blocks:
                kernel.run_blocks_parallel(flows, X, done, n1, dt, c, w, probes, env, counters, crossings, block)
            else:
                run = kernel.run_fixed if n == 1 else kernel.run_fixed_parallel
                run(flows, X, done, n1, dt, c, w, probes, env, tail, samples, sampled, counters, crossings)
            progress(n1 / n_end)
        t = done * dt
        steps = done
        step_min = step_max = np.full(n, dt)
        failed_at = (done + 1) * dt
    cpu, wall = (clock_of() - cpu0) / n, (time.perf_counter() - wall0) / n
    return [_trajectory(method, probe, samples, t_end, cpu, wall, X[i], float(t[i]), int(steps[i]),
                        float(step_min[i]), float(step_max[i]), float(failed_at[i]), env[i], tail[i], sampled[i],
                        counters[i], crossings[i]) for i in range(n)]  # fmt: skip


def _integrate_system(system, method, X0, t_end, dt, rtol, atol, h0, h_max, probe, progress, stop) -> list[Trajectory]:
    """integrate_ensemble on a system of eplab.model, by eplab.engine: the same Trajectory,
    its crossings (t, the other coordinates, H - H(0)) where the section is q[0] = 0."""
    from eplab.engine import Engine

    X = np.array(X0, dtype=float).reshape(-1, system.dimension)
    check_run(method, t_end, dt, h_max)
    if probe.observable not in ("energy", "none"):
        raise EplabError(f"observable {probe.observable!r} is the elastic pendulum's own, which {method.name} "
                         "(run on the system of its Hamiltonian) does not watch: energy or none")  # fmt: skip
    if isinstance(method, Scipy):
        raise EplabError(f"{method.name} is scipy's; on a system, take rk78 or dop853's eplab twin")
    engine = Engine(system, method)
    capacity = crossing_capacity_of(system, t_end, dt) if probe.section else 0
    clock_of = time.thread_time if len(X) == 1 else time.process_time
    engine.integrate(X, min(t_end, 2 * (dt or 1e-3)), dt=dt, crossings=int(probe.section))  # compiled outside the clock
    cpu0, wall0 = clock_of(), time.perf_counter()
    rows = (int(np.ceil(min(probe.tail, t_end) / dt)) + 2 if dt else ADAPTIVE_TAIL_ROWS) if probe.tail > 0 else 0
    run = engine.integrate(X, t_end, dt=dt, rtol=rtol, atol=atol, h0=h0, h_max=h_max, times=probe.samples,
                           crossings=capacity, bins=probe.bins, watch=probe.observable == "energy",
                           tail=(t_end - probe.tail, rows), progress=progress, stop=stop)  # fmt: skip
    n = len(X)
    cpu, wall = (clock_of() - cpu0) / n, (time.perf_counter() - wall0) / n
    d = system.degrees
    others = [k for k in range(system.dimension) if k not in (0, d)]
    out = []
    for i in range(n):
        record = run.orbit[i]
        rows = run.crossings[i][: record["crossings"]]
        crossings = np.column_stack([rows["t"], rows["state"][:, others], engine.energy(rows["state"]) - record["h0"]]
                                    ) if len(rows) else np.empty((0, len(others) + 2))  # fmt: skip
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


def crossing_capacity_of(system, t_end: float, dt: float | None) -> int:
    """Room for a system's crossings of its section: one per unit of time, or per ten steps,
    whichever is more, with margin (a system names no frequency to count by)."""
    return int(1.25 * t_end * max(1.0, 0.1 / (dt or 0.1))) + 64


_WARM: set = set()


def _warm_up(model, method, X, t_end, dt, probe, samples) -> None:
    """Compile, outside the clock, the driver this run will call: a few steps on the same path."""
    blocks = not method.adaptive and not samples.size and probe.tail == 0
    key = (model.structure, method, X.shape[0] > 1, blocks, probe.section)
    if key in _WARM:
        return
    _WARM.add(key)
    short = 2 * dt if not method.adaptive else min(t_end, 1e-3)
    tiny = Probe(probe.observable, bins=1, tail=0.0 if blocks else short,
                 samples=np.array([short]) if samples.size else np.empty(0), section=probe.section)  # fmt: skip
    integrate_ensemble(model, method, X, short, dt=dt, probe=tiny)


def _trajectory(method, probe, samples, t_end, cpu, wall, x, t, steps, step_min, step_max, failed_at,
                env, tail, sampled, counters, crossings) -> Trajectory:  # fmt: skip
    status = STATUS[int(counters["status"])]
    if status == "complete" and t < t_end * (1 - 1e-12):
        status = "interrupted"
    if status == "complete":  # samples at the very end are the final state
        done = counters["samples"]
        at_end = np.abs(samples[done:] - t) <= 1e-9 * max(t, 1.0)
        sampled[done:][at_end] = x
    env = np.where(np.isfinite(env), env, np.nan)
    return Trajectory(
        evaluations=evaluations_per_step(method) * (steps + int(counters["rejected"])),
        method=method.name,
        status=status,
        t=t,
        state=x.copy(),
        steps=steps,
        rejected=int(counters["rejected"]),
        step_min=step_min,
        step_max=step_max,
        cpu_s=cpu,
        wall_s=wall,
        bin_width=t_end / probe.bins,
        envelope=env,
        tail=tail[: counters["tail"]].copy(),
        sample_t=samples,
        sampled=sampled,
        crossings=crossings[: counters["crossings"]].copy(),
        failed_at=failed_at if status in ("nonfinite", "step_underflow") else None,
    )


def step(model: Model, method, x, h: float) -> np.ndarray:
    """One step of size h (negative h steps backwards) from x, with the compiled kernels."""
    kernel = kernels.method_module(model.structure, method)
    s = tuple(float(v) for v in x)
    return np.array(kernel.one_step(flow_rows(method), s, h, model.coefficients, model.frequencies))


def flow_rows(method) -> np.ndarray:
    """A composition's flows as the drivers read them: rows (part, fraction of the step);
    none for a Runge-Kutta method."""
    if not isinstance(method, Composition):
        return np.empty((0, 2))
    unknown = {p for p, _ in method.flows} - set(PARTS)
    if unknown:
        raise EplabError(f"method {method.name}: unknown parts {sorted(unknown)} (the parts are H1, H2, H3)")
    return np.array([(PARTS[p], a) for p, a in method.flows], dtype=float)


def _integrate_scipy(model, method, x0, t_end, rtol, atol, h0, h_max, probe, samples) -> Trajectory:
    """The same Trajectory from scipy's solve_ivp: every step observed, samples from dense output."""
    from scipy.integrate import solve_ivp

    kernel = model.kernels
    c, w = model.coefficients, model.frequencies
    if rtol < SCIPY_RTOL_FLOOR:  # scipy would raise it with a warning of two lines; one here
        log.info("%s: rtol = %g raised to scipy's floor %.3g", method.name, rtol, SCIPY_RTOL_FLOOR)
        rtol = SCIPY_RTOL_FLOOR
    cpu0, wall0 = time.thread_time(), time.perf_counter()
    sol = solve_ivp(lambda t, y: kernel.field_array(y, c), (0.0, t_end), x0, method=method.scipy_name, rtol=rtol,
                    atol=atol, first_step=h0, max_step=h_max, dense_output=samples.size > 0)  # fmt: skip
    cpu, wall = time.thread_time() - cpu0, time.perf_counter() - wall0  # scipy's own work, not the observing
    env = np.full((1, probe.bins, 2), [np.inf, -np.inf])
    tail = np.empty((1, sol.t.size, 6))
    counters = np.zeros(1, dtype=drivers.COUNTERS)
    kernel.observe_rows(sol.t[1:], np.ascontiguousarray(sol.y[:, 1:].T), _probes(probe, model, x0[None, :], t_end), env,
                        tail, counters, c, w)  # fmt: skip
    env = np.where(np.isfinite(env[0]), env[0], np.nan)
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
        envelope=env,
        tail=tail[0, : counters[0]["tail"]].copy(),
        sample_t=samples,
        sampled=sol.sol(samples).T if samples.size else np.empty((0, 4)),
        crossings=np.empty((0, 4)),
        failed_at=None if sol.success else float(sol.t[-1]),
        evaluations=int(sol.nfev),
    )
