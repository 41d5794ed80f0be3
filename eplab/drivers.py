# Compiled drivers: run_fixed and run_adaptive advance one orbit; run_fixed_ensemble,
# run_adaptive_ensemble and run_composition_blocks advance ensembles on every core;
# run_returns_ensemble iterates the section map of an ensemble, counting returns, not time.
#
# This file is not imported as a module. eplab.kernels appends its source to each generated
# model module, where `energy`, `field`, `kick` and `coupling` are that model's functions,
# and `composition_step(method, s, h, trig, c)`, `composition_block(method, Z, Phi, P_z,
# P_phi, h, trig, c)`, `rotation_fractions(method)` and `rk_step(method, s, h, c)` are the
# methods written out from their data, so numba compiles these loops with the model inlined
# and each family's methods behind one call (and caches them per model). `eplab.integrate` is the Python side: it allocates
# the arrays and runs the loops in chunks.
import math

import numpy as np
from numba import njit, prange

# fixed-step families
COMPOSITION, RUNGE_KUTTA = 0, 1
# what the probe watches
NO_OBSERVABLE, ENERGY_ERROR, NORMAL_MODE_ERROR = 0, 1, 2
# probe: [observable, H(0), envelope bin width, tail start, section on/off, x0 (4)]
P_OBSERVABLE, P_H0, P_BIN, P_TAIL, P_SECTION, P_X0 = 0, 1, 2, 3, 4, 5
# counters: [tail rows, samples taken, status, accepted steps, rejected steps, crossings]
N_TAIL, N_SAMPLES, STATUS, N_ACCEPTED, N_REJECTED, N_CROSSINGS = 0, 1, 2, 3, 4, 5
RUNNING, NONFINITE, STEP_UNDERFLOW = 0, 1, 2
# adaptive clock: [t, compensation of t, proposed h, smallest h, largest h, time of failure]
K_T, K_COMP, K_H, K_HMIN, K_HMAX, K_FAIL = 0, 1, 2, 3, 4, 5
# adaptive control: [rtol, atol, h_min, h_max, safety, smallest and largest factor, exponent]
R_RTOL, R_ATOL, R_HMIN, R_HMAX, R_SAFETY, R_FMIN, R_FMAX, R_EXPONENT = 0, 1, 2, 3, 4, 5, 6, 7


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def finite(s):
    return math.isfinite(s[0] + s[1] + s[2] + s[3])


@njit(cache=True, nogil=True, fastmath={"contract"})
def energy_rows(states, c):
    out = np.empty(states.shape[0])
    for i in range(states.shape[0]):
        out[i] = energy(states[i, 0], states[i, 1], states[i, 2], states[i, 3], c)
    return out


@njit(cache=True, nogil=True, fastmath={"contract"})
def field_array(y, c):
    return np.array(field(y[0], y[1], y[2], y[3], c))


# ---------------------------------------------------------------- splitting compositions


@njit(cache=True, nogil=True, fastmath={"contract"})
def shears(angle):
    """A rotation by `angle` as three shears: (tan(a/2), sin a) and the sign of a rotation by k pi.

    Each shear has determinant one whatever its rounded coefficient, so H2 is not scaled by
    a fixed factor every step: cos^2 + sin^2 of the rounded cosine and sine is 1 - 1.5e-16
    per SI step at dt = 0.01, a systematic energy drift of 6e-9 over 1e7 steps.
    """
    k = math.floor(angle / math.pi + 0.5)  # the rest lies in [-pi/2, pi/2]: |tan(a/2)| <= 0.42
    t = math.tan(0.5 * (angle - k * math.pi))
    return t, 2.0 * t / (1.0 + t * t), 1.0 - 2.0 * (k % 2)


@njit(cache=True, nogil=True, fastmath={"contract"})
def fill_rotation_table(trig, coefs, h, w):
    """Shear coefficients of a composition's rotations (fractions of h) for step size h."""
    for i in range(coefs.size):
        trig[i, 0], trig[i, 1], trig[i, 2] = shears(w[0] * coefs[i] * h)
        trig[i, 3], trig[i, 4], trig[i, 5] = shears(w[1] * coefs[i] * h)
    return trig


