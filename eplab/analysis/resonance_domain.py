"""The size d_eps of a resonance domain, from the separatrices of its chain (paper sec. 4.4).

d_eps = max over theta of r_o(theta) - r_i(theta): the outer and inner separatrix of the island
chain in polar coordinates about the section's origin. Both are traced as unstable manifolds
of the chain's hyperbolic points, the paper's proposed automatic route: seeds fill one
fundamental segment along the unstable eigenvector; their continuous trajectories are
followed by P^q across the island's middle. The island between saddles a and b is bounded
outside by a's outer branch and inside by b's inner branch (the twist carries outer points
one way round, inner points the other). Its elliptic point lies on the fixed set of a
reversor K of the section map, which swaps a and b: the second half of each boundary is K of
the first, so each branch is traced only half way (the approach to the next saddle took 40%
of a trace). The other islands are their images under P (and under the point reflection for
odd m). Beside d_eps stands the pendulum-model width 4 omega_0 / (n nu) from the elliptic
points' libration and the twist: an independent estimate from different data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from eplab.analysis.periodic_orbits import (
    Chain,
    PeriodicPoint,
    find_chain,
    images,
    island_saddles,
    locate_resonance,
    pendulum_width,
    polar,
    wrap,
)
from eplab.analysis.section_map import SectionMap
from eplab.analysis.symmetric_orbits import FAMILIES, reflect
from eplab.errors import EplabError
from eplab.pendulum import Resonance

# The first seed's distance from the saddle: the smaller of SEED_DISTANCE island lengths and the
# distance at which its offset across the chain is SEED_WIDTHS widths. Seeds on the manifold to
# second order (bends) are off it by O(s^3), which moves d_eps by O(s^4). 3:1's error at 0.02 grew
# as eps fell, to 2.6e-5 of d_eps at e^-3.5 against 0.002, four times its change from dt = 0.025
# to dt/2; at 0.005 it is 4.3e-7 there (docs/deps-fit.md). A separatrix's time grows only like ln(1/s).
SEED_DISTANCE = 5e-3
SEED_WIDTHS = 0.15
BEND_STEP = 1e-3  # island lengths: the step of M's second difference along v (its error ~ step^2)
SEED_SPACING = 1.03  # growth factor between neighbouring seeds (and P^q images) along a branch
CHECK_TOLERANCE = 0.05  # pendulum width against d_eps, relative
FLAGGED_JOIN = 1e-2  # widths: a gap this large between a traced half and its reflection is flagged
RESAMPLE = 20_000  # points per branch, evenly in arc length, for the islands' widths
# P^q images kept per M and seed, at most: a thin chain's M is hundreds of thousands of them, of
# which the RESAMPLE points of a branch need only a few hundredths
KEPT_IMAGES = 16_384
# the share of a measurement's progress reached when its chain is found, and when its branches are
# traced: the trace is what grows as the chain thins
CHAIN_DONE, TRACE_DONE = 0.2, 0.9


@dataclass(frozen=True)
class Separatrix:
    """One branch of an unstable manifold, ordered from its saddle towards the next one."""

    side: str  # outer | inner
    points: np.ndarray  # (n, 2)
    join: float  # the gap across the branch where its traced half meets K of it, in widths


@dataclass(frozen=True)
class ResonanceDomain:
    resonance: Resonance
    eps: float
    energy: float
    dt: float
    chain: Chain
    centre: PeriodicPoint  # the elliptic point of the traced island (the first two separatrices)
    separatrices: list[Separatrix]  # outer and inner boundary of every island
    widths: list[float]  # max radial width of each island
    d_eps: float
    d_check: float  # the pendulum-model width
    flags: list[str] = field(default_factory=list)


def eigendirections(point: PeriodicPoint) -> tuple[np.ndarray, np.ndarray, float]:
    """A saddle's unit unstable and stable vectors, and its unstable eigenvalue's modulus (per M)."""
    i = int(np.argmax(np.abs(point.eigenvalues)))
    u, w = (np.real(point.eigenvectors[:, j]) for j in (i, 1 - i))
    return u / np.hypot(*u), w / np.hypot(*w), float(np.abs(point.eigenvalues[i]))


def unstable(point: PeriodicPoint, k: int) -> tuple[np.ndarray, float]:
    """Unit unstable eigenvector and the eigenvalue per P^q (the k-th root of DM's)."""
    u, _, lam = eigendirections(point)
    return u, lam ** (1.0 / k)


def chain_frame(point: PeriodicPoint) -> np.ndarray:
    """Unit vectors along and across the chain at a saddle (rows): along is the bisector of its
    unstable and stable directions, which for a thin island are nearly parallel."""
    u, w, _ = eigendirections(point)
    along = u + np.sign(np.dot(u, w)) * w
    along /= np.hypot(*along)
    return np.array([along, [-along[1], along[0]]])


def island_length(chain: Chain) -> float:
    return 2 * np.pi * chain.twist.radius / chain.resonance.islands


def arc(start: PeriodicPoint, centre: PeriodicPoint, target: PeriodicPoint) -> float:
    """The signed angle from start to target the way that passes the island's centre: the two
    saddles of a chain of two islands lie half a turn apart, where the shorter way is no guide."""
    return float(wrap(centre.angle - start.angle) + wrap(target.angle - centre.angle))


def to_chart(xy: np.ndarray, saddle: PeriodicPoint) -> np.ndarray:
    """Polar coordinates about a saddle, (r - r0, r0 (theta - theta0)): a chain's curve is nearly
    a circle, so its manifolds are nearly straight here, as they are not in x and y."""
    r, theta = polar(xy)
    return np.stack([r - np.hypot(*saddle.xy), np.hypot(*saddle.xy) * wrap(theta - saddle.angle)], axis=-1)


def from_chart(chart: np.ndarray, saddle: PeriodicPoint) -> np.ndarray:
    r0 = np.hypot(*saddle.xy)
    r, theta = r0 + chart[..., 0], saddle.angle + chart[..., 1] / r0
    return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)


