"""Symmetric periodic orbits of a system of eplab.model, by shooting along a reversor's fixed set.

A reversor R (a sign flip S of the coordinates with H(S x) = H(x), reversing time; see
System.reversors) has the fixed set Fix(R) = {x : S x = x}: the coordinates S flips are zero
there. An orbit that starts on Fix(R) and meets it again at time tau is periodic, of period
2 tau, and symmetric under R. For two degrees of freedom, Fix(R) on H = E0 is a curve: its two
free coordinates are rho (cos a, sin a), rho solved from H = E0 by bisection. Along a grid of a,
the orbit is sampled to t_max; where the first flipped coordinate changes sign, the second's
value there is G(a); a sign change of G between neighbouring a at the same return brackets a
symmetric orbit, which Newton's method on (a, tau) then solves, G and the first coordinate
both zero at tau.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eplab.errors import EplabError

NEWTON_ITERATIONS = 12
STEP = 1e-7  # forward differences in a and tau
TOLERANCE = 1e-11


@dataclass(frozen=True)
class SymmetricOrbit:
    reversor: tuple[int, ...]
    start: np.ndarray  # on Fix(R) and H = E0
    half_period: float
    residual: float  # max |flipped coordinate| at the half period
    angle: float  # a on Fix(R)


def _free(reversor) -> tuple[list[int], list[int]]:
    kept = [k for k, s in enumerate(reversor) if s > 0]
    flipped = [k for k, s in enumerate(reversor) if s < 0]
    return kept, flipped


def on_fixed_set(system, reversor, energy: float, a: np.ndarray, rho_max: float = 10.0) -> np.ndarray:
    """States on Fix(R) and H = energy in the directions a of its two free coordinates; NaN rows
    where the level has no point along a within rho_max."""
    kept, _ = _free(reversor)
    if len(kept) != 2:
        raise EplabError(f"Fix(R) of {reversor} has {len(kept)} free coordinates: shooting takes two degrees of freedom")
    a = np.atleast_1d(np.asarray(a, dtype=float))

    def states(rho):
        X = np.zeros((len(a), system.dimension))
        X[:, kept[0]], X[:, kept[1]] = rho * np.cos(a), rho * np.sin(a)
        return X

    h0 = system.energy(states(np.zeros(len(a))))
    if np.any(h0 >= energy):
        raise EplabError(f"the origin of Fix(R) lies on or above H = {energy:g}")
    radii = np.geomspace(1e-3, rho_max, 400)
    values = np.array([system.energy(states(np.full(len(a), r))) for r in radii])  # (radii, angles)
    above = values >= energy
    first = np.argmax(above, axis=0)
    lo = np.where(first > 0, radii[np.maximum(first - 1, 0)], np.nan)
    hi = np.where(above.any(axis=0) & (first > 0), radii[first], np.nan)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        up = system.energy(states(np.nan_to_num(mid))) >= energy
        hi, lo = np.where(up, mid, hi), np.where(up, lo, mid)
    return states(0.5 * (lo + hi))


def symmetric_orbits(system, method, energy: float, reversor, *, t_max: float, dt: float | None = None,
                     rtol: float = 1e-13, atol: float = 1e-13, angles: int = 180, samples: int = 4000) -> list[SymmetricOrbit]:  # fmt: skip
    """The symmetric periodic orbits through Fix(R) on H = energy with half periods below t_max,
    each once (the first return of its start to Fix(R))."""
    from eplab.api import integrate

    _, flipped = _free(reversor)
    if tuple(reversor) not in system.reversors:
        raise EplabError(f"{tuple(reversor)} is no reversor of {system.name}; it has {system.reversors}")
    options = {"dt": dt} if dt is not None else {"rtol": rtol, "atol": atol}
    a = np.linspace(0.0, 2 * np.pi, angles, endpoint=False)
    X0 = on_fixed_set(system, reversor, energy, a)
    inside = np.all(np.isfinite(X0), axis=1)
    times = np.linspace(0.0, t_max, samples + 1)[1:]
    if dt is not None:
        times = np.round(times / dt) * dt
    orbits = integrate(method, X0[inside], t_max, model=system, times=list(np.unique(times)), **options)

    def residual(angle, tau):
        x0 = on_fixed_set(system, reversor, energy, [angle])[0]
        x = integrate(method, x0, tau, model=system, **options).final
        return x[flipped], x0

    found: list[SymmetricOrbit] = []
    # the first return read off either flipped coordinate: one of them may vanish all along an orbit
    # (the Henon-Heiles oscillation on x = p_x = 0)
    for first, second in (flipped, flipped[::-1]):
        G, T = np.full(angles, np.nan), np.full(angles, np.nan)  # `second` at `first`'s first sign change
        for i, orbit in zip(np.flatnonzero(inside), orbits):
            z = orbit.states[:, first]
            change = np.flatnonzero(np.sign(z[:-1]) * np.sign(z[1:]) < 0)
            if change.size:
                c = change[0]
                u = z[c] / (z[c] - z[c + 1])
                T[i] = orbit.times[c] + u * (orbit.times[c + 1] - orbit.times[c])
                G[i] = orbit.states[c, second] + u * (orbit.states[c + 1, second] - orbit.states[c, second])
        for i in range(angles):
            k = (i + 1) % angles
            if not (np.isfinite(G[i]) and np.isfinite(G[k]) and G[i] * G[k] < 0):
                continue
            w = G[i] / (G[i] - G[k])
            angle, tau = a[i] + w * (2 * np.pi / angles), T[i] + w * (T[k] - T[i])
            for _ in range(NEWTON_ITERATIONS):
                if not 0 < tau < t_max:
                    break
                F, x0 = residual(angle, tau)
                if np.max(np.abs(F)) < TOLERANCE:
                    break
                J = np.column_stack([(residual(angle + STEP, tau)[0] - F) / STEP,
                                     (residual(angle, tau + STEP)[0] - F) / STEP])  # fmt: skip
                try:
                    angle, tau = np.array([angle, tau]) - np.linalg.solve(J, F)
                except np.linalg.LinAlgError:
                    break
            F, x0 = residual(angle, tau) if 0 < tau < t_max else (np.array([np.inf]), None)
            known = any(abs((angle - o.angle + np.pi) % (2 * np.pi) - np.pi) < 1e-6 and abs(tau - o.half_period) < 1e-6
                        for o in found)  # fmt: skip
            if np.max(np.abs(F)) < 1e3 * TOLERANCE and not known:
                found.append(SymmetricOrbit(tuple(reversor), x0, float(tau), float(np.max(np.abs(F))),
                                            float(angle % (2 * np.pi))))  # fmt: skip
    return found