@njit(cache=True, nogil=True, fastmath={"contract"})
def rotation_table(coefs, h, w):
    return fill_rotation_table(np.empty((coefs.size, 6)), coefs, h, w)


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def rotate(q, p, tan_half, sine, sign):
    """(q, p) -> (cos q + sin p, cos p - sin q), clockwise as the H2 flow turns."""
    q = q + tan_half * p
    p = p - sine * q
    q = q + tan_half * p
    if sign < 0.0:  # a branch, not a multiply: it stays off the dependency chain
        return -q, -p
    return q, p


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def kick_flow(t, s, c):
    """Exact flow of H^1(Z, Phi) for time t: the momenta change, the positions stay."""
    Z, Phi, P_z, P_phi = s
    dZ, dPhi = kick(Z, Phi, c)
    return (Z, Phi, P_z - t * dZ, P_phi - t * dPhi)


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def coupling_flow(t, s, c):
    """Exact flow of H^2 = g(Z) P_phi^2 for time t: Z and P_phi stay."""
    Z, Phi, P_z, P_phi = s
    g, dg = coupling(Z, c)
    return (Z, Phi + 2.0 * t * g * P_phi, P_z - t * dg * P_phi * P_phi, P_phi)


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def rotation_flow(trig, i, s):
    """Exact flow of H^3 = H2: both rotations of stage i, from the shear table."""
    Z, Phi, P_z, P_phi = s
    Z, P_z = rotate(Z, P_z, trig[i, 0], trig[i, 1], trig[i, 2])
    Phi, P_phi = rotate(Phi, P_phi, trig[i, 3], trig[i, 4], trig[i, 5])
    return (Z, Phi, P_z, P_phi)


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def kick_block(t, Z, Phi, P_z, P_phi, c):
    """kick_flow on every orbit of a block: one loop the compiler turns into SIMD lanes."""
    for i in range(Z.size):
        dZ, dPhi = kick(Z[i], Phi[i], c)
        P_z[i] -= t * dZ
        P_phi[i] -= t * dPhi


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def coupling_block(t, Z, Phi, P_z, P_phi, c):
    for i in range(Z.size):
        g, dg = coupling(Z[i], c)
        Phi[i] += 2.0 * t * g * P_phi[i]
        P_z[i] -= t * dg * P_phi[i] * P_phi[i]


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def rotation_block(trig, k, Z, Phi, P_z, P_phi):
    tz, sz, signz, tp, sp, signp = trig[k, 0], trig[k, 1], trig[k, 2], trig[k, 3], trig[k, 4], trig[k, 5]
    for i in range(Z.size):
        q = Z[i] + tz * P_z[i]
        p = P_z[i] - sz * q
        Z[i], P_z[i] = signz * (q + tz * p), signz * p
        q = Phi[i] + tp * P_phi[i]
        p = P_phi[i] - sp * q
        Phi[i], P_phi[i] = signp * (q + tp * p), signp * p


# ---------------------------------------------------------------- observation


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def observe(t, s, probe, env, tail, counters, c, w):
    """Fold the watched quantity at time t into the envelope; keep the row if in the tail."""
    if probe[P_OBSERVABLE] == NO_OBSERVABLE:
        return
    if probe[P_OBSERVABLE] == ENERGY_ERROR:
        v = energy(s[0], s[1], s[2], s[3], c) - probe[P_H0]
    else:  # Z against the exact normal mode, which is the H2 flow of x0
        v = s[0] - (math.cos(w[0] * t) * probe[P_X0] + math.sin(w[0] * t) * probe[P_X0 + 2])
    b = min(int(t / probe[P_BIN]), env.shape[0] - 1)
    env[b, 0] = min(env[b, 0], v)
    env[b, 1] = max(env[b, 1], v)
    n = counters[N_TAIL]
    if t >= probe[P_TAIL] and n < tail.shape[0]:
        tail[n, 0] = t
        tail[n, 1], tail[n, 2], tail[n, 3], tail[n, 4] = s
        tail[n, 5] = v
        counters[N_TAIL] = n + 1


