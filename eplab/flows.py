"""The exact flows of the three parts H^1, H^2, H^3 of the splitting, as compiled code.

A composition's step (written out by eplab.kernels) is a sequence of these calls. The
model's own functions (`kick`, the gradient of H^1; `coupling`, g and g') come in as
arguments, so this module is ordinary code that numba specializes per model. Each flow
exists for one orbit (a state tuple) and for a block of orbits (arrays, updated in place:
one loop per flow that the compiler turns into SIMD lanes).
"""

import math

import numpy as np
from numba import njit

INLINE = {"nogil": True, "fastmath": {"contract"}, "inline": "always"}


@njit(nogil=True, fastmath={"contract"})
def shears(angle):
    """A rotation by `angle` as three shears: (tan(a/2), sin a) and the sign of a rotation by k pi.

    Each shear has determinant one whatever its rounded coefficient, so H2 is not scaled by
    a fixed factor every step (with the rounded cosine and sine it would drift by 1.5e-16
    per SI step at dt = 0.01).
    """
    k = math.floor(angle / math.pi + 0.5)  # the rest lies in [-pi/2, pi/2]: |tan(a/2)| <= 0.42
    t = math.tan(0.5 * (angle - k * math.pi))
    return t, 2.0 * t / (1.0 + t * t), 1.0 - 2.0 * (k % 2)


@njit(nogil=True, fastmath={"contract"})
def fill_rotation_table(trig, fractions, h, w):
    """Shear coefficients of a composition's rotations (fractions of h) for step size h:
    row i holds the spring's (tan, sin, sign), then the swing's."""
    for i in range(fractions.size):
        trig[i, 0], trig[i, 1], trig[i, 2] = shears(w[0] * fractions[i] * h)
        trig[i, 3], trig[i, 4], trig[i, 5] = shears(w[1] * fractions[i] * h)
    return trig


@njit(nogil=True, fastmath={"contract"})
def rotation_table(fractions, h, w):
    return fill_rotation_table(np.empty((fractions.size, 6)), fractions, h, w)


@njit(**INLINE)
def rotate(q, p, tan_half, sine, sign):
    """(q, p) -> (cos q + sin p, cos p - sin q), clockwise as the H2 flow turns."""
    q = q + tan_half * p
    p = p - sine * q
    q = q + tan_half * p
    if sign < 0.0:  # a branch, not a multiply: it stays off the dependency chain
        return -q, -p
    return q, p


@njit(**INLINE)
def kick_flow(kick, t, s, c):
    """Exact flow of H^1(Z, Phi) for time t: the momenta change, the positions stay."""
    Z, Phi, P_z, P_phi = s
    dZ, dPhi = kick(Z, Phi, c)
    return (Z, Phi, P_z - t * dZ, P_phi - t * dPhi)


@njit(**INLINE)
def coupling_flow(coupling, t, s, c):
    """Exact flow of H^2 = g(Z) P_phi^2 for time t: Z and P_phi stay."""
    Z, Phi, P_z, P_phi = s
    g, dg = coupling(Z, c)
    return (Z, Phi + 2.0 * t * g * P_phi, P_z - t * dg * P_phi * P_phi, P_phi)


@njit(**INLINE)
def rotation_flow(trig, i, s):
    """Exact flow of H^3 = H2: both rotations of row i of the shear table."""
    Z, Phi, P_z, P_phi = s
    Z, P_z = rotate(Z, P_z, trig[i, 0], trig[i, 1], trig[i, 2])
    Phi, P_phi = rotate(Phi, P_phi, trig[i, 3], trig[i, 4], trig[i, 5])
    return (Z, Phi, P_z, P_phi)


@njit(**INLINE)
def kick_block(kick, t, Z, Phi, P_z, P_phi, c):
    for i in range(Z.size):
        dZ, dPhi = kick(Z[i], Phi[i], c)
        P_z[i] -= t * dZ
        P_phi[i] -= t * dPhi


@njit(**INLINE)
def coupling_block(coupling, t, Z, Phi, P_z, P_phi, c):
    for i in range(Z.size):
        g, dg = coupling(Z[i], c)
        Phi[i] += 2.0 * t * g * P_phi[i]
        P_z[i] -= t * dg * P_phi[i] * P_phi[i]


@njit(**INLINE)
def rotation_block(trig, k, Z, Phi, P_z, P_phi):
    tz, sz, signz, tp, sp, signp = trig[k, 0], trig[k, 1], trig[k, 2], trig[k, 3], trig[k, 4], trig[k, 5]
    for i in range(Z.size):
        q = Z[i] + tz * P_z[i]
        p = P_z[i] - sz * q
        Z[i], P_z[i] = signz * (q + tz * p), signz * p
        q = Phi[i] + tp * P_phi[i]
        p = P_phi[i] - sp * q
        Phi[i], P_phi[i] = signp * (q + tp * p), signp * p