def chart_direction(saddle: PeriodicPoint) -> np.ndarray:
    """The saddle's unit unstable vector in its chart (radial and angular components)."""
    v = eigendirections(saddle)[0]
    return np.array([v @ [np.cos(saddle.angle), np.sin(saddle.angle)], v @ [-np.sin(saddle.angle), np.cos(saddle.angle)]])


def bends(P: SectionMap, chain: Chain, saddles: list[PeriodicPoint]) -> np.ndarray:
    """Each saddle's unstable manifold to second order in its chart, W(s) = s v + s^2 c n (n is v
    turned by a right angle): c from M(W(s)) = W(lambda s) at order s^2 across v,
    n . D^2M[v, v] / 2 = (lambda^2 - 1/lambda) c, with D^2M[v, v] a central second difference
    of M in the chart (one ensemble, one M)."""
    h = BEND_STEP * island_length(chain)
    v = [chart_direction(p) for p in saddles]
    offsets = [from_chart(np.outer([h, -h, 0.0], vi), p) for vi, p in zip(v, saddles)]
    images = P(np.concatenate(offsets), chain.k * chain.resonance.period).reshape(len(saddles), 3, 2)
    c = []
    for p, vi, im in zip(saddles, v, images):
        y = to_chart(im, p)
        lam = eigendirections(p)[2]
        c.append((y[0] + y[1] - 2 * y[2]) @ [-vi[1], vi[0]] / h**2 / (2 * (lam**2 - 1 / lam)))
    if not np.all(np.isfinite(c)):
        raise EplabError(f"{chain.resonance}: an orbit next to a saddle left the energy level within one M")
    return np.array(c)


