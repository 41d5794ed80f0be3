"""Tangent maps of a method's own step, and the chaos indicators computed with them.

The tangent vector v of an orbit advances by the method's tangent map: for a composition
the product of its flows' exact Jacobians (eplab.flows), for a Runge-Kutta method the same
tableau on the variational equations (eplab.kernels). So the indicators measure the
discrete map the method computes, not an approximation of it. After n steps of size h
(t = n h), with L_k = ln |v_k| / |v_0|:

- MEGNO (Cincotta & Simo, Astron. Astrophys. Suppl. 147 (2000) 205), in its discrete form
  Y_n = (2 / n) sum_k k (L_k - L_(k-1)) and its mean <Y>_n = (1 / n) sum_k Y_k: <Y> -> 2 on
  an invariant torus (|v| grows linearly), -> 0 at an elliptic periodic orbit (|v| stays
  bounded), and grows like lambda t / 2 on a chaotic orbit;
- the fast Lyapunov indicator FLI = max_k L_k (Froeschle, Lega & Gonczi, Celest. Mech. Dyn.
  Astron. 67 (1997) 41);
- the largest Lyapunov exponent lambda = L_n / t (v renormalised every step; Benettin et al.,
  Meccanica 15 (1980) 9).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numba
import numpy as np

from eplab import drivers
from eplab.errors import EplabError
from eplab.integration import MAX_STEPS, flow_rows
from eplab.kernels import method_module
from eplab.methods.base import Composition, RungeKutta
from eplab.pendulum import Model

if TYPE_CHECKING:  # a system's layer loads sympy: only when one runs
    from eplab.system import System

DIRECTION = (1.0, 1.0, 1.0, 1.0)  # the default start direction, before it is put on the energy surface
CHUNK = 1 << 20  # orbit-steps per call, about: progress and a stop between calls
MAX_CHUNKS = 1000
ADAPTIVE_STEP = 0.01  # an embedded pair's step, for the size of its chunks
# orbits per block: a multiple of the 16 orbits one vectorised loop iteration takes (a block of
# fewer runs scalar), at most BLOCK, beyond which larger blocks gain nothing (docs/performance.md)
LANES, BLOCK = 16, 256


@dataclass(frozen=True)
class Indicators:
    """Per orbit, at the time t it reached: the indicators and where the orbit is."""

    t: np.ndarray  # (n,)
    steps: np.ndarray  # (n,) steps made (accepted, for an embedded pair)
    megno: np.ndarray  # <Y>
    y: np.ndarray  # Y at the last step
    fli: np.ndarray
    lyapunov: np.ndarray  # L / t
    log_growth: np.ndarray  # L
    states: np.ndarray  # (n, 4)
    tangents: np.ndarray  # (n, 4), unit length
    finite: np.ndarray  # (n,) whether the orbit and its tangent stayed finite


def tangent_directions(model: Model | System, X: np.ndarray, direction=DIRECTION) -> np.ndarray:
    """Unit tangent vectors at the states X along `direction` with its component along grad H
    taken out: a vector off the energy surface meets the shear between neighbouring energy
    levels, and |v| grows linearly even at an elliptic periodic orbit."""
    d = np.broadcast_to(np.asarray(direction, dtype=float), X.shape).copy()
    gradient = _gradient(model, X)
    d -= (np.sum(d * gradient, axis=1) / np.sum(gradient * gradient, axis=1))[:, None] * gradient
    norm = np.linalg.norm(d, axis=1)
    if not np.all(norm > 0):
        raise EplabError(f"tangent direction {tuple(direction)} has no component on the energy surface")
    return d / norm[:, None]


def _gradient(model: Model | System, X: np.ndarray) -> np.ndarray:
    """grad H at each row of X, from Hamilton's equations: f = (H_p, -H_q)."""
    if not isinstance(model, Model):  # a system of eplab.model
        from eplab import engine

        f, d = engine.field(model, X), model.degrees
        return np.column_stack([-f[:, d:], f[:, :d]])
    kernel = model.kernels
    f = np.array([kernel.field_array(x, model.coefficients) for x in X]).reshape(-1, 4)
    return np.column_stack([-f[:, 2], -f[:, 3], f[:, 0], f[:, 1]])


def steps_of(t_end: float, dt: float) -> int:
    steps = round(t_end / dt)
    if steps < 1 or abs(steps * dt - t_end) > 1e-9 * t_end or steps > MAX_STEPS:
        raise EplabError(f"t_end = {t_end:g} is not a whole number of steps of dt = {dt:g} (1 to 2^53 of them)")
    return steps


