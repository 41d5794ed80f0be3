"""The stepwise precession of the resonant swinging spring (Holm & Lynch, "Stepwise precession
of the resonant swinging spring", SIAM J. Appl. Dyn. Syst. 1 (2002) 44).

A spring H = |p|^2/2 + V(x, y, z), hanging on the axis x = y = 0 (z downward, as
eplab.models.swinging_spring), is near its equilibrium three oscillators, the swing in x and y
at w and the spring at 2 w at its 2:1 resonance, coupled at cubic order by
(lam / 2) (x^2 + y^2) zeta, zeta the spring's stretch and lam = d^3V / dx^2 dz. In each
oscillator's complex amplitude alpha = (W q + i p) / sqrt(2 W), |alpha|^2 its action and W its
frequency, and in the swing's circular modes a_+- = (alpha_x -+ i alpha_y) / sqrt 2, the
average of the coupling over the fast phases is the three-wave Hamiltonian

    H_bar = kappa (a_+* a_-* c + c.c.),    kappa = lam / (4 w^(3/2)),

c the spring's amplitude. Its flow keeps H_bar, N = |a_+|^2 + |a_-|^2 + 2 |c|^2 and the
angular momentum about the vertical, J = |a_+|^2 - |a_-|^2. The spring's action Z = |c|^2
obeys (dZ/dt)^2 = P(Z) = kappa^2 Z ((N - 2 Z)^2 - J^2) - H_bar^2: it swings between the two
lowest roots Z1 < Z2 of P with period T = 2 int dZ / sqrt P. The swing plane's azimuth
phi = (arg a_- - arg a_+) / 2 turns at dphi/dt = -H_bar J / ((N - 2 Z)^2 - J^2), fast while
the energy is in the spring (Z near Z2) and hardly while it swings: it advances in steps,
by 2 int (dphi/dt) dZ / sqrt P in each period of Z.

With Z = Z1 + (Z2 - Z1) sin^2 u both integrals have smooth integrands on [0, pi/2]:
dZ / sqrt P = du / (kappa sqrt(Z3 - Z)). The averaging is first order: an orbit of amplitude
A departs from these predictions by O(A), relative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from eplab.errors import EplabError

if TYPE_CHECKING:
    from eplab.system import System

RESONANCE_TOLERANCE = 1e-9  # relative, of w_z / w = 2: the shipped spring's is exact to round-off


def _value(expression) -> float:
    return float(expression.evalf())


@dataclass(frozen=True)
class Spring:
    """A swinging spring's oscillators at its hanging equilibrium, derived from its H."""

    name: str
    w: float  # the swing's frequency; the spring's is 2 w
    lam: float  # d^3V / dx^2 dz at the equilibrium
    hanging: float  # the equilibrium's z

    @property
    def kappa(self) -> float:
        return self.lam / (4.0 * self.w**1.5)

    @classmethod
    def of(cls, system: System) -> Spring:
        """The spring of a 3-degree-of-freedom H = |p|^2/2 + V(q), refused in one line if it
        is none or not at its 2:1 resonance."""
        import sympy as sp

        if system.degrees != 3:
            raise EplabError(f"{system.name} has {system.degrees} degrees of freedom; a swinging spring has 3")
        H = system.hamiltonian.subs(dict(system.parameters))
        x, y, z = system.q
        V = H.subs({p: 0 for p in system.p})
        if sp.simplify(H - V - sum(p**2 for p in system.p) / 2) != 0:
            raise EplabError(f"{system.name} is not |p|^2/2 + V(q): its precession is a swinging spring's")
        down = sp.Symbol("z", positive=True)  # hanging below the pivot: z > 0 downward
        axis = V.subs({x: 0, y: 0}).subs(z, down)
        roots = [r for r in sp.solve(sp.diff(axis, down), down) if r.is_real and _value(sp.diff(axis, down, 2)
                                                                                          .subs(down, r)) > 0]  # fmt: skip
        if len(roots) != 1:
            raise EplabError(f"{system.name} has no single hanging equilibrium on the axis x = y = 0, z > 0")
        at = {x: 0, y: 0, z: roots[0]}
        second = {k: _value(sp.diff(V, *k).subs(at)) for k in ((x, x), (y, y), (z, z), (x, y), (x, z), (y, z))}
        wx2, wy2, wz2 = second[x, x], second[y, y], second[z, z]
        lam, lam_y = (_value(sp.diff(V, a, a, z).subs(at)) for a in (x, y))
        slopes = [_value(sp.diff(V, a).subs(at)) for a in (x, y)]
        if not (wx2 > 0 and math.isclose(wx2, wy2, rel_tol=1e-12) and math.isclose(lam, lam_y, rel_tol=1e-12)
                and max(map(abs, (*slopes, second[x, y], second[x, z], second[y, z]))) <= 1e-12 * wz2):  # fmt: skip
            raise EplabError(f"{system.name} is no spring symmetric about its vertical at its equilibrium")
        ratio = math.sqrt(wz2 / wx2)
        if abs(ratio / 2 - 1) > RESONANCE_TOLERANCE:
            raise EplabError(f"{system.name} is not at the 2:1 resonance: its spring's frequency is {ratio:.9g} "
                             "times its swing's")  # fmt: skip
        return cls(system.name, math.sqrt(wx2), lam, _value(roots[0]))

    def amplitudes(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """a_+, a_-, c of states (n, 6) laid out (x, y, z, p_x, p_y, p_z)."""
        x, y, z, px, py, pz = np.atleast_2d(states).T
        w = self.w
        alpha_x, alpha_y = (w * x + 1j * px) / math.sqrt(2 * w), (w * y + 1j * py) / math.sqrt(2 * w)
        c = (2 * w * (z - self.hanging) + 1j * pz) / math.sqrt(4 * w)
        return (alpha_x - 1j * alpha_y) / math.sqrt(2), (alpha_x + 1j * alpha_y) / math.sqrt(2), c

    def azimuth(self, states: np.ndarray) -> np.ndarray:
        """The swing plane's azimuth phi, continued through its turns (states in time order)."""
        plus, minus, _ = self.amplitudes(states)
        return np.unwrap(np.angle(minus) - np.angle(plus)) / 2

    def springing(self, states: np.ndarray) -> np.ndarray:
        """The spring's action Z = |c|^2."""
        return np.abs(self.amplitudes(states)[2]) ** 2


@dataclass(frozen=True)
class Modulation:
    """The three-wave prediction for one orbit: its invariants, the roots of P, T and the step."""

    kappa: float
    N: float
    J: float
    H_bar: float
    roots: tuple[float, float, float]  # Z1 < Z2 < Z3

    @classmethod
    def of(cls, spring: Spring, state) -> Modulation:
        plus, minus, c = (complex(a[0]) for a in spring.amplitudes(np.asarray(state, dtype=float)))
        k = spring.kappa
        N = abs(plus) ** 2 + abs(minus) ** 2 + 2 * abs(c) ** 2
        J = abs(plus) ** 2 - abs(minus) ** 2
        H_bar = 2 * k * (plus.conjugate() * minus.conjugate() * c).real
        # P(Z) = 4 k^2 Z^3 - 4 k^2 N Z^2 + k^2 (N^2 - J^2) Z - H_bar^2
        roots = np.roots([4 * k**2, -4 * k**2 * N, k**2 * (N**2 - J**2), -(H_bar**2)])
        if N == 0 or np.max(np.abs(roots.imag)) > 1e-9 * N:
            raise EplabError("the start is the equilibrium itself: no oscillation to modulate")
        Z1, Z2, Z3 = np.sort(roots.real)
        return cls(k, N, J, H_bar, (float(Z1), float(Z2), float(Z3)))

    def Z(self, u):
        Z1, Z2, _ = self.roots
        return Z1 + (Z2 - Z1) * np.sin(u) ** 2

    def turning(self, Z):
        """dphi/dt at the spring's action Z."""
        return -self.H_bar * self.J / ((self.N - 2 * Z) ** 2 - self.J**2)

    def _over_a_period(self, f) -> float:
        """int f(Z) dt over one period of Z, by Z = Z1 + (Z2 - Z1) sin^2 u."""
        from scipy import integrate  # scipy's submodules load when used: not on every command's import

        Z3 = self.roots[2]
        value, _ = integrate.quad(lambda u: f(self.Z(u)) / math.sqrt(Z3 - self.Z(u)), 0.0, math.pi / 2,
                                  epsabs=0.0, epsrel=1e-12)  # fmt: skip
        return 2 * value / self.kappa

    @property
    def period(self) -> float:
        return self._over_a_period(lambda Z: 1.0)

    @property
    def step(self) -> float:
        """The azimuth's advance in one period of Z (radians)."""
        return self._over_a_period(self.turning)


@dataclass(frozen=True)
class Measured:
    """Period and step read off an orbit: the means over `periods` whole periods of Z."""

    period: float
    step: float
    periods: int


def measure(spring: Spring, t: np.ndarray, states: np.ndarray) -> Measured:
    """The period of the spring's action Z and the azimuth's step per period, read from states at
    evenly spaced times t. Z and phi are averaged over one swing period 2 pi / w, which removes
    the fast oscillations about the slow modulation; the steps are read between Z's minima, where
    the plane hardly turns, each minimum placed by a parabola through its three samples."""
    from scipy import ndimage, signal

    dt = float(t[1] - t[0])
    width = max(1, round(2 * math.pi / spring.w / dt))
    Z, phi = (ndimage.uniform_filter1d(v, width, mode="nearest") for v in (spring.springing(states),
                                                                           spring.azimuth(states)))  # fmt: skip
    inner = slice(width, len(Z) - width)  # the average is lopsided near the ends
    lows, _ = signal.find_peaks(-Z[inner], prominence=0.5 * (np.max(Z[inner]) - np.min(Z[inner])))
    lows = lows + width
    if len(lows) < 2:
        raise EplabError(f"the run holds {len(lows)} minima of the spring's action and needs two or more: "
                         "a longer t_end")  # fmt: skip
    left, mid, right = Z[lows - 1], Z[lows], Z[lows + 1]
    shift = 0.5 * (left - right) / (left - 2 * mid + right)  # the parabola's vertex, in samples
    t_low = t[lows] + shift * dt
    phi_low = np.interp(t_low, t, phi)
    return Measured(float(np.mean(np.diff(t_low))), float(np.mean(np.diff(phi_low))), len(lows) - 1)
