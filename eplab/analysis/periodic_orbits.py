"""Periodic points of the section map near an m:n resonance: the twist, the chain, classification.

The chain of an m:n resonance is fixed by P^q (q = m, P turns by -n/m). Near it P^q is close
to the identity: it turns a point by the detuning (the twist, linear in r across the chain)
and moves it radially by the small resonant term. The chain's periodic orbits are symmetric
and are found by shooting along the reversors' fixed sets (eplab.analysis.symmetric_orbits),
half a period per evaluation. They are classified by DM for M = P^(k q), k chosen so that the
libration angle k omega_0 per M is about 0.1: there tr DM - 2 stands far above the jitter of
the finite differences, and the separatrices are traced by M. That k is read off tr DM at a k
a hundred times smaller, where tr DM - 2 = -(k omega_0)^2 is already 1e3 times the jitter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eplab.analysis.section_map import SectionMap
from eplab.analysis.symmetric_orbits import symmetric_orbits
from eplab.errors import EplabError
from eplab.pendulum import Resonance

TARGET_LIBRATION = 0.1  # k omega_0: libration angle per evaluation of M
# from |tr DM - 2| = FORESEEN (1e3 times the jitter) on, tr DM = 2 cos(k omega_0) foretells the k
# M needs to 1e-3, and k stops doubling; only where that k lies between k_max and twice k_max does
# k double on, up to MEASURABLE, to decide from a reading closer to it
FORESEEN = 1e-6
MEASURABLE = 1e-2
POLISH_STEPS = 4  # Newton steps on M at most
CHAIN_REACH = 0.25  # a symmetric orbit belongs to the chain when its mean radius is this close (in r_max)


def polar(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xy = np.asarray(xy)
    return np.hypot(xy[..., 0], xy[..., 1]), np.arctan2(xy[..., 1], xy[..., 0])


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
    """A periodic point of P^q: its kind from tr DM (M = P^(k q)), its eigenvalues, and how
    closely its orbit's shooting and then M closed on it."""

    xy: np.ndarray
    kind: str  # elliptic | hyperbolic
    trace: float
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray  # columns
    residuals: tuple  # |G| of its orbit's shooting; where it was polished, |M(x) - x| before and after

    @property
    def angle(self) -> float:
        return float(np.arctan2(self.xy[1], self.xy[0]))

    @property
    def polished(self) -> bool:
        return len(self.residuals) == 3