class TangentRun:
    """Orbits and their tangent vectors, advanced together by a method: a composition or a
    tableau at the fixed step dt, an embedded pair under error control (rtol, atol: the
    state's error sets the step; the tangent vector takes the same steps). Each call of
    advance continues them (never restarted)."""

    def __init__(self, model: Model, method, X0, dt: float | None = None, V0=None, *, rtol: float = 1e-12,
                 atol: float = 1e-12, h0: float = 0.01):  # fmt: skip
        if not isinstance(method, (Composition, RungeKutta)):
            raise EplabError(f"{method.name} has no tangent map: only compositions and Runge-Kutta tableaus have one")
        if not method.adaptive and not (dt is not None and dt > 0):
            raise EplabError(f"dt = {dt} must be positive")
        self.model, self.method, self.dt = model, method, dt
        self.X = np.array(X0, dtype=float).reshape(-1, 4)
        self.V = tangent_directions(model, self.X) if V0 is None else np.array(V0, dtype=float).reshape(-1, 4)
        self.V /= np.linalg.norm(self.V, axis=1)[:, None]  # L is measured from |v_0|
        n = len(self.X)
        self.growth = np.zeros(n, dtype=drivers.GROWTH)
        self.kernel = method_module(model.structure, method)
        self.flows = flow_rows(method)
        self.done = np.zeros(n, dtype=np.int64)  # fixed steps
        self.clocks = np.zeros(n, dtype=drivers.CLOCK)  # an embedded pair's time and step
        self.clocks["h"], self.clocks["h_min"], self.clocks["failed_at"] = h0, np.inf, np.nan
        self.counters = np.zeros(n, dtype=drivers.COUNTERS)
        self.control = drivers.Control(rtol=float(rtol), atol=float(atol), h_min=0.0, h_max=np.inf, safety=0.9,
                                       factor_min=0.2, factor_max=5.0, exponent=1.0 / (method.order + 1))  # fmt: skip

    @property
    def t(self) -> np.ndarray:
        return self.clocks["t"].copy() if self.method.adaptive else self.done * self.dt

    def advance(self, t_end: float, progress: Callable[[float], None] | None = None,
                stop: threading.Event | None = None) -> None:  # fmt: skip
        """Every orbit on to time t_end, in chunks (a progress call and a stop check between)."""
        t0 = float(self.t.min(initial=0.0))
        if not t_end > t0:
            raise EplabError(f"t_end = {t_end:g} must lie beyond the time the orbits reached, {t0:g}")
        n_end = None if self.method.adaptive else steps_of(t_end, self.dt)
        c, w = self.model.coefficients, self.model.frequencies
        work = len(self.X) * (t_end - t0) / (self.dt or ADAPTIVE_STEP)  # orbit-steps, about
        chunks = int(np.clip(np.ceil(work / CHUNK), 1, MAX_CHUNKS))
        control = self.control._replace(h_min=1e-12 * t_end)
        # the parallel build even for one orbit: the serial build of this loop runs far slower
        # (docs/performance.md)
        for k in range(1, chunks + 1):
            if stop and stop.is_set():
                break
            t_stop = t_end if k == chunks else t0 + (t_end - t0) * k / chunks
            if self.method.adaptive:
                self.kernel.run_adaptive_tangents_parallel(self.X, self.V, self.clocks, t_stop, t_end, control, c,
                                                           self.growth, self.counters)  # fmt: skip
            else:
                n1 = n_end if k == chunks else round(t_stop / self.dt)
                self.kernel.run_tangents_parallel(self.flows, self.X, self.V, self.done, n1, self.dt, c, w,
                                                  self.growth, block_size(len(self.X)))  # fmt: skip
            if progress:
                progress((float(self.t.min()) - t0) / (t_end - t0))

    def indicators(self) -> Indicators:
        steps = self.counters["accepted"] if self.method.adaptive else self.done
        return read_off(self.t, steps, self.X, self.V, self.growth, self.counters["status"])


def read_off(t, steps, X, V, growth, status) -> Indicators:
    """The indicators from the tangent vectors' growth records at the times t the orbits reached;
    NaN where an orbit or its vector left finite values or the orbit stopped."""
    g = growth
    finite = (np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(V), axis=1) & np.isfinite(g["megno_sum"])
              & (status == drivers.RUNNING))  # fmt: skip
    at = np.where(t > 0, t, np.nan)
    nan = lambda a: np.where(finite, a, np.nan)
    return Indicators(t=t, steps=steps.copy(), megno=nan(g["megno_sum"] / at), y=nan(2.0 * g["weighted"] / at),
                      fli=nan(g["fli"]), lyapunov=nan(g["log_growth"] / at), log_growth=nan(g["log_growth"]),
                      states=X.copy(), tangents=V.copy(), finite=finite)  # fmt: skip