# ---------------------------------------------------------------- the section z = 0, p_z > 0


@njit(cache=True, nogil=True, fastmath={"contract"})
def partial_step(family, method, s, tau, rotations, scratch, w, c):
    """The method's own step of length tau (for an embedded pair, its propagated solution).

    scratch: room for the rotation table of tau, so that a partial step allocates nothing.
    Called, not inlined: it is rare, and every method inlined at each call site would
    multiply the compile time.
    """
    if family == COMPOSITION:
        return composition_step(method, s, tau, fill_rotation_table(scratch, rotations, tau, w), c)
    return rk_step(method, s, tau, c)[0]


@njit(cache=True, nogil=True, fastmath={"contract"})
def upward_crossing(s, new, h, family, method, rotations, scratch, w, c):
    """The tau in (0, h] where the method's own step from s meets Z = 0 going up, or -1.

    A sign change of Z brackets it. Without one, Z may still have risen through 0 and fallen
    back within the step: the Hermite cubic through Z and dZ/dt = w_z P_z at both ends says
    so, and the method's state at the cubic's peak brackets the upward crossing. Inside the
    bracket, secant steps on tau, bisection where they leave it.
    """
    a, b = 0.0, h
    if not (s[0] < 0.0 <= new[0]):
        if not (s[0] < 0.0 and new[0] < 0.0 and s[2] > 0.0 and new[2] < 0.0):
            return -1.0, s
        m0, m1 = w[0] * s[2] * h, w[0] * new[2] * h  # slopes on the unit interval
        z0, z1 = s[0], new[0]
        # the cubic's slope, a quadratic in u, goes from m0 > 0 to m1 < 0: one root in (0, 1)
        qa = 6.0 * z0 + 3.0 * m0 - 6.0 * z1 + 3.0 * m1
        qb = -6.0 * z0 - 4.0 * m0 + 6.0 * z1 - 2.0 * m1
        if qa == 0.0:
            u = -m0 / qb
        else:
            root = math.sqrt(max(qb * qb - 4.0 * qa * m0, 0.0))
            u = (-qb - root) / (2.0 * qa)
            if not 0.0 < u < 1.0:
                u = (-qb + root) / (2.0 * qa)
        peak_cubic = z0 * (2 * u**3 - 3 * u**2 + 1) + m0 * (u**3 - 2 * u**2 + u) + z1 * (3 * u**2 - 2 * u**3) + m1 * (u**3 - u**2)
        if peak_cubic <= 0.0:
            return -1.0, s
        peak = partial_step(family, method, s, u * h, rotations, scratch, w, c)
        if peak[0] < 0.0:  # the cubic overshot; the method's own orbit stays below
            return -1.0, s
        b = u * h
        new = peak
    # secant steps from the far end, kept inside the bracket: near a crossing Z is almost
    # linear in tau (Z'' = -w_z^2 Z), so two or three evaluations reach |Z| <= 1e-13, which
    # puts the crossing time within 1e-13 / (w_z P_z), far inside any method's own error
    t_old, z_old = b, new[0]
    tau = a - s[0] * (b - a) / (new[0] - s[0])
    y = new
    for _ in range(60):
        y = partial_step(family, method, s, tau, rotations, scratch, w, c)
        if abs(y[0]) <= 1e-13 or b - a <= 4e-16 * h:
            break
        if y[0] < 0.0:
            a = tau
        else:
            b = tau
        secant = tau - y[0] * (tau - t_old) / (y[0] - z_old) if y[0] != z_old else -1.0
        t_old, z_old = tau, y[0]
        tau = secant if a < secant < b else 0.5 * (a + b)
    return tau, y


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def may_cross(s, new):
    """Whether the step from s to new can hold an upward crossing of Z = 0 (the common case,
    no, is decided here without a call): Z rises through 0, or Z < 0 at both ends while P_z
    turns from up to down (Z may have risen through 0 and fallen back)."""
    return s[0] < 0.0 and (new[0] >= 0.0 or (s[2] > 0.0 and new[2] < 0.0))


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def cross(t, s, new, h, family, method, rotations, scratch, w, c, probe, crossings, counters):
    """Record the upward crossing of Z = 0 in the step from s (at t) to new, if there is one."""
    if not may_cross(s, new):
        return
    tau, y = upward_crossing(s, new, h, family, method, rotations, scratch, w, c)
    n = counters[N_CROSSINGS]
    if tau >= 0.0 and n < crossings.shape[0]:
        crossings[n, 0] = t + tau
        crossings[n, 1], crossings[n, 2], crossings[n, 3] = y[1], y[3], energy(y[0], y[1], y[2], y[3], c) - probe[P_H0]
        counters[N_CROSSINGS] = n + 1