def jacobian(P: SectionMap, xy: np.ndarray, returns: int, h: float, centre: bool = False):
    """Central-difference DP^returns at each point: one ensemble of 4 orbits per point (5 with
    centre, which also returns P^returns of the points themselves)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    offsets = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h], *([[0.0, 0.0]] if centre else [])])
    images = P((xy[:, None, :] + offsets[None]).reshape(-1, 2), returns).reshape(-1, len(offsets), 2)
    J = np.stack([(images[:, 0] - images[:, 1]) / (2 * h), (images[:, 2] - images[:, 3]) / (2 * h)], axis=-1)
    return (J, images[:, 4]) if centre else J


def periodic_point(x: np.ndarray, J: np.ndarray, residuals: tuple) -> PeriodicPoint:
    """The periodic point x of M with DM = J: its kind from the trace, its eigen-decomposition."""
    values, vectors = np.linalg.eig(J)
    trace = float(np.trace(J))
    return PeriodicPoint(x, "elliptic" if abs(trace) < 2.0 else "hyperbolic", trace, values, vectors, residuals)


def polish(P: SectionMap, xy: np.ndarray, returns: int, h: float):
    """Newton on M = P^returns from the points xy (n, 2): the points, DM there, and the largest
    miss |M(x) - x| before and after. The shooting's orbit is periodic to the partial-step
    error of its returns (1e-5 widths for 4:1 at dt = 0.05), which M's libration stretches
    along a thin chain: 0.16 widths for 6:1 at e^-3, where DM taken there gave the traces of
    one orbit's points from 1.985 to 1.994. Steps go on while they halve the largest miss, at
    most POLISH_STEPS. DM - I is differenced once, at the start, and then updated by Broyden's
    rank-one rule from each step and its change of M(x) - x: a step costs one evaluation of M a
    point, not five, and converges superlinearly. DM is differenced again where the steps end."""
    x = np.asarray(xy, dtype=float).reshape(-1, 2)
    J, image = jacobian(P, x, returns, h, centre=True)
    first = last = np.hypot(*(image - x).T)
    A, F = J - np.eye(2), image - x  # DF and F for F(x) = M(x) - x
    moved = False
    for _ in range(POLISH_STEPS):
        step = -np.linalg.solve(A, F[..., None])[..., 0]
        F_new = P(x + step, returns) - (x + step)
        miss = np.hypot(*F_new.T)
        if not miss.max() < 0.5 * last.max():
            break
        s2 = np.maximum(np.einsum("ij,ij->i", step, step), np.finfo(float).tiny)[:, None, None]  # a point at rest: no update
        A = A + np.einsum("ni,nj->nij", F_new - F - np.einsum("nij,nj->ni", A, step), step) / s2
        x, F, last, moved = x + step, F_new, miss, True
    if moved:
        J = jacobian(P, x, returns, h)
    return x, J, first, last


def orbit_of(P: SectionMap, x: np.ndarray, q: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The q points P^j x, j < q, and DP^j at x (central differences): DM at P^j x is then
    DP^j DM DP^-j, with no evaluation of M."""
    offsets = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h], [0.0, 0.0]])
    images = P.advance(P.lift(x[None] + offsets), q - 1)[0]  # (5, q - 1, 2)
    D = np.stack([(images[0] - images[1]) / (2 * h), (images[2] - images[3]) / (2 * h)], axis=-1)
    return np.concatenate([x[None], images[4]]), np.concatenate([np.eye(2)[None], D])


def distinct_orbits(orbits: list, separation: float) -> list:
    """One of each orbit: for even m, R1 and R2 find the same orbits (4e-7 apart)."""
    out = []
    for o in orbits:
        if all(np.min(np.hypot(*(p.points - o.points[0]).T)) > separation for p in out):
            out.append(o)
    return out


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


def island_saddles(e: PeriodicPoint, hyperbolic: list[PeriodicPoint]) -> tuple:
    """The saddles on either side of the elliptic point e, by angle (before, after); or () when
    the saddles do not alternate with the elliptic points."""
    offset = lambda h: wrap(h.angle - e.angle)
    below = [h for h in hyperbolic if offset(h) < 0]
    above = [h for h in hyperbolic if offset(h) > 0]
    if not below or not above:
        return ()
    return max(below, key=offset), min(above, key=offset)


def libration(resonance: Resonance, trace: np.ndarray, k: int) -> tuple[int, float]:
    """The k at which M = P^(k q) turns the elliptic points by TARGET_LIBRATION, and omega_0 per
    P^q, from the orbits' tr DP^(k q)."""
    inside = trace[np.abs(trace) < 2.0]
    if inside.size == 0:
        raise EplabError(f"{resonance}: no elliptic orbit among the {len(trace)} symmetric ones at k = {k}")
    omega = float(np.mean(np.arccos(inside / 2.0))) / k
    return max(1, round(TARGET_LIBRATION / omega)), omega


def within_k_max(resonance: Resonance, target: int, omega: float, k_max: int) -> int:
    if target > k_max:
        raise EplabError(
            f"{resonance}: the chain needs M = P^(k q) with k = {target} > k_max = {k_max} (libration "
            f"{omega:.3g} per P^{resonance.period}; the cost grows like eps^(-N/2)): raise k_max to measure it"
        )
    return target