def block_size(n: int) -> int:
    """Orbits per block for n orbits on the cores numba uses now."""
    return min(BLOCK, LANES * -(-n // (LANES * numba.get_num_threads())))


def indicators(model: Model, method, X0, t_end: float, dt: float | None = None, *, direction=DIRECTION,
               rtol: float = 1e-12, atol: float = 1e-12, progress: Callable[[float], None] | None = None,
               stop: threading.Event | None = None) -> Indicators:  # fmt: skip
    """MEGNO, FLI and the largest Lyapunov exponent of every orbit (row of X0) to t_end: at the
    fixed step dt, or for an embedded pair under error control (rtol, atol)."""
    if not method.adaptive:
        steps_of(t_end, dt)
    if isinstance(model, Model) and not isinstance(method, (Composition, RungeKutta)):
        model = model.system  # a method of a kind the pendulum's kernels do not take: on its system twin
    if not isinstance(model, Model):
        return _system_indicators(model, method, X0, t_end, dt, direction, rtol, atol, progress, stop)
    X0 = np.array(X0, dtype=float).reshape(-1, 4)
    run = TangentRun(model, method, X0, dt, tangent_directions(model, X0, direction), rtol=rtol, atol=atol)
    run.advance(t_end, progress, stop)
    return run.indicators()


def _system_indicators(system: System, method, X0, t_end, dt, direction, rtol, atol, progress, stop) -> Indicators:
    """indicators() on a system of eplab.model, by its engine."""
    from eplab import engine

    X0 = np.array(X0, dtype=float).reshape(-1, system.dimension)
    V0 = tangent_directions(system, X0, direction)
    buf, tangents, t = engine.Engine(system, method).tangents(X0, V0, t_end, dt=dt, rtol=rtol, atol=atol,
                                                              progress=progress, stop=stop)  # fmt: skip
    return read_off(t, buf.orbit["accepted"], buf.X, tangents.V, tangents.growth, buf.orbit["status"])


def tangent_map(model: Model, method, x, dt: float, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The state after `steps` fixed steps of dt from x and the Jacobian of that map, d x_n / d x_0:
    four tangent vectors, the unit vectors, advanced on four copies of the orbit. An embedded
    pair steps with its weights b at the fixed dt, as eplab.integration.step does."""
    if method.adaptive:
        method = replace(method, b_hat=None)
    x = np.asarray(x, dtype=float)
    run = TangentRun(model, method, np.tile(x, (4, 1)), dt, np.eye(4))
    run.advance(steps * dt)
    g = run.growth["log_growth"]
    return run.X[0].copy(), (run.V * np.exp(g)[:, None]).T


@dataclass(frozen=True)
class Layer:
    """<Y> on a segment of Sigma across a saddle, and the chaotic layer about the saddle on it."""

    s: np.ndarray  # signed distances from the saddle, outward positive, sorted
    xy: np.ndarray  # (samples, 2)
    megno: np.ndarray  # NaN off the level
    threshold: float
    t_end: float

    @property
    def chaotic(self) -> np.ndarray:
        return self.megno > self.threshold

    @property
    def extent(self) -> tuple[float, float]:
        """How far inward and outward the chaotic points reach from the saddle without a regular
        one between: the farthest of the unbroken run of chaotic samples on each side."""
        reach = []
        for side in (self.s < 0, self.s > 0):
            d = np.abs(self.s[side])
            order = np.argsort(d)
            run = np.cumprod(self.chaotic[side][order]).astype(bool)
            reach.append(float(d[order][run].max()) if run.any() else 0.0)
        return reach[0], reach[1]

    @property
    def width(self) -> float:
        return sum(self.extent)


def layer_across(P, centre, half_length: float, t_end: float, threshold: float, samples: int = 64,
                 closest: float = 1e-4) -> Layer:  # fmt: skip
    """<Y> along the radial segment of Sigma through `centre` (a saddle of a chain), out to
    half_length on each side, with the section map P's method, step and level. The samples are
    spaced geometrically from closest * half_length to half_length on either side (`samples`
    per side, a factor 1.16 apart): a layer's reach is resolved to 16%, from 1e-4 of the segment up.
    The saddle itself is no sample: its <Y> grows like lambda t / 2 however thin its layer."""
    centre = np.asarray(centre, dtype=float)
    out = half_length * np.geomspace(closest, 1.0, samples)
    s = np.concatenate([-out[::-1], out])
    xy = centre + s[:, None] * centre / np.hypot(*centre)
    X = P.lift(xy)
    inside = np.all(np.isfinite(X), axis=1)
    megno = np.full(len(s), np.nan)
    if inside.any():
        megno[inside] = indicators(P.model, P.method, X[inside], t_end, P.dt).megno
    return Layer(s, xy, megno, threshold, t_end)
