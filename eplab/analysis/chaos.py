"""Tangent maps of a method's own step, and the chaos indicators computed with them.

The tangent vector v of an orbit advances by the method's tangent map: for a composition
the product of its flows' exact Jacobians, for a Runge-Kutta method the same tableau on the
variational equations (both written by eplab.codegen). So the indicators measure the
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

import numpy as np

from eplab import orbits
from eplab.errors import EplabError
from eplab.integration import MAX_STEPS, system_of

if TYPE_CHECKING:  # a system's layer loads sympy: only when one runs
    from eplab.pendulum import Model
    from eplab.system import System

DIRECTION = (1.0, 1.0, 1.0, 1.0)  # the default start direction, before it is put on the energy surface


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
    states: np.ndarray  # (n, 2 d)
    tangents: np.ndarray  # (n, 2 d), unit length
    finite: np.ndarray  # (n,) whether the orbit and its tangent stayed finite


def tangent_directions(model: Model | System, X: np.ndarray, direction=DIRECTION) -> np.ndarray:
    """Unit tangent vectors at the states X along `direction` with its component along grad H
    taken out: a vector off the energy surface meets the shear between neighbouring energy
    levels, and |v| grows linearly even at an elliptic periodic orbit."""
    d = np.broadcast_to(np.asarray(direction, dtype=float), X.shape).copy()
    gradient = _gradient(system_of(model), X)
    d -= (np.sum(d * gradient, axis=1) / np.sum(gradient * gradient, axis=1))[:, None] * gradient
    norm = np.linalg.norm(d, axis=1)
    if not np.all(norm > 0):
        raise EplabError(f"tangent direction {tuple(direction)} has no component on the energy surface")
    return d / norm[:, None]


def _gradient(system: System, X: np.ndarray) -> np.ndarray:
    """grad H at each row of X, from Hamilton's equations: f = (H_p, -H_q)."""
    from eplab import engine

    f, d = engine.field(system, X), system.degrees
    return np.column_stack([-f[:, d:], f[:, :d]])


def steps_of(t_end: float, dt: float) -> int:
    steps = round(t_end / dt)
    if steps < 1 or abs(steps * dt - t_end) > 1e-9 * t_end or steps > MAX_STEPS:
        raise EplabError(f"t_end = {t_end:g} is not a whole number of steps of dt = {dt:g} (1 to 2^53 of them)")
    return steps


class TangentRun:
    """Orbits and their tangent vectors, advanced together by a method on the engine of the
    model's system: a composition or a tableau at the fixed step dt, an embedded pair under
    error control (rtol, atol: the state's error sets the step; the tangent vector takes the
    same steps). Each call of advance continues them (never restarted)."""

    def __init__(self, model: Model | System, method, X0, dt: float | None = None, V0=None, *, rtol: float = 1e-12,
                 atol: float = 1e-12):  # fmt: skip
        from eplab.engine import Engine

        if not method.adaptive and not (dt is not None and dt > 0):
            raise EplabError(f"dt = {dt} must be positive")
        system = system_of(model)
        self.engine = Engine(system, method)
        self.engine.warm(("tangents",), tolerance=rtol)  # EplabError if it has no tangent map
        self.method, self.dt, self.rtol, self.atol = method, dt, rtol, atol
        X = np.array(X0, dtype=float).reshape(-1, system.dimension)
        V = tangent_directions(system, X) if V0 is None else np.array(V0, dtype=float).reshape(X.shape)
        self._start = X, V / np.linalg.norm(V, axis=1)[:, None]  # L is measured from |v_0|
        self._resume = None
        self.t = np.zeros(len(X))

    def advance(self, t_end: float, progress: Callable[[float], None] | None = None,
                stop: threading.Event | None = None) -> None:  # fmt: skip
        """Every orbit on to time t_end, in chunks (a progress call and a stop check between)."""
        buf, tangents, self.t = self.engine.tangents(*self._start, t_end, dt=self.dt, rtol=self.rtol, atol=self.atol,
                                                     progress=progress, stop=stop, resume=self._resume)  # fmt: skip
        self._resume = buf, tangents

    @property
    def X(self) -> np.ndarray:
        return self._start[0] if self._resume is None else self._resume[0].X

    @property
    def V(self) -> np.ndarray:
        return self._start[1] if self._resume is None else self._resume[1].V

    @property
    def growth(self) -> np.ndarray:
        return self._resume[1].growth

    @property
    def orbit(self) -> np.ndarray:
        """The orbits' ORBIT records (eplab.orbits): status, steps accepted, ..."""
        return self._resume[0].orbit

    def indicators(self) -> Indicators:
        return read_off(self.t, self.orbit["accepted"], self.X, self.V, self.growth, self.orbit["status"])


def read_off(t, steps, X, V, growth, status) -> Indicators:
    """The indicators from the tangent vectors' growth records at the times t the orbits reached;
    NaN where an orbit or its vector left finite values or the orbit stopped."""
    g = growth
    finite = (np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(V), axis=1) & np.isfinite(g["megno_sum"])
              & (status == orbits.RUNNING))  # fmt: skip
    at = np.where(t > 0, t, np.nan)
    nan = lambda a: np.where(finite, a, np.nan)
    return Indicators(t=t, steps=steps.copy(), megno=nan(g["megno_sum"] / at), y=nan(2.0 * g["weighted"] / at),
                      fli=nan(g["fli"]), lyapunov=nan(g["log_growth"] / at), log_growth=nan(g["log_growth"]),
                      states=X.copy(), tangents=V.copy(), finite=finite)  # fmt: skip


def indicators(model: Model | System, method, X0, t_end: float, dt: float | None = None, *, direction=DIRECTION,
               rtol: float = 1e-12, atol: float = 1e-12, progress: Callable[[float], None] | None = None,
               stop: threading.Event | None = None) -> Indicators:  # fmt: skip
    """MEGNO, FLI and the largest Lyapunov exponent of every orbit (row of X0) to t_end: at the
    fixed step dt, or for an embedded pair under error control (rtol, atol)."""
    if not method.adaptive:
        steps_of(t_end, dt)
    system = system_of(model)
    X0 = np.array(X0, dtype=float).reshape(-1, system.dimension)
    run = TangentRun(system, method, X0, dt, tangent_directions(system, X0, direction), rtol=rtol, atol=atol)
    run.advance(t_end, progress, stop)
    return run.indicators()


def tangent_map(model: Model | System, method, x, dt: float, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The state after `steps` fixed steps of dt from x and the Jacobian of that map, d x_n / d x_0:
    the unit vectors as tangent vectors, advanced on copies of the orbit. An embedded pair
    steps with its weights b at the fixed dt, as eplab.integration.step does."""
    if method.adaptive:
        method = replace(method, b_hat=None)
    x = np.asarray(x, dtype=float)
    run = TangentRun(model, method, np.tile(x, (x.size, 1)), dt, np.eye(x.size))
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
