"""Periodic points of the section map near an m:n resonance: the twist, Newton, classification.

The chain of an m:n resonance is fixed by P^q (q = m, P turns by -n/m). Near it P^q is close
to the identity: it turns a point by the detuning (the twist, linear in r across the chain)
and moves it radially by the small resonant term. Periodic points are searched as fixed points
of M = P^(k q), with k chosen so that the libration angle k omega_0 per M is about 0.1: then
the resonant signal is large against the partial-step jitter of a single return, and DM - I is
well conditioned at the elliptic points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eplab.analysis.section_map import SectionMap
from eplab.errors import EplabError
from eplab.model import Resonance

TARGET_LIBRATION = 0.1  # k omega_0: libration angle per evaluation of M
K_GROWTH = 32  # largest factor by which one bootstrap pass multiplies k
NEWTON_TOL = 1e-5  # Newton stops at a step this small, in island widths
STALL_TOL = 1e-3  # a Newton iterate whose residual no step decreases is accepted below this, in widths
BACKTRACK = 6  # halvings of a Newton step that does not decrease the residual
SECTOR_ANGLES = 24  # angles across 1.2 island sectors in the search for periodic points


def polar(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xy = np.asarray(xy)
    return np.hypot(xy[..., 0], xy[..., 1]), np.arctan2(xy[..., 1], xy[..., 0])


def cartesian(r, theta) -> np.ndarray:
    return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)


def wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def birkhoff_weights(n: int) -> np.ndarray:
    """Weights exp(-1/(s(1-s))) of the weighted Birkhoff average: on a quasi-periodic orbit the
    average rotation converges faster than any power of n (Das, Saiki, Sander & Yorke 2017)."""
    s = (np.arange(n) + 0.5) / n
    w = np.exp(-1.0 / (s * (1.0 - s)))
    return w / w.sum()


def detuning(P: SectionMap, resonance: Resonance, radii: np.ndarray, returns: int) -> np.ndarray:
    """Rotation number minus its resonant value -n/m, in turns per return, along the ray P_phi = 0."""
    states = P.lift(np.column_stack([radii, np.zeros_like(radii)]))
    points, ok = P.advance(states, returns)
    theta = np.concatenate([np.zeros((len(radii), 1)), np.arctan2(points[..., 1], points[..., 0])], axis=1)
    turns = wrap(np.diff(theta, axis=1) + 2 * np.pi * resonance.n / resonance.m) / (2 * np.pi)
    out = turns @ birkhoff_weights(returns)
    out[~ok] = np.nan
    return out


@dataclass(frozen=True)
class Twist:
    """Where the detuning vanishes on the ray P_phi = 0, and its slope there (turns per return
    per unit r), from a cubic fitted to the scan outside the chain's locked band."""

    radius: float
    slope: float
    radii: np.ndarray
    detuning: np.ndarray
    excluded: float  # half-width of the band left out of the fit


def locate_resonance(P: SectionMap, resonance: Resonance, radius_max: float, returns: int, exclude: float,
                     scan: np.ndarray | None = None, detunings: np.ndarray | None = None) -> Twist:  # fmt: skip
    """The resonance radius and twist: a coarse scan for the sign change, then a fine one."""
    if scan is None:
        coarse = np.linspace(0.04, 0.96, 24) * radius_max
        d = detuning(P, resonance, coarse, returns)
        change = np.flatnonzero(np.isfinite(d[:-1]) & (np.sign(d[:-1]) * np.sign(d[1:]) < 0))
        if change.size == 0:
            raise EplabError(f"no {resonance} resonance on this energy level: the detuning never changes sign")
        i = change[0]
        r0 = coarse[i] - d[i] * (coarse[i + 1] - coarse[i]) / (d[i + 1] - d[i])
        scan = np.linspace(max(0.02 * radius_max, r0 - 0.3 * radius_max), min(0.98 * radius_max, r0 + 0.3 * radius_max), 32)
        detunings = detuning(P, resonance, scan, returns)
    return fit_twist(scan, detunings, exclude, resonance)


