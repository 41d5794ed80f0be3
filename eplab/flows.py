"""The exact flow of a rotation, the part of a splitting that turns uncoupled oscillators.

A composition's flow table (eplab.codegen writes its `fill_table`) holds, for each rotation of
the step, each degree of freedom's turn as three shears (`shears`); `rotate` applies them.
The shears' own flows, kicks and drifts, are written per system from its expressions.
"""

import math

from numba import njit

INLINE = {"nogil": True, "fastmath": {"contract"}, "inline": "always"}


@njit(nogil=True, fastmath={"contract"})
def shears(angle):
    """A rotation by `angle` as three shears: (tan(a/2), sin a) and the sign of a rotation by k pi.

    Each shear has determinant one whatever its rounded coefficient, so the oscillators'
    energy is not scaled by a fixed factor every step (with the rounded cosine and sine it
    would drift by 1.5e-16 per SI step at dt = 0.01 on the elastic pendulum).
    """
    k = math.floor(angle / math.pi + 0.5)  # the rest lies in [-pi/2, pi/2]: |tan(a/2)| <= 0.42
    t = math.tan(0.5 * (angle - k * math.pi))
    return t, 2.0 * t / (1.0 + t * t), 1.0 - 2.0 * (k % 2)


@njit(**INLINE)
def rotate(q, p, tan_half, sine, sign):
    """(q, p) -> (cos q + sin p, cos p - sin q), clockwise as the oscillator's flow turns."""
    q = q + tan_half * p
    p = p - sine * q
    q = q + tan_half * p
    if sign < 0.0:  # a branch, not a multiply: it stays off the dependency chain
        return -q, -p
    return q, p