def seed_branch(chain: Chain, start: PeriodicPoint, centre: PeriodicPoint, target: PeriodicPoint,
                width: float, bend: float) -> np.ndarray:  # fmt: skip
    """Seeds on one fundamental segment of start's unstable branch that leaves towards target
    around the island of centre, on the manifold to second order in the saddle's chart (`bend`,
    from bends).

    The chain's curve is no circle, so the branch is told by its angular direction, not by
    the sign of its radial component. A thin chain's manifolds hug its curve, which a straight
    line leaves by s^2 / 2r: a seed on the tangent line lies outside the chain whichever way it
    is laid off (6:1 at e^-3.5), and the inner branch's seed then ran round the next island."""
    v = chart_direction(start)
    lam = unstable(start, chain.k)[1]
    sign = np.sign(arc(start, centre, target)) * np.sign(v[1])
    length = island_length(chain)
    n = int(np.clip(np.ceil(np.log(lam) / np.log(SEED_SPACING)), 1, 64))  # one when P^q barely stretches
    across = max(abs(chain_frame(start)[1] @ eigendirections(start)[0]), 1e-12)
    s = sign * min(SEED_DISTANCE * length, SEED_WIDTHS * width / across) * lam ** (np.arange(n) / n)
    return from_chart(np.outer(s, v) + np.outer(bend * s**2, [-v[1], v[0]]), start)


