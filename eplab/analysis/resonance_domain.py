"""The size d_eps of a resonance domain, from the separatrices of its chain (physics.md, study 4).

d_eps = max over theta of r_o(theta) - r_i(theta): the outer and inner separatrix of the island
chain in polar coordinates about the section's origin. Both are traced as unstable manifolds
of the chain's hyperbolic points, the paper's proposed automatic route: seeds fill one
fundamental segment along the unstable eigenvector; their continuous trajectories are
followed by P^q until they reach the neighbouring saddle. The island between saddles a and b
is bounded outside by a's outer branch and inside by b's inner branch (the twist carries
outer points one way round, inner points the other). The other islands are their images
under P (and under the point reflection for odd m). Beside d_eps stands the pendulum-model
width 4 omega_0 / (n nu) from the elliptic points' libration and the twist: an independent
estimate from different data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from eplab.analysis.periodic_orbits import Chain, PeriodicPoint, find_chain, locate_resonance, pendulum_width, polar, wrap
from eplab.analysis.section_map import SectionMap
from eplab.errors import EplabError
from eplab.model import Resonance

SEED_DISTANCE = 1e-3  # first seed from the saddle, in island lengths (islands of order 7 are long and thin)
SEEDS = 24  # per fundamental segment of P^q
CHECK_TOLERANCE = 0.05  # pendulum width against d_eps, relative
CLOSURE = 0.05  # a branch closes when it comes within this fraction of d_eps of the next saddle


@dataclass(frozen=True)
class Separatrix:
    """One branch of an unstable manifold, ordered from its saddle towards the next one."""

    side: str  # outer | inner
    points: np.ndarray  # (n, 2)
    closure: float  # closest approach to the neighbouring saddle, in units of the island width


@dataclass(frozen=True)
class ResonanceDomain:
    resonance: Resonance
    eps: float
    energy: float
    dt: float
    chain: Chain
    separatrices: list[Separatrix]  # outer and inner boundary of every island
    widths: list[float]  # max radial width of each island
    d_eps: float
    d_check: float  # the pendulum-model width
    flags: list[str] = field(default_factory=list)


def unstable(point: PeriodicPoint, k: int) -> tuple[np.ndarray, float]:
    """Unit unstable eigenvector and the eigenvalue per P^q (the k-th root of DM's)."""
    i = int(np.argmax(np.abs(point.eigenvalues)))
    v = np.real(point.eigenvectors[:, i])
    return v / np.hypot(*v), float(np.abs(point.eigenvalues[i]) ** (1.0 / k))


def trace_branch(P: SectionMap, chain: Chain, start: PeriodicPoint, target: PeriodicPoint, side: str,
                 width: float, max_iterations: int = 400) -> Separatrix:  # fmt: skip
    """The `side` branch of start's unstable manifold until it reaches `target`."""
    q, k = chain.resonance.period, chain.k
    v, lam = unstable(start, k)
    outward = np.dot(v, start.xy) > 0
    sign = 1.0 if (side == "outer") == outward else -1.0
    length = 2 * np.pi * chain.twist.radius / chain.resonance.islands
    s = SEED_DISTANCE * length * lam ** (np.arange(SEEDS) / SEEDS)
    seeds = start.xy + sign * s[:, None] * v
    a0 = start.angle
    span = wrap(target.angle - a0)
    direction = np.sign(span)

    def progress(xy):
        return direction * wrap(polar(xy)[1] - a0)

    states = P.lift(seeds)
    kept: list[np.ndarray] = [seeds[None]]
    alive = np.ones(SEEDS, dtype=bool)
    closest = np.inf
    for _ in range(max_iterations):
        live = np.flatnonzero(alive)
        if live.size == 0:
            break
        sub = states[live]
        points, ok = P.advance(sub, k * q, stride=q)  # (live, k, 2): every P^q image
        states[live] = sub
        block = np.full((k, SEEDS, 2), np.nan)
        dist = np.hypot(*(points - target.xy).transpose(2, 0, 1))
        closest = min(closest, float(np.nanmin(dist)) if np.isfinite(dist).any() else np.inf)
        past = (progress(points) >= abs(span)) | (dist < CLOSURE * width) | ~np.isfinite(dist)
        first = np.where(past.any(axis=1), past.argmax(axis=1), k)
        for j, i in enumerate(live):
            block[: first[j], i] = points[j, : first[j]]
        kept.append(block)
        alive[live[(first < k) | ~ok]] = False
    else:
        raise EplabError(
            f"{chain.resonance}: the {side} separatrix did not reach the neighbouring saddle "
            f"in {max_iterations} periods of M (closest {closest / width:.2g} island widths)"
        )
    ordered = np.concatenate(kept).reshape(-1, 2)  # along the branch: by iteration, then by seed
    ordered = ordered[np.isfinite(ordered).all(axis=1)]
    return Separatrix(side, ordered, closest / width)


def radial_width(outer: np.ndarray, inner: np.ndarray, centre: float, grid: int = 512) -> tuple[float, bool]:
    """max over theta of r_o - r_i on the angles both branches cover; and whether each branch
    is single-valued in theta (monotone along the branch), as r(theta) must be."""
    curves = []
    monotone = True
    for pts in (outer, inner):
        r, theta = polar(pts)
        theta = wrap(theta - centre)
        steps = np.sign(np.diff(theta))
        monotone &= bool(np.all(steps == steps[0])) if steps.size else False
        order = np.argsort(theta)
        curves.append((theta[order], r[order]))
    lo = max(curves[0][0][0], curves[1][0][0])
    hi = min(curves[0][0][-1], curves[1][0][-1])
    if not hi > lo:
        return float("nan"), False
    theta = np.linspace(lo, hi, grid)
    d = np.interp(theta, *curves[0]) - np.interp(theta, *curves[1])
    return float(d.max()), monotone


def images(P: SectionMap, resonance: Resonance, points: np.ndarray) -> list[np.ndarray]:
    """The point set and its images under P^j, j < q (and their reflections for odd m)."""
    mapped = P.advance(P.lift(points), resonance.period - 1)[0].transpose(1, 0, 2)
    every = [points, *mapped]
    if resonance.islands > resonance.period:
        every += [-p for p in every]
    return every


def resonance_domain(P: SectionMap, resonance: Resonance, scan_returns: int = 1000) -> ResonanceDomain:
    """Measure d_eps for one (resonance, eps, dt): twist, chain, separatrices, widths, check."""
    r_max = float(np.sqrt(2 * P.energy / P.model.frequencies[1]))
    twist = locate_resonance(P, resonance, r_max, scan_returns, exclude=0.1 * r_max)
    chain = find_chain(P, resonance, twist, r_max)
    d_check = pendulum_width(resonance, chain.libration, twist.slope)
    if 1.5 * d_check > twist.excluded:  # the chain reached into the twist fit: refit outside it
        twist = locate_resonance(P, resonance, r_max, scan_returns, 1.5 * d_check, twist.radii, twist.detuning)
        chain = find_chain(P, resonance, twist, r_max)
        d_check = pendulum_width(resonance, chain.libration, twist.slope)
    # the island of the first elliptic point, between its two neighbouring saddles
    e = chain.elliptic[0]
    offset = lambda h: wrap(h.angle - e.angle)  # noqa: E731
    below = [h for h in chain.hyperbolic if offset(h) < 0]
    above = [h for h in chain.hyperbolic if offset(h) > 0]
    if not below or not above:
        raise EplabError(f"{resonance}: the saddles do not alternate with the elliptic points")
    before, after = max(below, key=offset), min(above, key=offset)
    a, b = (before, after) if twist.slope > 0 else (after, before)
    outer = trace_branch(P, chain, a, b, "outer", d_check)
    inner = trace_branch(P, chain, b, a, "inner", d_check)
    flags = []
    widths = []
    separatrices = []
    for o, i in zip(images(P, resonance, outer.points), images(P, resonance, inner.points)):
        o, i = o[np.isfinite(o).all(axis=1)], i[np.isfinite(i).all(axis=1)]
        centre = float(polar(np.mean(np.concatenate([o, i]), axis=0))[1])
        d, monotone = radial_width(o, i, centre)
        widths.append(d)
        separatrices += [Separatrix("outer", o, outer.closure), Separatrix("inner", i, inner.closure)]
        if not monotone and "r(theta) not single-valued" not in flags:
            flags.append("r(theta) not single-valued")
    d_eps = float(np.nanmax(widths))
    for s in (outer, inner):
        if s.closure > CLOSURE:
            flags.append(f"{s.side} separatrix misses the next saddle by {s.closure:.2g} widths")
    if abs(d_check - d_eps) > CHECK_TOLERANCE * d_eps:
        flags.append(f"pendulum width differs by {100 * (d_check / d_eps - 1):+.1f}%")
    return ResonanceDomain(resonance, P.model.eps, P.energy, P.dt, chain, separatrices, widths, d_eps, d_check, flags)
