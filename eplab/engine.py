"""The Python side of the compiled core: allocation, chunking, progress and stop.

An Engine runs one method on one system (eplab.system). Every run advances in chunks, each a
call of an entry point of eplab/core/drivers.c, so that progress is reported and a stop request
is honoured between them; what the chunks computed is kept, so a stopped run returns it all.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from concurrent import futures
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from eplab import codegen, kernels, orbits
from eplab.errors import EplabError
from eplab.methods.base import merged
from eplab.methods.processed import Processed
from eplab.orbits import NONFINITE, RUNNING, STEP_UNDERFLOW
from eplab.system import System

FIXED_CHUNK = 1 << 19  # orbit-steps per call: tens of milliseconds
ADAPTIVE_CHUNKS = 100  # the first chunk's share of an adaptive run; one quicker than CHUNK_S doubles the next
CHUNK_S = 0.02
STATUS = {RUNNING: "complete", NONFINITE: "nonfinite", STEP_UNDERFLOW: "step_underflow"}
WATCHES = {"none": orbits.UNWATCHED, "energy": orbits.ENERGY, "mode": orbits.MODE}  # what a run watches every step
PATIENCE = 100_000  # steps without a crossing after which an orbit counts as no longer returning
Progress = Callable[[float], None]
USES = ("orbits", "returns", "tangents")  # what a run calls of a method's library (Engine.warm)
log = logging.getLogger(__name__)


def _available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


_threads = int(os.environ.get("EPLAB_NUM_THREADS") or 0) or _available_cores()


def threads() -> int:
    """The threads a run's blocks of orbits take: one per core ($EPLAB_NUM_THREADS, or set_threads)."""
    return _threads


def set_threads(n: int) -> None:
    global _threads
    _threads = max(1, int(n))


@dataclass
class Ensemble:
    """What a run of orbits left: their states, ORBIT records, samples and crossings."""

    X: np.ndarray  # (n, 2 d): where each orbit is
    orbit: np.ndarray  # ORBIT records
    sample_t: np.ndarray
    sampled: np.ndarray  # (n, len(sample_t), 2 d); NaN where an orbit never got there
    crossings: np.ndarray  # (n, capacity) crossing rows, orbit[i]["crossings"] of them kept
    envelope: np.ndarray  # (n, bins, 2): min and max of the watched value per time bin; NaN where not reached
    tail: np.ndarray  # (n, rows, 2 d + 2): t, state, watched value at every step of the tail, orbit[i]["tail"] of them

    def status(self, i: int, t_end: float) -> str:
        status = STATUS[int(self.orbit[i]["status"])]
        return "interrupted" if status == "complete" and self.t(i) < t_end * (1 - 1e-12) else status

    def t(self, i: int) -> float:
        return float(self.orbit[i]["t"])


def energy(system: System, X, library: kernels.Library | None = None) -> np.ndarray:
    """H at each row of X, compiled (on the system's kernels, or on any library of the system)."""
    X = np.ascontiguousarray(X, dtype=float).reshape(-1, system.dimension)
    library = library or codegen.library(system)
    out = np.empty(len(X))
    library.call("energies", X, len(X), library.coefficients(system.values), out)
    return out


def field(system: System, X) -> np.ndarray:
    """The vector field at each row of X, compiled."""
    X = np.ascontiguousarray(X, dtype=float).reshape(-1, system.dimension)
    library = codegen.library(system)
    out = np.empty_like(X)
    library.call("fields", X, len(X), library.coefficients(system.values), out)
    return out


# each calling thread's pool of helper threads, kept: starting threads on every call cost 2.4 s of
# a 13 s deps-fit task (a thread start took 6-26 ms on a loaded machine)
_helpers = threading.local()


