"""The chain's symmetric periodic orbits followed as the energy grows, and their bifurcations.

Natural-parameter continuation in u = ln E0 at fixed eps, with step control: the step grows
after an easy correction and halves after a failed one, and a step that would move the trace
of DP^q by more than MAX_TRACE_STEP is halved, so no stability change is stepped over unseen.
A branch of the chain's symmetric orbits is a graph over E0 except at a fold, where an
elliptic and a hyperbolic orbit meet and vanish: there the step shrinks to MIN_STEP and both
branches end with traces near 2, which is how a saddle-node shows. Pseudo-arclength
continuation would turn the fold onto the other branch; here every branch of the chain is
followed from the start anyway.

Only eps^2 E0 enters the scaled dynamics, H_eps(s Y) = s^2 H_(eps s)(Y) with time unscaled: the
orbit at (eps, s^2 E0) is s times the one at (eps s, E0), with the same period and multipliers.
A branch in E0 at fixed eps is therefore the branch in eps at fixed E0, and its end at the
level's reach (the spring's amplitude eps sqrt(2 E0) / w_z = 1) is where eps s would reach it.

Each point of a branch: the orbit by Newton on the shooting condition (eplab.analysis.
symmetric_orbits), its q points on Sigma, DP^q there by central differences, whose
eigenvalues are the orbit's nontrivial Floquet multipliers. Where tr DP^q crosses 2 or -2
between two points the crossing is located by bisection in u to BISECTION_TOLERANCE.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eplab.analysis.periodic_orbits import jacobian
from eplab.analysis.section_map import SectionMap
from eplab.analysis.symmetric_orbits import TOLERANCE, on_fixed_set, returns, sampled, shoot
from eplab.errors import EplabError
from eplab.pendulum import Model, Resonance

FIRST_STEP = 0.02  # in ln E0
MAX_STEP = 0.1
MIN_STEP = 1e-5
GROWTH = 1.5
ACCEPT = 1e3 * TOLERANCE  # |G| of an accepted orbit
MAX_TRACE_STEP = 0.25  # largest change of tr DP^q per step (of tr / 2 where |tr| > 2)
MAX_JUMP = 0.05  # largest correction of the angle on Fix(R) from the secant's prediction, rad
LEVELS = {"tr = 2": 2.0, "period doubling": -2.0}  # the traces at which a branch bifurcates
BISECTION_TOLERANCE = 1e-7  # in ln E0: E0 of a bifurcation to 1e-7 relative
RELOCATE_WINDOW = 0.05  # a crossing is looked for again this far either side (relative E0)
FD_STEP = 1e-6
RESOLVED = 1e-4  # |tr - 2| of DP^(k q) at which k stops doubling
K_MAX = 4096
# P^q closes on the orbit to the error of its returns' partial steps, which grows with the
# orbit's speed (of its radius: 1e-5 for 4:1 at E0 = 990, 1e-4 at 1546, dt = 0.05); it is
# kept with each point. P^j, j < q, does not close: the least period is q
CLOSURE = 1e-2
LEAST = 1e-1


@dataclass(frozen=True)
class OrbitPoint:
    """One orbit of a branch at energy E0, in the model's variables."""

    E0: float
    a: float  # its start's angle on Fix(R)
    half_period: float
    residual: float
    closure: float  # |P^q x - x| / |x| at its first return x
    points: np.ndarray  # (q, 2): its returns to Sigma
    trace: float  # of DP^q
    multipliers: np.ndarray  # eigenvalues of DP^q
    k: int  # the trace is read from DP^(k q) (eplab.analysis.continuation.floquet)
    spring: float  # min over the orbit of r / l0 = 1 + z: the spring's shortest length

    @property
    def kind(self) -> str:
        return "elliptic" if abs(self.trace) < 2.0 else "hyperbolic"

    @property
    def libration(self) -> float:
        """Libration (elliptic) or escape (hyperbolic) rate about the orbit, per unit time:
        arccos(tr / 2) or arccosh(|tr| / 2) over the period."""
        half = abs(self.trace) / 2.0
        angle = np.arccos(np.clip(self.trace / 2.0, -1.0, 1.0)) if half < 1.0 else np.arccosh(half)
        return float(angle / (2.0 * self.half_period))


