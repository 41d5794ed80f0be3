"""The exact flows of the three parts H^1, H^2, H^3 of the splitting, and the compositions of them.

A composition is data: its flows as rows (part, fraction of the step), which one compiled
loop runs for every method (`composition_step`); at a step size h they become a flow table,
each row the flow's time or, for a rotation, its shears. The model's own functions (`kick`,
the gradient of H^1; `coupling`, g and g') come in as arguments, so this module is ordinary
code that numba specializes per model. Each flow exists for one orbit (a state tuple) and
for a block of orbits (arrays, updated in place: one loop per flow that the compiler turns
into SIMD lanes). One loop for every method, rather than straight-line code per method, so
that a new composition compiles nothing (benchmarks/bench_flow_table.py compares the two).
"""

import math

import numpy as np
from numba import njit

INLINE = {"nogil": True, "fastmath": {"contract"}, "inline": "always"}
KICK, COUPLING, ROTATION = 0, 1, 2  # the parts H^1, H^2, H^3 in a flow table
PARTS = {"H1": KICK, "H2": COUPLING, "H3": ROTATION}
# a flow table's columns: part, the flow's time (kick, coupling), shears (rotation: spring, swing)
PART, TIME, SHEARS = 0, 1, 2
COLUMNS = 8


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
def fill_flow_table(table, flows, h, w):
    """The flow table of a composition's flows (rows part, fraction) at step size h."""
    for k in range(flows.shape[0]):
        part, a = flows[k, 0], flows[k, 1]
        table[k, PART], table[k, TIME] = part, a * h
        if part == ROTATION:
            table[k, 2], table[k, 3], table[k, 4] = shears(w[0] * a * h)
            table[k, 5], table[k, 6], table[k, 7] = shears(w[1] * a * h)
    return table


@njit(nogil=True, fastmath={"contract"})
def flow_table(flows, h, w):
    return fill_flow_table(np.empty((flows.shape[0], COLUMNS)), flows, h, w)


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
def rotation_flow(table, k, s):
    """Exact flow of H^3 = H2: both rotations of row k of the flow table."""
    Z, Phi, P_z, P_phi = s
    Z, P_z = rotate(Z, P_z, table[k, 2], table[k, 3], table[k, 4])
    Phi, P_phi = rotate(Phi, P_phi, table[k, 5], table[k, 6], table[k, 7])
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
def rotation_block(table, k, Z, Phi, P_z, P_phi):
    tz, sz, signz, tp, sp, signp = table[k, 2], table[k, 3], table[k, 4], table[k, 5], table[k, 6], table[k, 7]
    for i in range(Z.size):
        q = Z[i] + tz * P_z[i]
        p = P_z[i] - sz * q
        Z[i], P_z[i] = signz * (q + tz * p), signz * p
        q = Phi[i] + tp * P_phi[i]
        p = P_phi[i] - sp * q
        Phi[i], P_phi[i] = signp * (q + tp * p), signp * p


@njit(**INLINE)
def composition_step(kick, coupling, s, h, table, c):
    """One step of the composition whose flow table (at step size h) this is, from the state s."""
    for k in range(table.shape[0]):
        part = table[k, PART]
        if part == KICK:
            s = kick_flow(kick, table[k, TIME], s, c)
        elif part == COUPLING:
            s = coupling_flow(coupling, table[k, TIME], s, c)
        else:
            s = rotation_flow(table, k, s)
    return s


@njit(**INLINE)
def composition_block(kick, coupling, Z, Phi, P_z, P_phi, h, table, c):
    """The same step on a block of orbits, in place."""
    for k in range(table.shape[0]):
        part = table[k, PART]
        if part == KICK:
            kick_block(kick, table[k, TIME], Z, Phi, P_z, P_phi, c)
        elif part == COUPLING:
            coupling_block(coupling, table[k, TIME], Z, Phi, P_z, P_phi, c)
        else:
            rotation_block(table, k, Z, Phi, P_z, P_phi)


# ---------------------------------------------------------------- tangent maps
# H^1's and H^2's flows are x + t f(x) with f unchanged along them, so their Jacobians are
# 1 + t Df(x); the rotations are linear and turn a tangent vector as they turn the state. The
# state advances as in the blocks above, bit for bit.
# The tangent map of a composition is the product of these: exact for the discrete map, and
# symplectic as each factor is.


@njit(**INLINE)
def kick_tangent_block(kick, kick_tangent, t, Z, Phi, P_z, P_phi, dZ, dPhi, dP_z, dP_phi, c):
    for i in range(Z.size):
        dz, dphi = kick(Z[i], Phi[i], c)
        ddz, ddphi = kick_tangent(Z[i], Phi[i], dZ[i], dPhi[i], c)
        P_z[i] -= t * dz
        P_phi[i] -= t * dphi
        dP_z[i] -= t * ddz
        dP_phi[i] -= t * ddphi


@njit(**INLINE)
def coupling_tangent_block(coupling, coupling_tangent, t, Z, Phi, P_z, P_phi, dZ, dPhi, dP_z, dP_phi, c):
    for i in range(Z.size):
        g, dg = coupling(Z[i], c)
        df_phi, df_z = coupling_tangent(Z[i], P_phi[i], dZ[i], dP_phi[i], c)
        dPhi[i] += t * df_phi
        dP_z[i] += t * df_z
        Phi[i] += 2.0 * t * g * P_phi[i]
        P_z[i] -= t * dg * P_phi[i] * P_phi[i]


@njit(**INLINE)
def composition_tangent_block(kick, coupling, kick_tangent, coupling_tangent, Z, Phi, P_z, P_phi, dZ, dPhi, dP_z,
                              dP_phi, h, table, c):  # fmt: skip
    """One step of a composition on a block of orbits and their tangent vectors, in place."""
    for k in range(table.shape[0]):
        part = table[k, PART]
        if part == KICK:
            kick_tangent_block(kick, kick_tangent, table[k, TIME], Z, Phi, P_z, P_phi, dZ, dPhi, dP_z, dP_phi, c)
        elif part == COUPLING:
            coupling_tangent_block(coupling, coupling_tangent, table[k, TIME], Z, Phi, P_z, P_phi, dZ, dPhi, dP_z, dP_phi, c)
        else:
            rotation_block(table, k, Z, Phi, P_z, P_phi)
            rotation_block(table, k, dZ, dPhi, dP_z, dP_phi)