def helpers(count: int) -> ThreadPoolExecutor:
    """The calling thread's pool of at least `count` threads, made once per thread and process
    (a forked child has the pool but not its threads). A pool whose thread has ended is no
    longer referenced, and its threads end with it."""
    pool, size, pid = getattr(_helpers, "pool", (None, 0, None))
    if size < count or pid != os.getpid():
        if pool is not None and pid == os.getpid():
            pool.shutdown()
        pool = ThreadPoolExecutor(count, thread_name_prefix="eplab-core")
        _helpers.pool = (pool, count, os.getpid())
    return pool


def on_cores(entry, n: int) -> None:
    """entry(lo, hi) over blocks of the n orbits, one block per core, on the calling
    thread's helpers (the entry points release the GIL). The calling thread waits, where a
    signal's handler can run; on an exception there (KeyboardInterrupt) it waits for every block
    to end before raising, as every block writes into the buffers."""
    cores = min(n, threads())
    if cores < 2:
        entry(0, n)
        return
    edges = np.linspace(0, n, cores + 1).astype(int)
    pool = helpers(cores)
    running = [pool.submit(entry, int(lo), int(hi)) for lo, hi in itertools.pairwise(edges)]
    try:
        for done in running:
            done.result()
    except BaseException:
        futures.wait(running)
        raise


def omega(system: System, watch: str) -> float:
    """The angular frequency of q[0]'s oscillation in the rotation part of H, for the watch
    "mode"; 0 for any other watch."""
    return system.mode[0] if watch == "mode" else 0.0


def buffers(system: System, X0, sample_t=(), crossings: int = 0, h0: float = 0.01, t_end: float = 1.0,
            bins: int = 1, tail: tuple[float, int] = (np.inf, 0), watch: str = "none",
            library: kernels.Library | None = None) -> orbits.Buffers:  # fmt: skip
    """A run's Buffers for the orbits X0: their states and ORBIT records (the watch's start
    values among them, H by `library`), `sample_t` and room for their samples, `crossings`
    crossing rows an orbit, the envelope's `bins` and a tail of tail = (from, rows)."""
    X = np.array(X0, dtype=float).reshape(-1, system.dimension)
    n = X.shape[0]
    record = np.zeros(n, dtype=orbits.ORBIT)
    record["h"], record["h_min"], record["failed_at"] = h0, np.inf, np.nan
    record["h0"], record["bin_width"], record["tail_from"] = energy(system, X, library), t_end / bins, tail[0]
    if watch == "mode":
        record["mode_cos"], record["mode_sin"] = X[:, 0], system.mode[1] * X[:, system.degrees]
    sample_t = np.asarray(sample_t, dtype=float)
    sampled = np.full((n, sample_t.size, system.dimension), np.nan)
    rows = np.zeros((n, crossings), dtype=orbits.crossing_row(system.dimension))
    envelope = np.full((n, bins, 2), [np.inf, -np.inf])
    return orbits.Buffers(X, record, sample_t, sampled, rows, envelope, np.empty((n, tail[1], system.dimension + 2)))


def watched(system: System, x0, t, X, t_end: float, *, bins: int, tail: tuple[float, int], watch: str) -> Ensemble:
    """The watch of one orbit computed elsewhere (scipy's): its states X at the times t after the
    start x0 folded into `bins` envelope bins and a tail of tail = (from, rows) by the compiled
    watch, as a run of the engine folds its own steps."""
    library = codegen.library(system)
    buf = buffers(system, x0, t_end=t_end, bins=bins, tail=tail, watch=watch, library=library)
    none = np.zeros(0, dtype=orbits.table_row(system.degrees))
    run = orbits.Run(library.coefficients(system.values), np.zeros(0, dtype=orbits.FLOW), none, none,
                     watch=WATCHES[watch], omega=omega(system, watch))  # fmt: skip
    X = np.ascontiguousarray(X, dtype=float).reshape(-1, system.dimension)
    library.call("watched_rows", np.ascontiguousarray(t, dtype=float), X, len(X), run, buf)
    return Engine._ensemble(buf)


