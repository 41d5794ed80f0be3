"""Symmetric periodic orbits, by shooting along the fixed sets of the reversors.

The flow is reversible under R1: (Z, Phi, P_z, P_phi, t) -> (Z, Phi, -P_z, -P_phi, -t) and
R2: (Z, -Phi, -P_z, P_phi, -t). A periodic orbit symmetric under R meets Fix(R) twice, half a
period apart. On H = E0, Fix(R1) is the curve P_z = P_phi = 0, (Z, Phi) = rho (cos a, sin a),
and Fix(R2) the curve Phi = P_z = 0, (Z, P_phi) = rho (cos a, sin a). From x0(a) the orbit is
on Fix(R) again at time tau where G(a, tau) = (P_z, P_phi) (R1), or (P_z, Phi) (R2), vanishes:
two equations in (a, tau), solved by Newton from the sign changes of G's second part, read at
the zero of P_z nearest T / 2, along a grid of a. Each evaluation integrates half a period,
whatever the resonance's libration, so no P^(k q) enters. Conditioning comes from the twist,
not from the small resonant term: along Fix(R) the return misses by the twist times the
distance from the chain, and symmetry makes the other condition hold by itself.

On Sigma the reversors act as the involutions J = U R of the section map: R, then the flow
to the next upward crossing of Z = 0 (R maps Sigma's P_z > 0 to P_z < 0). J P J = P^-1, and so
is every P^j J; the fixed sets of J and P J hold one point of each symmetric orbit.

SI is a symmetric composition of flows that R1 and R2 each reverse, so it keeps both reversors
and its symmetric orbits are exactly periodic; the returns are located on partial steps, which
puts the same orbit found on Fix(R1) and on Fix(R2) about 4e-7 apart at dt = 0.025.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eplab.analysis.section_map import SectionMap
from eplab.integration import Probe, integrate_ensemble
from eplab.pendulum import Resonance

# each family: the fixed set's two free coordinates, and the one that vanishes at tau with P_z
FAMILIES = {"R1": ((0, 1), 3), "R2": ((0, 3), 1)}
SIGNS = {"R1": (1.0, 1.0, -1.0, -1.0), "R2": (1.0, -1.0, -1.0, 1.0)}  # R on (Z, Phi, P_z, P_phi)
GRID = 240  # starts along each fixed set, a in (0, pi): the other half is the image under T
SCAN = 801  # times across [0.3, 0.7] T at which the scan reads P_z
NEWTON_ITERATIONS = 12
ANGLE_STEP = 1e-7  # forward difference in a
TIME_STEP = 1e-6  # central difference in tau
TOLERANCE = 1e-12  # |G| of a symmetric orbit


@dataclass(frozen=True)
class SymmetricOrbit:
    family: str  # R1 | R2
    start: np.ndarray  # (4,): on Fix(R) and H = E0
    half_period: float
    residual: float  # |G| at the solution
    points: np.ndarray  # (q, 2): its returns to Sigma over one period


def on_fixed_set(P: SectionMap, family: str, a: np.ndarray) -> np.ndarray:
    """States on Fix(R) and H = E0 in the directions a: rho by bisection from the first radius
    of a coarse scan where H exceeds E0."""
    slots, _ = FAMILIES[family]
    a = np.asarray(a, dtype=float)
    direction = np.stack([np.cos(a), np.sin(a)], axis=-1)

    def states(rho):  # rho: one radius per direction, or per direction at each of several radii
        X = np.zeros((rho.size, 4))
        X[:, slots] = rho[:, None] * np.tile(direction, (rho.size // a.size, 1))
        return X

    def excess(rho):
        return P.model.energy(states(rho)) - P.energy

    reach = 3.0 * np.sqrt(2.0 * P.energy / P.model.frequencies.min())
    scan = np.linspace(0.0, reach, 257)[1:]
    above = (excess(np.repeat(scan, a.size)) > 0).reshape(scan.size, a.size)  # (scan, a), in one evaluation
    first = np.where(above.any(axis=0), above.argmax(axis=0), -1)
    lo, hi = np.where(first > 0, scan[first - 1], np.nan), np.where(first >= 0, scan[first], np.nan)
    lo = np.where(first == 0, 0.0, lo)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        up = excess(mid) > 0
        lo, hi = np.where(up, lo, mid), np.where(up, mid, hi)
    return states(0.5 * (lo + hi))


def reflect(P: SectionMap, family: str, xy: np.ndarray, shift: int = 0) -> np.ndarray:
    """P^shift J of points of Sigma, J = U R the section map's reversor of the family (NaN where
    an orbit leaves the level)."""
    states = P.lift(xy) * np.array(SIGNS[family])
    points, ok = P.advance(states, 1 + shift, stride=1 + shift)
    out = points[:, -1, :]
    out[~ok] = np.nan
    return out


def sampled(P: SectionMap, X0: np.ndarray, times: np.ndarray) -> np.ndarray:
    """States (orbits, times, 4) of the orbits from X0 at the given sorted times."""
    t_end = P.dt * np.ceil(times[-1] / P.dt + 1.0)
    orbits = integrate_ensemble(P.model, P.method, np.asarray(X0), t_end, dt=P.dt,
                                probe=Probe("none", bins=1, tail=0.0, samples=np.asarray(times)))  # fmt: skip
    return np.stack([tr.sampled for tr in orbits])


def brackets(P: SectionMap, family: str, period: float) -> list[tuple[float, float]]:
    """(a, tau) guesses between neighbouring starts whose G's second part changes sign."""
    _, other = FAMILIES[family]
    a = np.linspace(0.0, np.pi, GRID + 2)[1:-1]
    times = np.linspace(0.3, 0.7, SCAN) * period
    S = sampled(P, on_fixed_set(P, family, a), times)
    tau, F = np.full(a.size, np.nan), np.full(a.size, np.nan)
    for i, s in enumerate(S):
        pz = s[:, 2]
        change = np.flatnonzero(np.isfinite(pz[:-1]) & (np.sign(pz[:-1]) != np.sign(pz[1:])))
        if change.size:
            j = change[np.argmin(np.abs(times[change] - 0.5 * period))]
            u = pz[j] / (pz[j] - pz[j + 1])
            tau[i] = times[j] + u * (times[j + 1] - times[j])
            F[i] = s[j, other] + u * (s[j + 1, other] - s[j, other])
    i = np.flatnonzero(np.isfinite(F[:-1] * F[1:]) & (F[:-1] * F[1:] <= 0)
                       & (np.abs(tau[1:] - tau[:-1]) < 0.02 * period))  # fmt: skip
    u = F[i] / np.where(F[i] != F[i + 1], F[i] - F[i + 1], 1.0)
    return [(float(a[j] + w * (a[j + 1] - a[j])), float(tau[j] + w * (tau[j + 1] - tau[j]))) for j, w in zip(i, u)]