# ---------------------------------------------------------------- the drivers


@njit(cache=True, nogil=True, fastmath={"contract"})
def run_fixed(x, n0, n1, h, family, method, c, w, probe, env, tail, samples, sampled, counters, crossings):
    """Steps n0..n1-1 of size h at t = n h (no accumulated sum); x is updated in place.

    A sample time between grid points is reached by a partial step of the method itself
    from the grid point before it; the orbit continues from the grid.
    """
    rotations = rotation_fractions(method) if family == COMPOSITION else np.empty(0)
    trig, scratch = rotation_table(rotations, h, w), np.empty((rotations.size, 6))
    s = (x[0], x[1], x[2], x[3])
    x0, x1, x2, x3 = s
    done = n1
    # kept in registers: the loop reads no memory it does not need
    i = counters[N_SAMPLES]
    next_sample = samples[i] if i < samples.size else np.inf
    watching = probe[P_OBSERVABLE] != NO_OBSERVABLE
    sectioning = probe[P_SECTION] != 0.0
    for n in range(n0, n1):
        t = n * h
        while next_sample < t + h * (1.0 - 1e-9):
            tau = next_sample - t
            y = partial_step(family, method, s, tau, rotations, scratch, w, c) if tau > 1e-9 * h else s
            sampled[i, 0], sampled[i, 1], sampled[i, 2], sampled[i, 3] = y
            i += 1
            next_sample = samples[i] if i < samples.size else np.inf
        if family == COMPOSITION:
            new = composition_step(method, s, h, trig, c)
        else:
            new = rk_step(method, s, h, c)[0]
        if not finite(new):
            counters[STATUS] = NONFINITE
            done = n
            break
        if sectioning:
            cross(t, s, new, h, family, method, rotations, scratch, w, c, probe, crossings, counters)
        s = new
        x0, x1, x2, x3 = s  # the last finite state; x is written once, after the loop
        if watching:
            observe((n + 1) * h, s, probe, env, tail, counters, c, w)
    x[0], x[1], x[2], x[3] = x0, x1, x2, x3
    counters[N_SAMPLES] = i
    return done


