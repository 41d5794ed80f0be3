"""The swing about the normal mode, and which parametric resonances it has.

On the normal mode (phi = p_phi = 0) the spring oscillates exactly harmonically, r = 1 + z =
1 + a cos(w_z t). In Cartesian coordinates about the pivot the potential is an isotropic
oscillator of frequency w_z plus the central term -w_z^2 rho |q|, rho = 1 - (w_phi / w_z)^2,
so a small swing v across the normal mode obeys, in the spring's time tau = w_z t,

    v'' + (1 - rho / (1 + a cos tau)) v = 0,   i.e.   (1 + a cos tau) v'' + (1 + a cos tau - rho) v = 0,

an equation of Ince's type (Magnus & Winkler, Hill's Equation, 1966, ch. 7), whose instability
intervals close (coexistence) all but finitely many. The j-th interval, near w_phi / w_z = j / 2,
is the parametric resonance j w_z = 2 w_phi: the resonances m:n whose resonant monomial is
Z^k Phi^2 (m = 2, and m = 1 through Z^(2n) Phi^2). Where it is closed, the resonant term linear
in the swing's action vanishes at every order in a, and the coupling begins with its square.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

SCAN = 41  # ratios w_phi / w_z across the j-th interval's neighbourhood


def swing_traces(ratios, a: float) -> np.ndarray:
    """tr of the swing's monodromy over one spring period, at each w_phi / w_z in ratios and
    amplitude a: the fundamental solutions of every ratio integrated as one system."""
    rho = 1.0 - np.asarray(ratios, dtype=float) ** 2

    def field(tau, y):
        v, dv, w, dw = y.reshape(4, -1)
        k = 1.0 - rho / (1.0 + a * np.cos(tau))
        return np.concatenate([dv, -k * v, dw, -k * w])

    start = np.repeat([1.0, 0.0, 0.0, 1.0], rho.size)
    y = solve_ivp(field, (0.0, 2 * np.pi), start, method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1].reshape(4, -1)
    return y[0] + y[3]


def swing_trace(ratio: float, a: float) -> float:
    """tr of the swing's monodromy over one spring period, at w_phi / w_z = ratio and amplitude a."""
    return float(swing_traces([ratio], a)[0])


def instability(j: int, a: float, span: float = 0.05) -> float:
    """The largest |tr| - 2 over ratios within span of the j-th interval's centre: positive where the
    interval is open (the swing grows), zero to round-off where it is closed."""
    sign = 1.0 if j % 2 == 0 else -1.0  # the j-th interval has multipliers (-1)^j
    # its centre: the mean of 1 - rho / (1 + a cos tau) is 1 - rho / sqrt(1 - a^2) = (j / 2)^2
    centre = np.sqrt(max(0.0, 1.0 - (1.0 - (j / 2) ** 2) * np.sqrt(1.0 - a * a)))
    ratios = np.linspace(centre - span, centre + span, SCAN)
    excess = sign * swing_traces(ratios, a) - 2.0
    i = int(np.clip(np.argmax(excess), 1, SCAN - 2))
    best = minimize_scalar(lambda r: -(sign * swing_trace(r, a) - 2.0), bracket=tuple(ratios[i - 1 : i + 2]), tol=1e-12)
    return float(max(-best.fun, excess.max()))