def find_chain(P: SectionMap, resonance: Resonance, twist: Twist, radius_max: float, fd_step: float = 1e-6,
               k_max: int = 1 << 16) -> Chain:  # fmt: skip
    """The chain's elliptic and hyperbolic points: the symmetric orbits whose mean radius is
    within CHAIN_REACH of the twist's (a wide chain is no circle: 4:3 at e^-0.5 spans r = 0.75
    to 1.33 about 0.85), with their images under the point reflection for odd m, classified at the
    k where k omega_0 is TARGET_LIBRATION. omega_0 comes from tr DM at the first k of 1, 2, 4,
    ... where some |tr DM - 2| reaches FORESEEN and some orbit reads elliptic (MEASURABLE where it
    foretells a k just beyond k_max)."""
    orbits = [o for o in symmetric_orbits(P, resonance)
              if abs(np.mean(np.hypot(*o.points.T)) - twist.radius) < CHAIN_REACH * radius_max]  # fmt: skip
    orbits = distinct_orbits(orbits, 1e-4 * radius_max)
    if not orbits:
        raise EplabError(f"{resonance}: no symmetric periodic orbit of period {resonance.period} near the chain")
    q = resonance.period
    k = 1
    while True:
        J = jacobian(P, np.array([o.points[0] for o in orbits]), k * q, fd_step)
        trace = np.trace(J, axis1=1, axis2=2)
        spread = np.nanmax(np.abs(trace - 2.0))
        if spread >= MEASURABLE or 2 * k > k_max:
            break
        # the finite differences' jitter grows with k (1e-6 for 8:1 at e^-2.1 at k = 1024, where
        # both orbits read tr DM > 2): the libration is read once an orbit reads elliptic
        elliptic = bool(np.any(np.abs(trace) < 2.0))
        if spread >= FORESEEN and elliptic and not k_max < libration(resonance, trace, k)[0] <= 2 * k_max:
            break
        k *= 2
    target = within_k_max(resonance, *libration(resonance, trace, k), k_max)
    # one point of each orbit polished on M; the others are its images under P, and under the
    # point reflection for odd m (whose chain is two P-orbits), with DM conjugated there. An
    # image is M's fixed point only to the partial-step error of its return (2e-7 for 4:1 at
    # dt = 0.05): the two saddles of the first island, where its separatrices start, are polished too
    x, J, first, last = polish(P, np.array([o.points[0] for o in orbits]), target * q, fd_step)
    # a thin chain's shooting points can lie off M's fixed points by much of a width (2:7 at
    # e^-2.5: 0.24), where tr DM foretold 5 times the libration: then k again from the polished
    # points, which are polished once more on that M (their residuals: before and after this)
    again = libration(resonance, np.trace(J, axis1=1, axis2=2), target)
    if not 0.5 < again[0] / target < 2:
        target = within_k_max(resonance, *again, k_max)
        x, J, first, last = polish(P, x, target * q, fd_step)
    chain = []
    for o, x0, J0, before, after in zip(orbits, x, J, first, last):
        for j, (xj, D) in enumerate(zip(*orbit_of(P, x0, q, fd_step))):
            Jj = D @ J0 @ np.linalg.inv(D)
            residuals = (o.residual, float(before), float(after)) if j == 0 else (o.residual,)
            chain += [periodic_point(xj, Jj, residuals)]
            if resonance.islands > q:
                chain += [periodic_point(-xj, Jj, (o.residual,))]
    chain = [chain[i] for i in distinct(np.array([p.xy for p in chain]), 1e-4 * radius_max, index=True)]
    elliptic = [p for p in chain if p.kind == "elliptic"]
    hyperbolic = [p for p in chain if p.kind == "hyperbolic"]
    n = resonance.islands
    if len(elliptic) != n or len(hyperbolic) != n:
        raise EplabError(
            f"{resonance}: found {len(elliptic)} elliptic and {len(hyperbolic)} hyperbolic points of P^{q}, "
            f"expected {n} of each (a secondary chain of the same period, or a chaotic layer)"
        )
    island = [i for i, h in enumerate(hyperbolic)
              if not h.polished and any(h is s for s in island_saddles(elliptic[0], hyperbolic))]  # fmt: skip
    if island:
        x, J, first, last = polish(P, np.array([hyperbolic[i].xy for i in island]), target * q, fd_step)
        for i, xi, Ji, before, after in zip(island, x, J, first, last):
            hyperbolic[i] = periodic_point(xi, Ji, (hyperbolic[i].residuals[0], float(before), float(after)))
    return Chain(resonance, target, twist, elliptic, hyperbolic)