@njit(cache=True, nogil=True, fastmath={"contract"})
def run_adaptive(x, clock, t_stop, t_end, method, control, c, w, probe, env, tail, samples, sampled, counters,
                 crossings):
    """Embedded-pair steps with error control until t_stop; steps land on samples and t_end.

    Time is a compensated (Kahan) sum of the accepted steps. Step statistics leave out the
    steps shortened to land on an output time.
    """
    s = (x[0], x[1], x[2], x[3])
    t, comp, h = clock[K_T], clock[K_COMP], clock[K_H]
    none, none2 = np.empty(0), np.empty((0, 6))  # no rotations: a Runge-Kutta method
    while t < t_stop:
        target = t_end
        if counters[N_SAMPLES] < samples.size:
            target = min(target, samples[counters[N_SAMPLES]])
        h_try = min(h, control[R_HMAX])
        landing = t + h_try >= target - 1e-12 * abs(target)
        if landing:
            h_try = target - t
        new, err = rk_step(method, s, h_try, c)
        norm = 0.0
        for q in range(4):
            scale = control[R_ATOL] + control[R_RTOL] * max(abs(s[q]), abs(new[q]))
            norm = max(norm, abs(err[q]) / scale)
        if not (norm <= 1.0 and finite(new)):
            counters[N_REJECTED] += 1
            factor = control[R_FMIN]
            if math.isfinite(norm):
                factor = max(factor, control[R_SAFETY] * norm ** (-control[R_EXPONENT]))
            h = h_try * factor
            if h < control[R_HMIN]:
                counters[STATUS] = STEP_UNDERFLOW if finite(new) else NONFINITE
                clock[K_FAIL] = t
                break
            continue
        if probe[P_SECTION] != 0.0:
            cross(t, s, new, h_try, RUNGE_KUTTA, method, none, none2, w, c, probe, crossings, counters)
        if landing:
            t, comp = target, 0.0
        else:
            y = h_try - comp
            tn = t + y
            comp = (tn - t) - y
            t = tn
            if counters[N_ACCEPTED] > 0:  # the first step is the starting guess, not the controller's
                clock[K_HMIN] = min(clock[K_HMIN], h_try)
                clock[K_HMAX] = max(clock[K_HMAX], h_try)
        counters[N_ACCEPTED] += 1
        s = new
        i = counters[N_SAMPLES]
        if landing and i < samples.size and t == samples[i]:
            sampled[i, 0], sampled[i, 1], sampled[i, 2], sampled[i, 3] = s
            counters[N_SAMPLES] = i + 1
        observe(t, s, probe, env, tail, counters, c, w)
        factor = control[R_FMAX] if norm == 0.0 else min(control[R_FMAX], control[R_SAFETY] * norm ** (-control[R_EXPONENT]))
        if not landing:  # a shortened step says nothing about the step the solution allows
            h = h_try * factor
        if t >= t_end:
            break
    x[0], x[1], x[2], x[3] = s
    clock[K_T], clock[K_COMP], clock[K_H] = t, comp, h


# ---------------------------------------------------------------- ensembles: one orbit per core at a time


@njit(cache=True, parallel=True)
def run_fixed_ensemble(X, done, n1, h, family, method, c, w, probes, env, tail, samples, sampled, counters, crossings):
    """run_fixed for every running orbit (row of X) from its done[i] to n1, in parallel."""
    for i in prange(X.shape[0]):
        if counters[i, STATUS] == RUNNING:
            done[i] = run_fixed(X[i], done[i], n1, h, family, method, c, w, probes[i], env[i], tail[i],
                                samples, sampled[i], counters[i], crossings[i])  # fmt: skip


@njit(cache=True, parallel=True)
def run_adaptive_ensemble(X, clocks, t_stop, t_end, method, control, c, w, probes, env, tail, samples, sampled,
                          counters, crossings):  # fmt: skip
    """run_adaptive for every running orbit until t_stop, in parallel."""
    for i in prange(X.shape[0]):
        if counters[i, STATUS] == RUNNING:
            run_adaptive(X[i], clocks[i], t_stop, t_end, method, control, c, w, probes[i], env[i], tail[i],
                         samples, sampled[i], counters[i], crossings[i])  # fmt: skip