@dataclass(frozen=True)
class Crossing:
    """tr DP^q through 2 or -2 between two orbits of a branch, located by bisection."""

    kind: str  # "tr = 2" | "period doubling" (tr = -2)
    before: OrbitPoint
    after: OrbitPoint

    @property
    def level(self) -> float:
        return LEVELS[self.kind]

    @property
    def E0(self) -> float:
        return 0.5 * (self.before.E0 + self.after.E0)


@dataclass(frozen=True)
class Branch:
    family: str
    points: list[OrbitPoint]
    crossings: list[Crossing]
    end: str  # why it stops


def floquet(P: SectionMap, x: np.ndarray, q: int) -> tuple[float, np.ndarray, int]:
    """tr DP^q at the periodic point x, its eigenvalues (the orbit's multipliers), and the k of
    DP^(k q) it was read from. Central differences of P^q jitter by about 1e-9 in the trace,
    while near the chain's birth tr - 2 is smaller still (-omega_0^2, omega_0 the libration per
    P^q): k doubles until |tr DP^(k q) - 2| reaches RESOLVED, and tr DP^q = 2 cos(theta / k)
    where tr DP^(k q) = 2 cos theta (2 cosh for a saddle)."""
    k = 1
    while True:
        J = jacobian(P, x, k * q, FD_STEP)[0]
        trace = float(np.trace(J))
        if k == 1 and abs(trace - 2.0) >= RESOLVED:
            return trace, np.linalg.eigvals(J), 1
        if abs(trace - 2.0) >= RESOLVED or 2 * k > K_MAX or not np.isfinite(trace):
            break
        k *= 2
    if trace < 2.0:
        angle = np.arccos(np.clip(trace / 2.0, -1.0, 1.0)) / k
        return float(2.0 * np.cos(angle)), np.exp([1j * angle, -1j * angle]), k
    growth = np.arccosh(trace / 2.0) / k
    return float(2.0 * np.cosh(growth)), np.exp([growth, -growth]), k


def rejected(last: OrbitPoint, nxt: OrbitPoint, a_guess: float) -> str | None:
    """Why a corrected orbit is not the branch's next point: it jumped (to another branch), or
    its trace moved so far that a stability change could hide in the step; None if it is."""
    if abs(nxt.a - a_guess) > MAX_JUMP:
        return f"the corrector jumps {abs(nxt.a - a_guess):.2g} rad along Fix(R)"
    if abs(nxt.trace - last.trace) > MAX_TRACE_STEP * max(1.0, abs(last.trace) / 2):
        return f"the trace moves by {nxt.trace - last.trace:+.3g} in a step"
    return None