def trace_branches(P: SectionMap, chain: Chain, centre: PeriodicPoint, pairs, sides, width: float,
                   mirror: Callable[[np.ndarray], np.ndarray], max_iterations: int = 1000,
                   progress: Callable[[float], None] | None = None):  # fmt: skip
    """The unstable branch of each start saddle towards its target saddle around the island of
    centre, all in one ensemble, up to just past the fixed line of the reversor `mirror` (K).

    Every seed's continuous trajectory is followed by M, P^q image by P^q image (every m-th of
    them where M holds more than KEPT_IMAGES), until K of its last image x no longer lies ahead of
    x round the island (lead): at most one M past the island's middle, from where symmetric_half
    reflects the branch. `progress` gets, after each M, how far the slowest branch has come in
    ln of its angle from the saddle (the time a separatrix takes grows like that log)."""
    q, k = chain.resonance.period, chain.k
    m = max(1, k // KEPT_IMAGES)
    bend = bends(P, chain, [a for a, _ in pairs])
    seeds = [seed_branch(chain, a, centre, b, width, c) for (a, b), c in zip(pairs, bend)]
    owner = np.concatenate([np.full(len(x), i) for i, x in enumerate(seeds)])
    start = np.concatenate(seeds)
    span = np.array([arc(pairs[i][0], centre, pairs[i][1]) for i in owner])
    angle = polar(start)[1]  # each seed's last angle, and how far from its saddle's
    turned = wrap(angle - np.array([pairs[i][0].angle for i in owner]))
    offset = np.abs(turned)  # each seed's angle from its saddle, for the progress
    states = P.lift(start)
    kept = [start[None]]
    alive = np.ones(len(owner), dtype=bool)
    for _ in range(max_iterations):
        live = np.flatnonzero(alive)
        if live.size == 0:
            break
        sub = states[live]
        points, ok = P.advance(sub, k * q, stride=m * q)  # (live, k // m, 2): every m-th P^q image
        states[live] = sub
        last = points[:, -1]
        crossed = ~(lead(last, mirror(last), centre, span[live]) > 0)  # and an orbit that left the level
        theta = polar(points)[1]
        steps = wrap(np.diff(np.concatenate([angle[live, None], theta], axis=1), axis=1))
        angle[live], turned[live] = theta[:, -1], turned[live] + steps.sum(axis=1)
        block = np.full((points.shape[1], len(owner), 2), np.nan)
        block[:, live] = points.transpose(1, 0, 2)
        kept.append(block)
        alive[live[crossed | ~ok]] = False
        if progress:
            way = np.log(np.maximum(np.sign(span) * turned / offset, 1.0)) / np.log(np.maximum(np.abs(span) / 2 / offset, 2.0))
            way = np.where(alive, np.minimum(way, 1.0), 1.0)
            progress(float(min(np.max(way, where=owner == i, initial=0.0) for i in range(len(pairs)))))
    else:
        raise EplabError(
            f"{chain.resonance}: a separatrix did not reach the island's middle in {max_iterations} periods of M"
        )
    branches = np.concatenate(kept)  # (iteration, seed, 2): along each branch by iteration, then by seed
    out = []
    for i, side in enumerate(sides):
        if np.nanmax(np.sign(span) * turned, where=owner == i, initial=-np.inf) < 0:
            raise EplabError(
                f"{chain.resonance}: the {side} separatrix went round the wrong island: its seeds lie within "
                "the saddle's error across a thin chain"
            )
        pts = branches[:, owner == i].reshape(-1, 2)
        out.append(pts[np.isfinite(pts).all(axis=1)])
    return out


def island_reversor(P: SectionMap, chain: Chain) -> tuple[PeriodicPoint, str, int]:
    """An elliptic point of the chain and the reversor K = P^shift J (J of R1 or R2) that fixes
    it: its island is symmetric under K, which swaps the island's saddles."""
    xy = np.array([e.xy for e in chain.elliptic])
    best = (np.inf, None, "", 0)
    for family in FAMILIES:
        for shift in (0, 1):
            gap = np.hypot(*(reflect(P, family, xy, shift) - xy).T)
            i = int(np.argmin(np.where(np.isfinite(gap), gap, np.inf)))
            if gap[i] < best[0]:
                best = (gap[i], chain.elliptic[i], family, shift)
    return best[1:]


def lead(xy: np.ndarray, mirrored: np.ndarray, centre: PeriodicPoint, way) -> np.ndarray:
    """How far K(x) lies ahead of x round the island, the way the branch runs: in angle about the
    origin, each measured from the island's centre (an island spans at most half a turn, so
    no wrap between them). The island's span at the start saddle, zero on Fix(K), negative
    beyond."""
    return np.sign(way) * (wrap(polar(mirrored)[1] - centre.angle) - wrap(polar(xy)[1] - centre.angle))


def symmetric_half(mirror: Callable[[np.ndarray], np.ndarray], centre: PeriodicPoint, side: str, half: np.ndarray,
                   width: float) -> Separatrix:  # fmt: skip
    """The whole branch from its first half: up to where it crosses Fix(K), then K of that part
    in reverse order (K maps the start saddle's unstable branch onto the target's stable one,
    which the unstable branch follows to within the separatrices' splitting)."""
    half = resample(half, RESAMPLE)
    mirrored = mirror(half)
    way = wrap(polar(half[-1])[1] - centre.angle) - wrap(polar(half[0])[1] - centre.angle)
    behind = np.flatnonzero(~(lead(half, mirrored, centre, way) > 0))
    if behind.size == 0 or behind[0] == 0:
        raise EplabError(f"the traced {side} separatrix does not cross the reversor's fixed line")
    c = int(behind[0])
    t, gap = half[min(c + 1, len(half) - 1)] - half[c - 1], mirrored[c] - half[c]
    join = abs(t[0] * gap[1] - t[1] * gap[0]) / np.hypot(*t) / width  # across the branch
    return Separatrix(side, np.concatenate([half[:c], mirrored[:c][::-1]]), float(join))  # each side of Fix(K)


def radial_width(outer: np.ndarray, inner: np.ndarray, centre: float) -> tuple[float, bool]:
    """max over theta of r_o - r_i on the angles both branches cover, at every angle either
    branch has a point; and whether each branch is single-valued in theta (monotone along the
    branch), as r(theta) must be."""
    curves = []
    monotone = True
    for pts in (outer, inner):
        r, theta = polar(pts)
        theta = wrap(theta - centre)
        # monotone up to jitter: never back by more than 1e-3 of the branch's angular extent
        forward = np.sign(theta[-1] - theta[0]) * theta
        monotone &= bool(np.all(np.maximum.accumulate(forward) - forward <= 1e-3 * np.ptp(theta)))
        order = np.argsort(theta)
        curves.append((theta[order], r[order]))
    lo = max(curves[0][0][0], curves[1][0][0])
    hi = min(curves[0][0][-1], curves[1][0][-1])
    if not hi > lo:
        return float("nan"), False
    theta = np.concatenate([c[0] for c in curves])
    theta = theta[(theta >= lo) & (theta <= hi)]
    d = np.interp(theta, *curves[0]) - np.interp(theta, *curves[1])
    return float(d.max()), monotone


def resample(points: np.ndarray, n: int) -> np.ndarray:
    """n points evenly spaced in arc length along a branch (its P^q images crowd at the saddles)."""
    if len(points) <= n:
        return points
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    return points[np.unique(np.searchsorted(s, np.linspace(0.0, s[-1], n)).clip(0, len(points) - 1))]


def resonance_domain(P: SectionMap, resonance: Resonance, scan_returns: int = 1000, k_max: int = 1 << 16,
                     progress: Callable[[float], None] | None = None) -> ResonanceDomain:  # fmt: skip
    """Measure d_eps for one (resonance, eps, dt): twist, chain, separatrices, widths, check;
    `progress` is told the fraction done (CHAIN_DONE, then the trace up to TRACE_DONE)."""
    progress = progress or (lambda fraction: None)
    r_max = float(np.sqrt(2 * P.energy / P.model.frequencies[1]))
    twist = locate_resonance(P, resonance, r_max, scan_returns, exclude=0.1 * r_max)
    chain = find_chain(P, resonance, twist, r_max, k_max=k_max)
    d_check = pendulum_width(resonance, chain.libration, twist.slope)
    flags: list[str] = []
    if 1.5 * d_check > twist.excluded:  # the chain reached into the twist fit: refit outside it
        try:
            twist = locate_resonance(P, resonance, r_max, scan_returns, 1.5 * d_check, twist.radii, twist.detuning)
        except EplabError:  # too wide to fit outside: keep the twist fitted across it, and say so
            flags.append("twist fitted inside the chain's band")
        else:
            chain = find_chain(P, resonance, twist, r_max, k_max=k_max)
            d_check = pendulum_width(resonance, chain.libration, twist.slope)
    # the island of an elliptic point on a reversor's fixed set, between its two neighbouring saddles
    centre, family, shift = island_reversor(P, chain)
    saddles = island_saddles(centre, chain.hyperbolic)
    if not saddles:
        raise EplabError(f"{resonance}: the saddles do not alternate with the elliptic points")
    before, after = saddles
    a, b = (before, after) if twist.slope > 0 else (after, before)
    mirror = lambda xy: reflect(P, family, xy, shift)  # K
    progress(CHAIN_DONE)
    traced = lambda fraction: progress((1 - fraction) * CHAIN_DONE + fraction * TRACE_DONE)
    halves = trace_branches(P, chain, centre, [(a, b), (b, a)], ["outer", "inner"], d_check, mirror, progress=traced)
    outer, inner = (symmetric_half(mirror, centre, side, h, d_check) for side, h in zip(["outer", "inner"], halves))
    widths = []
    separatrices = []
    branches = [resample(s.points, RESAMPLE) for s in (outer, inner)]  # mapping every P^q image costs seconds
    for o, i in zip(images(P, resonance, branches[0]), images(P, resonance, branches[1])):
        o, i = o[np.isfinite(o).all(axis=1)], i[np.isfinite(i).all(axis=1)]
        middle = float(polar(np.mean(np.concatenate([o, i]), axis=0))[1])
        d, monotone = radial_width(o, i, middle)
        widths.append(d)
        separatrices += [Separatrix("outer", o, outer.join), Separatrix("inner", i, inner.join)]
        if not monotone and "r(theta) not single-valued" not in flags:
            flags.append("r(theta) not single-valued")
    d_eps = float(np.nanmax(widths))
    if not d_eps > 0:  # 2:3 and 2:7 at e^-1.7 gave -0.021 and -1.6e-4
        raise EplabError(
            f"{resonance}: the traced separatrices bound no island (max r_o - r_i = {d_eps:.3g}): "
            "the outer branch runs inside the inner one"
        )
    for s in (outer, inner):
        if s.join > FLAGGED_JOIN:
            flags.append(f"{s.side} separatrix meets its reflection {s.join:.2g} widths off")
    if abs(d_check - d_eps) > CHECK_TOLERANCE * d_eps:
        flags.append(f"pendulum width differs by {100 * (d_check / d_eps - 1):+.1f}%")
    return ResonanceDomain(resonance, P.model.eps, P.energy, P.dt, chain, centre, separatrices, widths, d_eps, d_check, flags)