def shoot(P: SectionMap, family: str, a: float, tau: float) -> tuple[float, float, float]:
    """Newton on G(a, tau) = 0; returns (a, tau, |G|)."""
    _, other = FAMILIES[family]
    cols = [2, other]
    residual = np.inf
    for _ in range(NEWTON_ITERATIONS):
        X0 = on_fixed_set(P, family, np.array([a, a + ANGLE_STEP]))
        s = sampled(P, X0, np.array([tau - TIME_STEP, tau, tau + TIME_STEP]))
        G = s[0, 1, cols]
        residual = float(np.max(np.abs(G)))
        if not np.isfinite(residual) or residual < TOLERANCE:
            break
        J = np.column_stack([(s[1, 1, cols] - G) / ANGLE_STEP, (s[0, 2, cols] - s[0, 0, cols]) / (2 * TIME_STEP)])
        if not np.isfinite(J).all() or np.linalg.det(J) == 0:
            return a, tau, np.inf
        da, dtau = np.linalg.solve(J, -G)
        a, tau = a + da, tau + dtau
        if not tau > TIME_STEP:  # Newton ran off to a time before the start
            return a, tau, np.inf
    return a, tau, residual


def returns(P: SectionMap, start: np.ndarray, q: int) -> tuple[np.ndarray, float, float] | None:
    """The orbit's first q returns to Sigma from start, how far P^q misses the first and how
    near the nearest P^j, 0 < j < q, comes (both relative to its radius); None if it leaves."""
    points, ok = P.advance(start[None].copy(), q + 1)
    if not ok[0]:
        return None
    points = points[0]
    scale = np.hypot(*points[0])
    nearest = min((np.hypot(*(points[j] - points[0])) for j in range(1, q)), default=np.inf)
    return points[:q], float(np.hypot(*(points[q] - points[0])) / scale), float(nearest / scale)


def symmetric_orbits(P: SectionMap, resonance: Resonance) -> list[SymmetricOrbit]:
    """Every orbit symmetric under R1 or R2 that returns to its fixed set after about half the
    resonance's period T = 2 pi m / w_z and crosses Sigma q times a period, q its least period
    on Sigma. The chain's elliptic and hyperbolic orbits are among them (with, say, the orbits
    of other chains of the same period)."""
    q = resonance.period
    period = 2 * np.pi * resonance.m / P.model.frequencies[0]
    out = []
    for family in FAMILIES:
        for a, tau in brackets(P, family, period):
            a, tau, residual = shoot(P, family, a, tau)
            if not residual < 1e3 * TOLERANCE or not 0.3 * period < tau < 0.7 * period:
                continue
            start = on_fixed_set(P, family, np.array([a]))[0]
            found = returns(P, start, q)
            if found is not None and found[1] < 1e-5 and found[2] > 1e-3:  # closes, least period q
                out.append(SymmetricOrbit(family, start, tau, residual, found[0]))
    return out