class Engine:
    """One method on one system: its compiled library, the coefficients and the flow rows."""

    def __init__(self, system: System, method):
        self.system, self.method = system, method
        codegen.kind_of(method)  # a method of no kind that writes C is refused here
        self.kernels = codegen.library(system)  # the system's own: energies
        self._c: dict[str, np.ndarray] = {}  # coefficients by unit (coefficients)
        self.flows = method_flows(system, method)
        # a processed method's P^-1, which every state read passes through; no flows for any other
        self.post = (flow_rows(system, method, method.output) if isinstance(method, Processed)
                     else np.zeros(0, dtype=orbits.FLOW))  # fmt: skip

    def energy(self, X) -> np.ndarray:
        return energy(self.system, X, self.kernels)

    def library(self, use: str, tolerance: float = 1e-12) -> kernels.Library:
        """The method's library of one use (eplab.codegen.USES): a self-stepping method's at the
        series order of `tolerance`."""
        return codegen.library(self.system, self._at(tolerance), use)

    def coefficients(self, library: kernels.Library) -> np.ndarray:
        """c of a library of the method: the parameters' values and the constants its unit
        derives from them (every unit's kernels come first, so the kernels' c is a prefix);
        computed once per unit."""
        if library.stem not in self._c:
            self._c[library.stem] = library.coefficients(self.system.values)
        return self._c[library.stem]

    def _at(self, tolerance: float):
        """The method as it compiles: a self-stepping one at the series order of this tolerance
        (its kernels are written out for that order, as heyoka's are)."""
        if not self.self_stepping:
            return self.method
        return dataclasses.replace(self.method, series_order=self.order(tolerance))

    @property
    def self_stepping(self) -> bool:
        """Whether the method picks its own steps (Taylor's): run by run_taylor, not run_adaptive."""
        return self.method.self_stepping

    def order(self, tolerance: float) -> int:
        """A self-stepping method's order at this tolerance."""
        from eplab.methods.taylor import order_for

        return min(order_for(tolerance), self.method.max_order)

    def step(self, x, h: float) -> np.ndarray:
        """One step of size h (negative h steps backwards) from the state x."""
        s = np.array(x, dtype=float).reshape(self.system.dimension)
        library = self.library("orbits")
        table = self._table(self.flows, h, library)
        library.call("step", s, float(h), table, len(table), self.coefficients(library))
        return s

    def _entry(self, use: str, n: int = 1, samples: bool = False, tolerance: float = 1e-12):
        """The library and entry point that `use` (one of USES) calls for n orbits, with samples
        or without (entry_point), and a self-stepping method's series order at `tolerance`
        (else 0)."""
        entry = entry_point(self.method, use, n, samples)
        library = self.library(codegen.ENTRIES[entry][1], tolerance) if entry else None
        if library is None or not library.has(entry):
            raise EplabError(f"{self.method.name} has no {use} on {self.system.name}")
        return library, entry, self.order(tolerance) if self.self_stepping else 0

    def warm(self, uses=("orbits",), n: int = 1, samples: bool = False, tolerance: float = 1e-12) -> None:
        """Compile, or load from the kernel cache, the library that these uses (of USES) call for
        n orbits, with samples or without, at `tolerance` (see _entry)."""
        for use in uses:
            self._entry(use, n, samples, tolerance)

    def _table(self, flows, h: float, library: kernels.Library) -> np.ndarray:
        """The flow table of these flows at step h, by any library of the method."""
        table = np.zeros(len(flows), dtype=orbits.table_row(self.system.degrees))
        if len(flows):
            library.call("flow_table", table, np.ascontiguousarray(flows), len(flows), float(h), self.coefficients(library))
        return table

    def _fixed(self, h: float, watch: str, library: kernels.Library) -> orbits.Run:
        return orbits.Run(self.coefficients(library), self.flows, self._table(self.flows, h, library),
                          self._table(self.post, h, library),
                          h=float(h), watch=WATCHES[watch], omega=omega(self.system, watch))  # fmt: skip

    def _processed(self, X, h: float, inverse: bool) -> None:
        """A processed method's states, in place: into the kernel's variables by P, or back by P^-1."""
        if isinstance(self.method, Processed):
            flows = self.post if inverse else flow_rows(self.system, self.method, self.method.processor)
            library = self.library("orbits")
            table = self._table(flows, h, library)
            library.call("flowed", X, len(X), table, len(table), float(h), self.coefficients(library))

    def _adaptive(self, t_end: float, rtol: float, atol: float, watch: str, library: kernels.Library,
                  h_max: float = np.inf, order: int = 0) -> orbits.Run:  # fmt: skip
        control = {"rtol": float(rtol), "atol": float(atol), "h_min": 1e-12 * t_end, "h_max": float(h_max),
                   "safety": 0.9, "factor_min": 0.2, "factor_max": 5.0, "exponent": 1.0 / (self.method.order + 1)}
        table = np.zeros(0, dtype=orbits.table_row(self.system.degrees))
        return orbits.Run(self.coefficients(library), self.flows, table, table, control=control, watch=WATCHES[watch],
                          omega=omega(self.system, watch), order=order)  # fmt: skip

    def integrate(self, X0, t_end: float, *, dt: float | None = None, rtol: float = 1e-12, atol: float = 1e-12,
                  h0: float = 0.01, h_max: float = np.inf, times=(), crossings: int = 0, bins: int = 1,
                  watch: str = "energy", tail: tuple[float, int] = (np.inf, 0), progress: Progress | None = None,
                  stop: threading.Event | None = None) -> Ensemble:  # fmt: skip
        """Every row of X0 from t = 0 to t_end: at the fixed step dt, or an embedded pair under
        rtol and atol (first step h0, at most h_max); the states at `times` (sorted, within
        [0, t_end]); with room for `crossings` crossings of the section per orbit. At every
        step the watched value (`watch`: "energy", H - H(0); "mode", q[0] against its linear
        oscillation, the error on a normal mode; or "none") is folded into `bins` min/max bins
        over [0, t_end], and with tail = (from, rows) every step's row from that time on is
        kept, up to that many rows."""
        if watch not in WATCHES:
            raise EplabError(f"watch = {watch!r} must be one of {', '.join(WATCHES)}")
        if crossings and isinstance(self.method, Processed):
            raise EplabError(f"{self.method.name} is a processed method: it finds no section crossings (take its "
                             "kernel's peers, such as aba864 or yoshida8)")  # fmt: skip
        n = np.asarray(X0).size // self.system.dimension
        library, entry, order = self._entry("orbits", n, len(times) > 0, rtol)
        buf = buffers(self.system, X0, times, crossings, h0, t_end, bins, tail, watch, self.kernels)
        report = progress or (lambda fraction: None)
        running = lambda: bool(np.any(buf.orbit["status"] == RUNNING))
        if self.method.adaptive:
            run = self._adaptive(t_end, rtol, atol, watch, library, h_max, order)
            t_stop, span = 0.0, t_end / ADAPTIVE_CHUNKS
            while t_stop < t_end and running() and not (stop and stop.is_set()):
                t_stop = min(t_end, t_stop + span)
                chunk0 = time.perf_counter()
                on_cores(library.bind(entry, t_stop, t_end, run, buf), len(buf.X))
                report(float(buf.orbit["t"].min()) / t_end)
                if time.perf_counter() - chunk0 < CHUNK_S:  # each call returns to Python, which may wait
                    span *= 2  # for the GIL (rerun importing on a thread): short chunks grow
        else:
            n_end = round(t_end / dt)
            run = self._fixed(dt, watch, library)
            self._processed(buf.X, dt, inverse=False)
            n1 = 0
            while n1 < n_end and running() and not (stop and stop.is_set()):
                n1 = min(n_end, n1 + max(1, FIXED_CHUNK // len(buf.X)))
                on_cores(library.bind(entry, n1, run, buf), len(buf.X))
                report(n1 / n_end)
            buf.orbit["t"] = buf.orbit["accepted"] * dt
            self._processed(buf.X, dt, inverse=True)
            at_end = buf.orbit["status"] == RUNNING
            last = np.abs(buf.sample_t - n_end * dt) <= 1e-9 * max(t_end, 1.0)
            buf.sampled[np.ix_(at_end, last)] = buf.X[at_end][:, None, :]  # a sample at t_end is the final state
        return self._ensemble(buf)

    @staticmethod
    def _ensemble(buf: orbits.Buffers) -> Ensemble:
        envelope = np.where(np.isfinite(buf.envelope), buf.envelope, np.nan)
        return Ensemble(buf.X, buf.orbit, buf.sample_t, buf.sampled, buf.crossings, envelope, buf.tail)

    def returns(self, X, n_returns: int, dt: float, stride: int = 1, patience: int = PATIENCE) -> Ensemble:
        """Fixed steps of dt from the states X until each has crossed the section n_returns
        times (orbit["returns"]), every stride-th crossing kept, or it stops returning
        (`patience` steps without a crossing) or leaves finite values."""
        if isinstance(self.method, Processed):
            raise EplabError(f"{self.method.name} is a processed method: it finds no section crossings")
        buf = buffers(self.system, X, crossings=n_returns // stride, library=self.kernels)
        library, entry, _ = self._entry("returns", len(buf.X))
        run = self._fixed(dt, "none", library)
        on_cores(library.bind(entry, n_returns, stride, patience, run, buf), len(buf.X))
        return self._ensemble(buf)

    def tangents(self, X, V, t_end: float, *, dt: float | None = None, rtol: float = 1e-12, atol: float = 1e-12,
                 progress: Progress | None = None, stop: threading.Event | None = None, resume=None):  # fmt: skip
        """Orbits and their unit tangent vectors V to t_end: the growth records (GROWTH) of
        the vectors, renormalised every step, with the ORBIT records and the final states.
        resume: the (buffers, tangents) of an earlier call, continued from where they are (X and
        V are then not read). Returns the buffers, the tangents and the times reached."""
        library, entry, order = self._entry("tangents", tolerance=rtol)
        if resume is None:
            buf = buffers(self.system, X, library=self.kernels)
            tangents = orbits.Tangents(np.array(V, dtype=float).reshape(buf.X.shape), np.zeros(len(buf.X), orbits.GROWTH))
        else:
            buf, tangents = resume
        reached = lambda: buf.orbit["t"].copy() if self.method.adaptive else buf.orbit["accepted"] * dt
        t0 = float(reached().min(initial=0.0))
        if not t_end > t0:
            raise EplabError(f"t_end = {t_end:g} must lie beyond the time the orbits reached, {t0:g}")
        n_end = None if self.method.adaptive else check_fixed(t_end, dt)
        report = progress or (lambda fraction: None)
        chunks = int(np.clip(math.ceil(len(buf.X) * (t_end - t0) / (dt or 0.01) / FIXED_CHUNK), 1, 1000))
        run = (self._adaptive(t_end, rtol, atol, "none", library, order=order) if self.method.adaptive
               else self._fixed(dt, "none", library))  # fmt: skip
        for k in range(1, chunks + 1):
            if stop and stop.is_set():
                break
            t_stop = t_end if k == chunks else t0 + (t_end - t0) * k / chunks
            clock = (t_stop, t_end) if self.method.adaptive else (n_end if k == chunks else round(t_stop / dt),)
            on_cores(library.bind(entry, *clock, run, buf, tangents), len(buf.X))
            report((float(reached().min()) - t0) / (t_end - t0))
        if not self.method.adaptive:
            buf.orbit["t"] = buf.orbit["accepted"] * dt
        return buf, tangents, reached()


def entry_point(method, use: str, n: int = 1, samples: bool = False) -> str | None:
    """The entry point of drivers.c that `use` (one of USES) calls for n orbits of the method,
    with samples or without, on this run's cores: the method's kind says (its `entry`)."""
    return method.entry(use, n, samples, threads())


def flow_rows(system: System, method, flows=None):
    """A composition's flows (or the method's other `flows`) on this system's parts, as FLOW
    rows; a part the system does not have (H2 of a system with one perturbation part) is no
    flow, and its neighbours join."""
    flows = method.flows if flows is None else flows
    unknown = {p for p, _ in flows} - set(codegen.METHOD_PARTS)
    if unknown:
        raise EplabError(f"method {method.name}: unknown parts {sorted(unknown)} (the parts are H1, H2, H3)")
    codes = codegen.parts(system, method)
    rows = merged((p, a) for p, a in flows if p in codes)
    out = np.zeros(len(rows), dtype=orbits.FLOW)
    out["part"] = [codes[p] for p, _ in rows]
    out["fraction"] = [a for _, a in rows]
    return out


def method_flows(system: System, method):
    """The FLOW rows a method's flow table is filled from (its `table_flows`, one segment after
    another): a composition's, a processed method's kernel, an extrapolation's substeps; none
    for the rest."""
    segments = [flow_rows(system, method, segment) for segment in method.table_flows]
    return np.concatenate(segments) if segments else np.zeros(0, dtype=orbits.FLOW)


def check_fixed(t_end: float, dt: float) -> int:
    """The number of steps of dt in t_end, which must be whole."""
    n = round(t_end / dt)
    if n < 1 or abs(n * dt - t_end) > 1e-9 * t_end or n > 1 << 53:
        raise EplabError(f"t_end = {t_end:g} is not a whole number of steps of dt = {dt:g} (1 to 2^53 of them)")
    return n


@dataclass(frozen=True)
class Warm:
    """What a run will call of one method, to compile before it starts (compile_ahead):
    Engine.warm's uses, orbits, samples and tolerance."""

    system: System
    method: object
    uses: tuple[str, ...] = ("orbits",)
    n: int = 1
    samples: bool = False
    tolerance: float = 1e-12

    def __call__(self) -> str:
        Engine(self.system, self.method).warm(self.uses, self.n, self.samples, self.tolerance)
        return f"{self.method.name} {', '.join(self.uses)} for {self.system.name}"


def compile_ahead(warms: list[Warm]) -> None:
    """Compile, or load from the kernel cache, what each Warm says a run will call, before the
    run starts: the methods whose libraries the cache lacks are said in the log ("first run on
    this machine", with the compiler), and compiled at once on threads, one per core (each
    compile is a process of the C compiler)."""
    fresh = [w for w in warms if not _is_cached(w)]
    if fresh:
        names: dict = {}
        for w in fresh:
            names.setdefault(w.system.name, []).append(w.method.name)
        said = "; ".join(f"{', '.join(dict.fromkeys(methods))} for {system}" for system, methods in names.items())
        log.info("compiling %s with %s: first run on this machine", said, kernels.compiler().name)
        with ThreadPoolExecutor(max(1, min(_available_cores(), len(fresh)))) as pool:
            list(pool.map(Warm.__call__, fresh))
    for w in warms:
        w()


def _is_cached(w: Warm) -> bool:
    """Whether every library the Warm loads is in the cache (a Taylor series' at its order)."""
    method = w.method
    if method.self_stepping:
        from eplab.methods.taylor import order_for

        method = dataclasses.replace(method, series_order=min(order_for(w.tolerance), method.max_order))
    stem = codegen.stem(w.system, method)
    entries = [entry_point(w.method, use, w.n, w.samples) for use in w.uses]
    uses = {codegen.ENTRIES[e][1] for e in entries if e}
    return kernels.is_cached(codegen.stem(w.system), None) and all(kernels.is_cached(stem, use) for use in uses)
