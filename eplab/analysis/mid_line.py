"""A chain's mid-line on Sigma, and section points unrolled about it.

In polar coordinates (theta, r) of (Phi, P_phi) the invariant curves near a chain are bent far
more than its islands are wide (3:1 at eps = 0.05: r varies by 0.068 sin 2 theta around a chain
about 3e-3 wide), so a zoom in (Phi, P_phi) shows them as nearly straight strokes. Fitted to the
regular orbits around the chain,

    r = r0 + H0(theta) + h (1 + H1(theta)),

with H0 and H1 Fourier series in theta, the level h labels the invariant curves: each regular
orbit is a line of constant h, and the chain's islands are eyes between them. A regular orbit
is one that visits every angle; an island's orbit does not, and is left out of the fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eplab.errors import EplabError

HARMONICS = 6  # the bend is in even harmonics: 6.8e-2, 1.1e-3, 5e-5 for 2, 4, 6 theta (3:1, eps = 0.05)
ANGLE_BINS = 36  # a regular orbit has points in each of these bins of theta


def polar(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.arctan2(xy[:, 1], xy[:, 0]), np.hypot(xy[:, 0], xy[:, 1])


def harmonics(theta: np.ndarray) -> np.ndarray:
    """cos theta, sin theta, ..., cos K theta, sin K theta as columns."""
    k = np.arange(1, HARMONICS + 1)
    angles = theta[:, None] * k[None, :]
    return np.stack([np.cos(angles), np.sin(angles)], axis=2).reshape(len(theta), 2 * HARMONICS)


def regular(theta: np.ndarray) -> bool:
    return bool(np.histogram(theta, ANGLE_BINS, (-np.pi, np.pi))[0].min() > 0)


@dataclass(frozen=True)
class MidLine:
    r0: float
    shape: np.ndarray  # H0's coefficients, in the columns of `harmonics`
    stretch: np.ndarray  # H1's
    orbits: tuple[int, ...]  # the regular orbits it was fitted to

    def level(self, xy: np.ndarray) -> np.ndarray:
        """h of points (Phi, P_phi)."""
        theta, r = polar(np.asarray(xy, dtype=float).reshape(-1, 2))
        basis = harmonics(theta)
        return (r - self.r0 - basis @ self.shape) / (1.0 + basis @ self.stretch)

    def unrolled(self, xy: np.ndarray) -> np.ndarray:
        """Points (Phi, P_phi) as (theta, h)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.column_stack([polar(xy)[0], self.level(xy)])


def mid_line(xy: np.ndarray, orbit: np.ndarray) -> MidLine:
    """The mid-line fitted to the regular orbits among the points xy (orbit: each point's).

    Two linear least-squares fits: r = r_k + H0(theta) with an r_k per orbit gives each orbit's
    level h_k = r_k - r0 (r0 their mean), then r - r0 - h_k = H0 + h_k H1 gives H1 as well.
    """
    theta, r = polar(np.asarray(xy, dtype=float))
    orbits = [k for k in np.unique(orbit) if regular(theta[orbit == k])]
    if len(orbits) < 2:
        raise EplabError(f"{len(orbits)} regular orbit(s) near the chain: the mid-line needs two that visit every angle")
    mine = np.isin(orbit, orbits)
    theta, r, which = theta[mine], r[mine], np.searchsorted(orbits, orbit[mine])
    basis = harmonics(theta)
    first, *_ = np.linalg.lstsq(np.column_stack([np.eye(len(orbits))[which], basis]), r, rcond=None)
    r0 = float(first[: len(orbits)].mean())
    h = first[: len(orbits)][which] - r0
    second, *_ = np.linalg.lstsq(np.column_stack([basis, h[:, None] * basis]), r - r0 - h, rcond=None)
    return MidLine(r0, second[: 2 * HARMONICS], second[2 * HARMONICS :], tuple(int(k) for k in orbits))