@njit(cache=True, parallel=True, fastmath={"contract"})
def run_composition_blocks(X, done, n1, h, method, c, w, probes, env, counters, crossings, block):
    """A composition over an ensemble as structure of arrays: `block` orbits per core advance
    together, each flow one SIMD loop over them; then each orbit's crossing and envelope.

    No tail and no samples: this is the section ensembles' driver (see run_fixed for those).
    """
    rotations = rotation_fractions(method)
    trig = rotation_table(rotations, h, w)
    blocks = (X.shape[0] + block - 1) // block
    for b in prange(blocks):
        lo, hi = b * block, min(X.shape[0], (b + 1) * block)
        Z, Phi, P_z, P_phi = X[lo:hi, 0].copy(), X[lo:hi, 1].copy(), X[lo:hi, 2].copy(), X[lo:hi, 3].copy()
        before = np.empty((hi - lo, 4))
        scratch, no_tail = np.empty((rotations.size, 6)), np.empty((0, 6))
        sectioning = probes[lo, P_SECTION] != 0.0
        watching = probes[lo, P_OBSERVABLE] != NO_OBSERVABLE
        running = counters[lo:hi, STATUS] == RUNNING
        alive = running.sum()
        steps = done[lo]  # the running orbits of a block share their step count
        for n in range(steps, n1):
            if alive == 0:
                break
            before[:, 0], before[:, 1], before[:, 2], before[:, 3] = Z, Phi, P_z, P_phi
            composition_block(method, Z, Phi, P_z, P_phi, h, trig, c)
            for i in range(hi - lo):
                if not running[i]:
                    continue
                s = (before[i, 0], before[i, 1], before[i, 2], before[i, 3])
                new = (Z[i], Phi[i], P_z[i], P_phi[i])
                o = lo + i
                if not finite(new):
                    running[i] = False
                    alive -= 1
                    counters[o, STATUS] = NONFINITE
                    done[o] = n
                    X[o, 0], X[o, 1], X[o, 2], X[o, 3] = s
                    continue
                if sectioning and s[0] < 0.0 and (new[0] >= 0.0 or (s[2] > 0.0 and new[2] < 0.0)):
                    cross(n * h, s, new, h, COMPOSITION, method, rotations, scratch, w, c, probes[o], crossings[o],
                          counters[o])  # fmt: skip
                if watching:
                    observe((n + 1) * h, new, probes[o], env[o], no_tail, counters[o], c, w)
            steps = n + 1
        for i in range(hi - lo):
            if running[i]:
                done[lo + i] = steps
                X[lo + i, 0], X[lo + i, 1], X[lo + i, 2], X[lo + i, 3] = Z[i], Phi[i], P_z[i], P_phi[i]


# ---------------------------------------------------------------- the section map: counted returns


@njit(cache=True, nogil=True, fastmath={"contract"})
def run_returns(x, n_returns, stride, h, family, method, c, w, points):
    """Fixed steps from x (updated in place) until its n_returns-th upward crossing of Z = 0;
    points[j] = (Phi, P_phi) at crossing (j + 1) * stride. Returns the crossings made: fewer
    than n_returns if the orbit left finite values or stopped returning.

    The orbit is continuous: x is the grid state after the last crossing, so a later call
    continues the same trajectory (never restarted at a section point).
    """
    rotations = rotation_fractions(method) if family == COMPOSITION else np.empty(0)
    trig, scratch = rotation_table(rotations, h, w), np.empty((rotations.size, 6))
    s = (x[0], x[1], x[2], x[3])
    count, quiet = 0, 0
    patience = 8 * int(2.0 * math.pi / (w[0] * h)) + 64  # steps without a return: eight spring periods
    while count < n_returns and quiet < patience:
        if family == COMPOSITION:
            new = composition_step(method, s, h, trig, c)
        else:
            new = rk_step(method, s, h, c)[0]
        if not finite(new):
            break
        quiet += 1
        if may_cross(s, new):
            tau, y = upward_crossing(s, new, h, family, method, rotations, scratch, w, c)
            if tau >= 0.0:
                count += 1
                quiet = 0
                if count % stride == 0:
                    points[count // stride - 1, 0], points[count // stride - 1, 1] = y[1], y[3]
        s = new
    x[0], x[1], x[2], x[3] = s
    return count


@njit(cache=True, parallel=True)
def run_returns_ensemble(X, n_returns, stride, h, family, method, c, w, points, counts):
    """run_returns for every orbit (row of X), in parallel; counts[i] is its crossings made."""
    for i in prange(X.shape[0]):
        counts[i] = run_returns(X[i], n_returns, stride, h, family, method, c, w, points[i])