def fit_twist(radii: np.ndarray, detunings: np.ndarray, exclude: float, resonance: Resonance) -> Twist:
    ok = np.isfinite(detunings)
    i = np.flatnonzero(ok[:-1] & ok[1:] & (np.sign(detunings[:-1]) * np.sign(detunings[1:]) <= 0))
    if i.size == 0:
        raise EplabError(f"no {resonance} resonance on this energy level: the detuning never changes sign")
    r0 = radii[i[0]]
    use = ok & (np.abs(radii - r0) > exclude)
    if np.count_nonzero(use & (radii < r0)) < 3 or np.count_nonzero(use & (radii > r0)) < 3:
        raise EplabError(f"the {resonance} chain is too wide to fit the twist outside it (band +-{exclude:.3g})")
    fit = np.polynomial.Polynomial.fit(radii[use], detunings[use], 3)
    roots = [z.real for z in fit.roots() if abs(z.imag) < 1e-9 and radii[use].min() < z.real < radii[use].max()]
    if not roots:
        raise EplabError(f"the fitted {resonance} detuning has no root across the chain")
    radius = min(roots, key=lambda z: abs(z - r0))
    return Twist(float(radius), float(fit.deriv()(radius)), radii, detunings, exclude)


@dataclass(frozen=True)
class PeriodicPoint:
    """A fixed point of M = P^(k q): its kind from tr DM, its eigenvalues, Newton's residuals."""

    xy: np.ndarray
    kind: str  # elliptic | hyperbolic
    trace: float
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray  # columns
    residuals: tuple[float, ...]  # |M(x) - x| at each Newton iterate

    @property
    def angle(self) -> float:
        return float(np.arctan2(self.xy[1], self.xy[0]))