@dataclass(frozen=True)
class Continuer:
    """The model of one resonance at one eps, and the fixed-step method of its section maps."""

    model: Model
    method: object
    dt: float

    @property
    def resonance(self) -> Resonance:
        return self.model.resonance

    def orbit(self, family: str, E0: float, a: float, tau: float) -> OrbitPoint | str:
        """The symmetric orbit near (a, tau) at E0, or why there is none of least period q."""
        try:
            P = SectionMap(self.model, self.method, self.dt, E0)
        except EplabError as e:
            return str(e)
        a, tau, residual = shoot(P, family, a, tau)
        if not residual < ACCEPT:
            return "Newton on the shooting condition does not converge"
        q = self.resonance.period
        start = on_fixed_set(P, family, np.array([a]))
        found = returns(P, start[0], q)
        if found is None:
            return "the orbit leaves the level"
        points, closure, nearest = found
        if not closure < CLOSURE:
            return f"P^q closes only to {closure:.2g} of the radius (the method's error at dt = {self.dt:g})"
        if not nearest > LEAST:
            return f"the orbit closes before q = {q} returns"
        trace, multipliers, k = floquet(P, points[0], q)
        Z = sampled(P, start, np.linspace(0.0, 2.0 * tau, 256))[0, :, 0]
        spring = 1.0 + P.model.eps * float(np.nanmin(Z)) / np.sqrt(P.model.frequencies[0])
        return OrbitPoint(E0, a, tau, residual, closure, points, trace, multipliers, k, spring)

    def follow(self, family: str, E0: float, a: float, tau: float, E0_max: float, max_points: int = 400,
               stop=None) -> Branch:  # fmt: skip
        """The branch through the orbit (a, tau) at E0, up to E0_max (or until stop is set)."""
        first = self.orbit(family, E0, a, tau)
        if isinstance(first, str):
            raise EplabError(f"{self.resonance}: the orbit at a = {a:.6g}, E0 = {E0:g}: {first}")
        reach = self.model.energy_reach
        end = f"reached E0 = {E0_max:g}" if E0_max < reach else f"reached the level's reach, E0 = {reach:.7g}"
        E0_max = min(E0_max, reach * (1 - 1e-9))
        points, crossings, step = [first], [], FIRST_STEP
        while points[-1].E0 < E0_max:
            if stop is not None and stop.is_set():
                end = "interrupted"
                break
            if len(points) >= max_points:
                end = f"stopped after {max_points} points"
                break
            last = points[-1]
            E0 = min(float(last.E0 * np.exp(step)), E0_max)
            a_guess, tau_guess = self.predict(points, np.log(E0))
            nxt = self.orbit(family, E0, a_guess, tau_guess)
            failed = nxt if isinstance(nxt, str) else rejected(last, nxt, a_guess)
            if failed:
                step /= 2
                if step < MIN_STEP:
                    end = f"ends at E0 = {last.E0:.7g}: {MIN_STEP:g} further in ln E0, {failed}"
                    break
                continue
            if nxt.spring <= 0.0:
                end = f"leaves the physical domain after E0 = {last.E0:.7g}: the spring passes through the pivot"
                break
            for kind, level in LEVELS.items():
                if (last.trace - level) * (nxt.trace - level) < 0:
                    crossings.append(self.bisect(family, last, nxt, kind))
            points.append(nxt)
            step = min(step * GROWTH, MAX_STEP)
        return Branch(family, points, crossings, end)

    @staticmethod
    def predict(points: list[OrbitPoint], u: float) -> tuple[float, float]:
        """(a, tau) at u = ln E0 by the secant through the branch's last two points."""
        if len(points) < 2:
            return points[-1].a, points[-1].half_period
        p, q = points[-2], points[-1]
        w = (u - np.log(q.E0)) / (np.log(q.E0) - np.log(p.E0))
        return q.a + w * (q.a - p.a), q.half_period + w * (q.half_period - p.half_period)

    def bisect(self, family: str, lo: OrbitPoint, hi: OrbitPoint, kind: str) -> Crossing:
        """The crossing of tr DP^q through its kind's level between two orbits of the branch."""
        level = LEVELS[kind]
        while np.log(hi.E0) - np.log(lo.E0) > BISECTION_TOLERANCE:
            u = 0.5 * (np.log(lo.E0) + np.log(hi.E0))
            mid = self.orbit(family, float(np.exp(u)), *self.predict([lo, hi], u))
            if isinstance(mid, str):
                break
            lo, hi = (mid, hi) if (mid.trace - level) * (lo.trace - level) > 0 else (lo, mid)
        return Crossing(kind, lo, hi)

    def relocate(self, family: str, crossing: Crossing, window: float = RELOCATE_WINDOW) -> Crossing | str:
        """A crossing found with another step, located again with this one (the check at dt/2):
        bisected between this step's orbits `window` below and above it in E0 (relative), or
        why not."""
        ends = []
        for p, factor in ((crossing.before, 1 - window), (crossing.after, 1 + window)):
            o = self.orbit(family, p.E0 * factor, p.a, p.half_period)
            if isinstance(o, str):
                return o
            ends.append(o)
        lo, hi = ends
        if (lo.trace - crossing.level) * (hi.trace - crossing.level) >= 0:
            return f"no crossing within {window:.0%} of E0"
        return self.bisect(family, lo, hi, crossing.kind)