def jacobian(P: SectionMap, xy: np.ndarray, returns: int, h: float) -> np.ndarray:
    """Central-difference DP^returns at each point: one ensemble of 4 orbits per point."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    offsets = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    images = P((xy[:, None, :] + offsets[None]).reshape(-1, 2), returns).reshape(-1, 4, 2)
    return np.stack([(images[:, 0] - images[:, 1]) / (2 * h), (images[:, 2] - images[:, 3]) / (2 * h)], axis=-1)


def newton(P: SectionMap, guesses: np.ndarray, returns: int, max_step: tuple[float, float], h: float,
           tol: float, iterations: int = 16) -> tuple[np.ndarray, list[list[float]], np.ndarray]:  # fmt: skip
    """Fixed points of P^returns by Newton's method with the central-difference Jacobian.

    A step whose radial or angular part exceeds max_step = (radial, along) (fractions of the
    island's width and length: islands are long and thin) is shortened, and then halved until
    the residual decreases (at most BACKTRACK times), so that Newton cannot wander to another
    orbit. Returns the points, each one's residual history and whether it converged: a step
    no longer than tol (the residual itself stalls at the jitter of long orbits).
    """
    x = np.array(guesses, dtype=float).reshape(-1, 2)
    history: list[list[float]] = [[] for _ in x]
    converged = np.zeros(len(x), dtype=bool)
    todo = np.arange(len(x))
    F = P(x, returns) - x
    for _ in range(iterations):
        residual = np.hypot(F[:, 0], F[:, 1])
        for j, i in enumerate(todo):
            history[i].append(float(residual[j]))
        J = jacobian(P, x[todo], returns, h) - np.eye(2)
        ok = np.isfinite(residual) & np.isfinite(J).all(axis=(1, 2)) & (np.abs(np.linalg.det(J)) > 0)
        step = np.zeros_like(F)
        step[ok] = -np.linalg.solve(J[ok], F[ok][..., None])[..., 0]
        length = np.hypot(step[:, 0], step[:, 1])
        final = ok & (length <= tol)  # take this last step too: it squares the error once more
        x[todo[final]] += step[final]
        converged[todo[final]] = True
        go = ok & (length > tol)
        radial = x[todo] / np.hypot(x[todo, 0], x[todo, 1])[:, None]
        across = np.abs(np.sum(step * radial, axis=1))
        along = np.abs(step[:, 0] * radial[:, 1] - step[:, 1] * radial[:, 0])
        step *= np.minimum(1.0, np.minimum(max_step[0] / np.maximum(across, 1e-300),
                                           max_step[1] / np.maximum(along, 1e-300)))[:, None]  # fmt: skip
        trial, F_trial = x[todo].copy(), F.copy()
        pending = go.copy()
        for _ in range(BACKTRACK):
            if not pending.any():
                break
            trial[pending] = x[todo[pending]] + step[pending]
            F_trial[pending] = P(trial[pending], returns) - trial[pending]
            better = np.hypot(F_trial[:, 0], F_trial[:, 1]) < residual
            pending &= ~better
            step[pending] *= 0.5
        moved = go & ~pending
        x[todo[moved]], F[moved] = trial[moved], F_trial[moved]
        # a point whose residual no step decreases has reached the jitter of the crossings:
        # converged if that is below STALL_TOL widths (tol is NEWTON_TOL widths)
        stalled = go & pending
        converged[todo[stalled & (residual <= STALL_TOL / NEWTON_TOL * tol)]] = True
        keep = moved
        todo, F = todo[keep], F[keep]
        if todo.size == 0:
            break
    return x, history, converged


def classify(P: SectionMap, xy: np.ndarray, returns: int, h: float, residuals) -> PeriodicPoint:
    J = jacobian(P, xy, returns, h)[0]
    values, vectors = np.linalg.eig(J)
    trace = float(np.trace(J))
    return PeriodicPoint(np.asarray(xy, dtype=float), "elliptic" if abs(trace) < 2.0 else "hyperbolic", trace,
                         values, vectors, tuple(residuals))  # fmt: skip


@dataclass(frozen=True)
class Chain:
    """The resonance's periodic points of M = P^(k q), sorted by angle, and what found them."""

    resonance: Resonance
    k: int
    twist: Twist
    elliptic: list[PeriodicPoint]
    hyperbolic: list[PeriodicPoint]

    @property
    def returns(self) -> int:
        return self.k * self.resonance.period

    @property
    def libration(self) -> float:
        """omega_0: libration angle per P^q at the elliptic points (mean over the chain)."""
        return float(np.mean([np.arccos(np.clip(p.trace / 2, -1, 1)) for p in self.elliptic])) / self.k


def zero_angle_curve(P: SectionMap, theta: np.ndarray, returns: int, lo: float, hi: float, iterations: int = 40):
    """For each angle, the radius in [lo, hi] where M turns the point by nothing (Illinois
    regula falsi, all angles in one ensemble). The bracket is narrower than half a sawtooth of
    the wrapped angular displacement, so the root is the chain's, not a far-away one."""

    def turn(r):
        return wrap(polar(P(cartesian(r, theta), returns))[1] - theta)

    a, b = np.full(theta.size, lo), np.full(theta.size, hi)
    fa, fb = turn(a), turn(b)
    ok = np.isfinite(fa) & np.isfinite(fb) & (fa * fb < 0)
    for _ in range(iterations):
        # an angle whose ends hold equal values has converged: it stays at b (no 0 / 0)
        secant = ok & (fb != fa)
        c = np.where(secant, (a * fb - b * fa) / np.where(secant, fb - fa, 1.0), np.where(ok, b, np.nan))
        fc = turn(c)
        ok &= np.isfinite(fc)
        swap = fc * fb < 0  # the root lies between c and b: b becomes the other end
        a, fa = np.where(swap, b, a), np.where(swap, fb, 0.5 * fa)  # Illinois: halve a stale end
        b, fb = c, fc
        if np.all(~ok | (np.abs(b - a) < 1e-13) | (fc == 0)):
            break
    return np.where(ok, b, np.nan)


def search_sector(P: SectionMap, resonance: Resonance, twist: Twist, radius_max: float, k: int, centre: np.ndarray,
                  reach: float):  # fmt: skip
    """Candidate periodic points on one island sector (slightly extended, SECTOR_ANGLES angles)
    at M = P^(k q): the zeros of the radial displacement along the curve where M turns by
    nothing, searched within `reach` of `centre` (one radius per angle: the chain follows
    an invariant curve of the twist map that is no circle, its radius varies by O(eps)).
    Also the pendulum-model libration omega_0 per P^q implied by the displacement's amplitude,
    and the zero-turn curve's radius at every angle (gaps filled from the neighbours)."""
    returns = k * resonance.period
    theta = sector_angles(resonance)
    half = min(reach, 0.4 / (returns * abs(twist.slope)))
    lo, hi = np.maximum(0.02 * radius_max, centre - half), np.minimum(0.98 * radius_max, centre + half)
    r = zero_angle_curve(P, theta, returns, lo, hi)
    radial = polar(P(cartesian(r, theta), returns))[0] - r
    good = np.isfinite(radial)
    if np.count_nonzero(good) < theta.size // 2:
        raise EplabError(f"{resonance}: M turns no point by nothing across the chain (no periodic points at k = {k})")
    kick = np.nanmax(np.abs(radial)) / k  # radial kick amplitude per P^q
    omega = float(np.sqrt(2 * np.pi * resonance.period * abs(twist.slope) * resonance.islands * kick))
    i = np.flatnonzero(good[:-1] & good[1:] & (np.sign(radial[:-1]) != np.sign(radial[1:])))
    u = radial[i] / (radial[i] - radial[i + 1])
    guesses = cartesian(r[i] + u * (r[i + 1] - r[i]), theta[i] + u * (theta[i + 1] - theta[i]))
    return guesses, omega, np.interp(theta, theta[good], r[good])


def sector_angles(resonance: Resonance) -> np.ndarray:
    return np.linspace(-0.6, 0.6, SECTOR_ANGLES) * 2 * np.pi / resonance.islands


def pendulum_width(resonance: Resonance, omega: float, slope: float) -> float:
    """Full radial width 4 omega_0 / (n nu) of the pendulum model's separatrix, with omega_0
    per P^q and nu = 2 pi q slope the twist per P^q (n: islands)."""
    return 4 * omega / (resonance.islands * 2 * np.pi * resonance.period * abs(slope))


def images(P: SectionMap, resonance: Resonance, points: np.ndarray) -> list[np.ndarray]:
    """The point set and its images under P^j, j < q (and their reflections (Phi, P_phi) ->
    -(Phi, P_phi) for odd m, whose chain is two P-orbits)."""
    mapped = P.advance(P.lift(points), resonance.period - 1)[0].transpose(1, 0, 2)
    every = [points, *mapped]
    if resonance.islands > resonance.period:
        every += [-p for p in every]
    return every


def distinct(points: np.ndarray, separation: float, index: bool = False):
    """The points (or their indices) at least `separation` from every earlier one, by angle."""
    order = np.argsort(np.arctan2(points[:, 1], points[:, 0]))
    keep: list[int] = []
    for i in order:
        if all(np.hypot(*(points[i] - points[j])) > separation for j in keep):
            keep.append(int(i))
    return keep if index else points[keep]


def find_chain(P: SectionMap, resonance: Resonance, twist: Twist, radius_max: float, fd_step: float = 1e-6,
               k_max: int = 1 << 16) -> Chain:  # fmt: skip
    """The chain's elliptic and hyperbolic points, with k bootstrapped from the libration.

    Each pass re-centres the search on the chain's zero-turn curve and multiplies k by K_GROWTH
    (at small k the displacement is partly jitter and omega_0 is overestimated) until the
    target k is in reach; Newton then polishes that pass's guesses as fixed points of P^(k q)
    (the periodic points of P^q are fixed points of every P^(k q))."""
    k, centre, reach = 1, np.full(SECTOR_ANGLES, twist.radius), 0.3 * radius_max
    while True:
        guesses, omega, centre = search_sector(P, resonance, twist, radius_max, k, centre, reach)
        reach = 3 * pendulum_width(resonance, omega, twist.slope)
        target = max(1, round(TARGET_LIBRATION / omega))
        if target > k_max:
            raise EplabError(
                f"{resonance}: the chain needs M = P^(k q) with k = {target} > k_max = {k_max} (libration "
                f"{omega:.3g} per P^{resonance.period}; the cost grows like eps^(-N/2)): raise k_max to measure it"
            )
        if target <= K_GROWTH * k:  # these guesses are close enough for Newton at the target k
            k = target
            break
        k *= K_GROWTH
    returns = k * resonance.period
    width = pendulum_width(resonance, omega, twist.slope)
    if len(guesses) == 0:
        raise EplabError(f"{resonance}: no periodic points on the chain's sector")
    max_step = (0.25 * width, 0.05 * 2 * np.pi * twist.radius / resonance.islands)
    found, _, converged = newton(P, guesses, returns, max_step, fd_step, NEWTON_TOL * width)
    found = found[converged]
    if found.size == 0:
        raise EplabError(f"{resonance}: Newton's method did not converge from any of {len(guesses)} guesses")
    every = np.concatenate(images(P, resonance, found))  # the rest of the chain
    every = distinct(every[np.isfinite(every).all(axis=1)], 0.1 * width)
    points, history, converged = newton(P, every, returns, max_step, fd_step, NEWTON_TOL * width)
    good = np.flatnonzero(converged)
    chain = [classify(P, points[good[i]], returns, fd_step, history[good[i]])
             for i in distinct(points[good], 0.1 * width, index=True)]  # fmt: skip
    elliptic = [p for p in chain if p.kind == "elliptic"]
    hyperbolic = [p for p in chain if p.kind == "hyperbolic"]
    n = resonance.islands
    if len(elliptic) != n or len(hyperbolic) != n:
        raise EplabError(
            f"{resonance}: found {len(elliptic)} elliptic and {len(hyperbolic)} hyperbolic points of P^{resonance.period}, "
            f"expected {n} of each (secondary islands, a chaotic layer or Newton on the wrong orbit)"
        )
    return Chain(resonance, k, twist, elliptic, hyperbolic)
