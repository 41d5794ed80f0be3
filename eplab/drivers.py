"""The compiled drivers: the loops that advance orbits with a method's step.

A driver takes the compiled functions it calls, its kernels, as its first arguments, by name:

    step(s, h, table, c) -> state            one step (table: a composition's flow table at h)
    pair(s, h, c) -> (state, error)          an embedded pair's step and its error estimate
    block(Z, Phi, P_z, P_phi, h, table, c)   a composition's step on a block of orbits, in place
    energy(Z, Phi, P_z, P_phi, c), field(Z, Phi, P_z, P_phi, c)   the model's H and vector field
    partial, crossing, fixed_orbit, adaptive_orbit, returns_orbit   drivers below, bound out of line
    tangent_step(s, v, h, c) -> (*state, *tangent)   a Runge-Kutta step on the variational equations
    tangent_pair(s, v, h, c) -> ((*state, *tangent), error)   an embedded pair's, the state's error
    tangent_block(Z, ..., dZ, ..., h, table, c)    a step of a block of orbits and tangent vectors

The rest are arrays: `flows`, a composition's rows (part, fraction of the step), none for a
Runge-Kutta method; the orbits' states X; and what an orbit's run keeps and reports, in
record arrays with named fields (PROBE, COUNTERS, CLOCK, a row per orbit). eplab.kernels
writes, per model and per tableau, a module that binds the kernels and exposes each entry
point below under its own name, serially (`run_fixed`) and on every core with prange
(`run_fixed_parallel`); numba compiles each at its first call and caches it.
`eplab.integration` is the Python side, which allocates the arrays and calls the entry points
in chunks.
"""

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange

# Everything that takes a kernel is inlined into what calls it (INLINE): a compiled function
# left out of line would receive the kernel as a pointer, which numba cannot cache. What is
# shared out of line, a generated module binds as a kernel of its own (BINDINGS).
from eplab.flows import COLUMNS, INLINE, fill_flow_table, flow_table

# what the probe watches
NO_OBSERVABLE, ENERGY_ERROR, NORMAL_MODE_ERROR = 0, 1, 2
# an orbit's status
RUNNING, NONFINITE, STEP_UNDERFLOW = 0, 1, 2

PROBE = np.dtype([
    ("observable", np.int64),  # NO_OBSERVABLE, ENERGY_ERROR or NORMAL_MODE_ERROR
    ("h0", np.float64),  # H at the start
    ("bin_width", np.float64),  # of the min/max envelope
    ("tail_from", np.float64),  # every step from this time on is kept
    ("section", np.bool_),  # keep the upward crossings of Z = 0
    ("x0", np.float64, (4,)),  # the start, for the normal mode
])  # fmt: skip
COUNTERS = np.dtype([(name, np.int64) for name in ("tail", "samples", "status", "accepted", "rejected", "crossings")])
# an adaptive orbit's clock: time as a compensated sum, the proposed step, the step range
CLOCK = np.dtype([(name, np.float64) for name in ("t", "compensation", "h", "h_min", "h_max", "failed_at")])
# a tangent vector's growth, folded in step by step (see tangent_orbits)
GROWTH = np.dtype([(name, np.float64) for name in ("log_growth", "weighted", "megno_sum", "fli")])
Control = namedtuple("Control", "rtol atol h_min h_max safety factor_min factor_max exponent")

# what eplab.kernels binds in a generated module: out-of-line kernels (name: driver), in the
# order they build on each other, and the entry points that Python calls
BINDINGS = {"partial": "partial_step", "crossing": "upward_crossing", "fixed_orbit": "fixed_orbit",
            "adaptive_orbit": "adaptive_orbit", "returns_orbit": "returns_orbit",
            "adaptive_tangent_orbit": "adaptive_tangent_orbit"}  # fmt: skip
MODEL_ENTRIES = ("energy_rows", "field_array", "observe_rows")
# each entry point serially (False) and on every core (True); blocks are for ensembles only
METHOD_ENTRIES = {"one_step": (False,), "run_fixed": (False, True), "run_blocks": (True,),
                  "run_adaptive": (False, True), "run_returns": (False, True), "run_block_returns": (True,), "run_tangents": (True,),
                  "run_adaptive_tangents": (True,)}  # fmt: skip


@njit(inline="always")
def finite(s):
    """Whether every entry of a state tuple is finite: one test of their sum."""
    total = 0.0
    for x in s:
        total += x
    return math.isfinite(total)


# ---------------------------------------------------------------- the model


@njit(**INLINE)
def energy_rows(energy, states, c):
    out = np.empty(states.shape[0])
    for i in range(states.shape[0]):
        out[i] = energy(states[i, 0], states[i, 1], states[i, 2], states[i, 3], c)
    return out


@njit(**INLINE)
def field_array(field, y, c):
    return np.array(field(y[0], y[1], y[2], y[3], c))


@njit(**INLINE)
def observe_rows(energy, t, states, probes, env, tail, counters, c, w):
    """observe() at each (t[i], states[i]) of one orbit (a trajectory computed elsewhere)."""
    for i in range(t.size):
        s = (states[i, 0], states[i, 1], states[i, 2], states[i, 3])
        observe(energy, t[i], s, probes[0], env[0], tail[0], counters[0], c, w)


# ---------------------------------------------------------------- observation


@njit(**INLINE)
def observe(energy, t, s, probe, env, tail, count, c, w):
    """Fold the watched quantity at time t into the envelope; keep the row if in the tail."""
    if probe.observable == NO_OBSERVABLE:
        return
    if probe.observable == ENERGY_ERROR:
        v = energy(s[0], s[1], s[2], s[3], c) - probe.h0
    else:  # Z against the exact normal mode, which is the H2 flow of x0
        v = s[0] - (math.cos(w[0] * t) * probe.x0[0] + math.sin(w[0] * t) * probe.x0[2])
    b = min(int(t / probe.bin_width), env.shape[0] - 1)
    env[b, 0] = min(env[b, 0], v)
    env[b, 1] = max(env[b, 1], v)
    n = count.tail
    if t >= probe.tail_from and n < tail.shape[0]:
        tail[n, 0] = t
        tail[n, 1], tail[n, 2], tail[n, 3], tail[n, 4] = s
        tail[n, 5] = v
        count.tail = n + 1


# ---------------------------------------------------------------- the section z = 0, p_z > 0


@njit(**INLINE)
def partial_step(step, flows, s, tau, scratch, w, c):
    """The method's own step of length tau; scratch is room for its rotation table. The
    generated modules bind it out of line as the kernel `partial`: one copy of the step for
    the samples and the crossing search, which are rare."""
    return step(s, tau, fill_flow_table(scratch, flows, tau, w), c)


@njit(inline="always")
def hermite(z0, m0, z1, m1, u):
    """The cubic through (0, z0) and (1, z1) with slopes m0, m1, and its slope, at u."""
    p = z0 * (2 * u**3 - 3 * u**2 + 1) + m0 * (u**3 - 2 * u**2 + u) + z1 * (3 * u**2 - 2 * u**3) + m1 * (u**3 - u**2)
    dp = (z1 - z0) * (6 * u - 6 * u**2) + m0 * (3 * u**2 - 4 * u + 1) + m1 * (3 * u**2 - 2 * u)
    return p, dp


@njit(**INLINE)
def upward_crossing(partial, flows, s, new, h, scratch, w, c):
    """The tau in (0, h] where the method's own step from s meets Z = 0 going up, or -1.

    Over a step, Z is close to the Hermite cubic through Z and dZ/dt = w_z P_z at both ends.
    A sign change of Z brackets the crossing. Without one, Z may still have risen through 0
    and fallen back within the step: the cubic says so, and the method's state at the cubic's
    peak brackets the crossing. The first guess is the cubic's root; then Newton steps on tau
    with dZ/dtau = w_z P_z, bisection where they leave the bracket. Two evaluations of the
    method's step reach |Z| <= 1e-13 (three with secant steps from the linear guess), which puts
    the crossing time within 1e-13 / (w_z P_z), far inside any method's own error. Bound
    out of line as the kernel `crossing`: one copy per module, for a search one step in 30 makes.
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
        if hermite(z0, m0, z1, m1, u)[0] <= 0.0:
            return -1.0, s
        peak = partial(flows, s, u * h, scratch, w, c)
        if peak[0] < 0.0:  # the cubic overshot; the method's own orbit stays below
            return -1.0, s
        b = u * h
        new = peak
    z0, m0, z1, m1 = s[0], w[0] * s[2] * b, new[0], w[0] * new[2] * b
    u = z0 / (z0 - z1)  # the chord's root, then Newton on the cubic
    for _ in range(3):
        p, dp = hermite(z0, m0, z1, m1, u)
        if dp <= 0.0:
            break
        u -= p / dp
    tau = u * b if 0.0 < u < 1.0 else z0 * b / (z0 - z1)
    y = new
    for _ in range(60):
        y = partial(flows, s, tau, scratch, w, c)
        if abs(y[0]) <= 1e-13 or b - a <= 4e-16 * h:
            break
        if y[0] < 0.0:
            a = tau
        else:
            b = tau
        newton = tau - y[0] / (w[0] * y[2]) if y[2] > 0.0 else -1.0
        tau = newton if a < newton < b else 0.5 * (a + b)
    return tau, y


@njit(inline="always")
def may_cross(s, new):
    """Whether the step from s to new can hold an upward crossing of Z = 0 (the common case,
    no, is decided here without a call): Z rises through 0, or Z < 0 at both ends while P_z
    turns from up to down (Z may have risen through 0 and fallen back)."""
    return s[0] < 0.0 and (new[0] >= 0.0 or (s[2] > 0.0 and new[2] < 0.0))


@njit(**INLINE)
def cross(crossing, energy, flows, t, s, new, h, scratch, w, c, probe, crossings, count):
    """Record the upward crossing of Z = 0 in the step from s (at t) to new, if there is one."""
    if not may_cross(s, new):
        return
    tau, y = crossing(flows, s, new, h, scratch, w, c)
    n = count.crossings
    if tau >= 0.0 and n < crossings.shape[0]:
        crossings[n, 0] = t + tau
        crossings[n, 1], crossings[n, 2], crossings[n, 3] = y[1], y[3], energy(y[0], y[1], y[2], y[3], c) - probe.h0
        count.crossings = n + 1


@njit(**INLINE)
def returned(crossing, flows, s, new, h, scratch, w, c, count, stride, points, i):
    """count + 1 if the step from s to new crosses Sigma (Z = 0 upward), with each stride-th
    return's (Phi, P_phi) in points[i]; otherwise count."""
    if may_cross(s, new):
        tau, y = crossing(flows, s, new, h, scratch, w, c)
        if tau >= 0.0:
            count += 1
            if count % stride == 0:
                points[i, count // stride - 1, 0], points[i, count // stride - 1, 1] = y[1], y[3]
    return count


# ---------------------------------------------------------------- one orbit


@njit(**INLINE)
def one_step(step, flows, s, h, c, w):
    """One step of size h from the state tuple s (negative h steps backwards)."""
    return step(s, h, flow_table(flows, h, w), c)


@njit(**INLINE)
def fixed_orbit(step, partial, crossing, energy, flows, i, X, done, n1, h, c, w, probes, env, tail, samples, sampled,
                counters, crossings):  # fmt: skip
    """Orbit i (row of X, updated in place) from step done[i] to n1 - 1 of size h at t = n h
    (no accumulated sum).

    A sample time between grid points is reached by a partial step of the method itself
    from the grid point before it; the orbit continues from the grid.
    """
    probe, count, env_i, tail_i, crossings_i = probes[i], counters[i], env[i], tail[i], crossings[i]
    table, scratch = flow_table(flows, h, w), np.empty((flows.shape[0], COLUMNS))
    s = (X[i, 0], X[i, 1], X[i, 2], X[i, 3])
    last = n1
    # kept in registers: the loop reads no memory it does not need
    k = count.samples
    next_sample = samples[k] if k < samples.size else np.inf
    watching = probe.observable != NO_OBSERVABLE
    sectioning = probe.section
    for n in range(done[i], n1):
        t = n * h
        while next_sample < t + h * (1.0 - 1e-9):
            tau = next_sample - t
            y = partial(flows, s, tau, scratch, w, c) if tau > 1e-9 * h else s
            sampled[i, k, 0], sampled[i, k, 1], sampled[i, k, 2], sampled[i, k, 3] = y
            k += 1
            next_sample = samples[k] if k < samples.size else np.inf
        new = step(s, h, table, c)
        if not finite(new):
            count.status = NONFINITE
            last = n
            break
        if sectioning:
            cross(crossing, energy, flows, t, s, new, h, scratch, w, c, probe, crossings_i, count)
        s = new  # the last finite state
        if watching:
            observe(energy, (n + 1) * h, s, probe, env_i, tail_i, count, c, w)
    X[i, 0], X[i, 1], X[i, 2], X[i, 3] = s
    count.samples = k
    done[i] = last


@njit(inline="always")
def trial(control, h, t, target):
    """The step to try from t: the controller's, or the one that lands on target if it would
    reach it; and whether it lands."""
    h_try = min(h, control.h_max)
    landing = t + h_try >= target - 1e-12 * abs(target)
    return (target - t if landing else h_try), landing


@njit(inline="always")
def error_norm(control, s, new, err):
    """The largest error component over its tolerance atol + rtol |y|."""
    norm = 0.0
    for q in range(len(s)):
        e = abs(err[q]) / (control.atol + control.rtol * max(abs(s[q]), abs(new[q])))
        if not e <= norm:  # a NaN too: max() would drop it and call the step exact
            norm = e
    return norm


@njit(inline="always")
def rejected(control, norm, new, h_try, t, count, clock):
    """The next step after a rejected one (status set when it falls below h_min)."""
    count.rejected += 1
    factor = control.factor_min  # a step that left finite values shrinks the most
    if math.isfinite(norm) and finite(new):
        factor = max(factor, control.safety * norm ** (-control.exponent))
    h = h_try * factor
    if h < control.h_min:
        count.status = STEP_UNDERFLOW if finite(new) else NONFINITE
        clock.failed_at = t
    return h


@njit(inline="always")
def accepted(t, comp, h_try, target, landing, count, clock):
    """Time after an accepted step: a compensated sum, or the target it landed on."""
    if landing:
        t, comp = target, 0.0
    else:
        y = h_try - comp
        tn = t + y
        comp = (tn - t) - y
        t = tn
        if count.accepted > 0:  # the first step is the starting guess, not the controller's
            clock.h_min = min(clock.h_min, h_try)
            clock.h_max = max(clock.h_max, h_try)
    count.accepted += 1
    return t, comp


@njit(inline="always")
def grown(control, norm):
    return control.factor_max if norm == 0.0 else min(control.factor_max, control.safety * norm ** (-control.exponent))


@njit(**INLINE)
def adaptive_orbit(pair, crossing, energy, i, X, clocks, t_stop, t_end, control, c, w, probes, env, tail, samples,
                   sampled, counters, crossings):  # fmt: skip
    """Orbit i with embedded-pair steps under error control until t_stop; steps land on
    the samples and on t_end.

    Time is a compensated (Kahan) sum of the accepted steps. Step statistics leave out the
    steps shortened to land on an output time.
    """
    probe, count, clock, env_i, tail_i, crossings_i = probes[i], counters[i], clocks[i], env[i], tail[i], crossings[i]
    s = (X[i, 0], X[i, 1], X[i, 2], X[i, 3])
    t, comp, h = clock.t, clock.compensation, clock.h
    no_flows, scratch = np.empty((0, 2)), np.empty((0, COLUMNS))  # a Runge-Kutta method has no flows
    while t < t_stop:
        target = t_end
        if count.samples < samples.size:
            target = min(target, samples[count.samples])
        h_try, landing = trial(control, h, t, target)
        new, err = pair(s, h_try, c)
        norm = error_norm(control, s, new, err)
        if not (norm <= 1.0 and finite(new)):
            h = rejected(control, norm, new, h_try, t, count, clock)
            if count.status != RUNNING:
                break
            continue
        if probe.section:
            cross(crossing, energy, no_flows, t, s, new, h_try, scratch, w, c, probe, crossings_i, count)
        t, comp = accepted(t, comp, h_try, target, landing, count, clock)
        s = new
        k = count.samples
        if landing and k < samples.size and t == samples[k]:
            sampled[i, k, 0], sampled[i, k, 1], sampled[i, k, 2], sampled[i, k, 3] = s
            count.samples = k + 1
        observe(energy, t, s, probe, env_i, tail_i, count, c, w)
        if not landing:  # a shortened step says nothing about the step the solution allows
            h = h_try * grown(control, norm)
        if t >= t_end:
            break
    X[i, 0], X[i, 1], X[i, 2], X[i, 3] = s
    clock.t, clock.compensation, clock.h = t, comp, h


@njit(**INLINE)
def block_orbits(block, crossing, energy, flows, lo, hi, X, done, n1, h, c, w, probes, env, counters, crossings):
    """Orbits lo..hi-1 as structure of arrays Z, Phi, P_z, P_phi: they advance together,
    each flow one SIMD loop over them; then each orbit's crossing and envelope. No tail and
    no samples (see fixed_orbit for those): this is the section ensembles' driver.
    """
    table, scratch = flow_table(flows, h, w), np.empty((flows.shape[0], COLUMNS))
    Z, Phi, P_z, P_phi = np.empty(hi - lo), np.empty(hi - lo), np.empty(hi - lo), np.empty(hi - lo)
    before, running, no_tail = np.empty((hi - lo, 4)), np.empty(hi - lo, dtype=np.bool_), np.empty((0, 6))
    for i in range(hi - lo):
        Z[i], Phi[i], P_z[i], P_phi[i] = X[lo + i, 0], X[lo + i, 1], X[lo + i, 2], X[lo + i, 3]
        before[i, 0], before[i, 1], before[i, 2], before[i, 3] = Z[i], Phi[i], P_z[i], P_phi[i]
        running[i] = counters[lo + i].status == RUNNING
    sectioning = probes[lo].section
    watching = probes[lo].observable != NO_OBSERVABLE
    alive = running.sum()
    steps = done[lo]  # the running orbits of a block share their step count
    for n in range(steps, n1):
        if alive == 0:
            break
        block(Z, Phi, P_z, P_phi, h, table, c)
        for i in range(hi - lo):
            if not running[i]:
                continue
            s = (before[i, 0], before[i, 1], before[i, 2], before[i, 3])
            new = (Z[i], Phi[i], P_z[i], P_phi[i])
            o = lo + i
            if not finite(new):
                running[i] = False
                alive -= 1
                counters[o].status = NONFINITE
                done[o] = n
                X[o, 0], X[o, 1], X[o, 2], X[o, 3] = s
                continue
            if sectioning and may_cross(s, new):  # decided before the views below are made
                cross(crossing, energy, flows, n * h, s, new, h, scratch, w, c, probes[o], crossings[o], counters[o])
            if watching:
                observe(energy, (n + 1) * h, new, probes[o], env[o], no_tail, counters[o], c, w)
            before[i, 0], before[i, 1], before[i, 2], before[i, 3] = new
        steps = n + 1
    for i in range(hi - lo):
        if running[i]:
            done[lo + i] = steps
            X[lo + i, 0], X[lo + i, 1], X[lo + i, 2], X[lo + i, 3] = Z[i], Phi[i], P_z[i], P_phi[i]


@njit(**INLINE)
def returns_orbit(step, crossing, flows, i, X, n_returns, stride, h, c, w, points, counts):
    """Fixed steps from X[i] (updated in place) until its n_returns-th upward crossing of
    Z = 0; points[i, j] = (Phi, P_phi) at crossing (j + 1) * stride; counts[i] the crossings
    made: fewer than n_returns if the orbit left finite values or stopped returning.

    The orbit is continuous: X[i] is the grid state after the last crossing, so a later call
    continues the same trajectory (never restarted at a section point).
    """
    table, scratch = flow_table(flows, h, w), np.empty((flows.shape[0], COLUMNS))
    s = (X[i, 0], X[i, 1], X[i, 2], X[i, 3])
    count, quiet = 0, 0
    patience = 8 * int(2.0 * math.pi / (w[0] * h)) + 64  # steps without a return: eight spring periods
    while count < n_returns and quiet < patience:
        new = step(s, h, table, c)
        if not finite(new):
            break
        made = returned(crossing, flows, s, new, h, scratch, w, c, count, stride, points, i)
        quiet = 0 if made > count else quiet + 1
        count, s = made, new
    X[i, 0], X[i, 1], X[i, 2], X[i, 3] = s
    counts[i] = count


@njit(**INLINE)
def block_returns(block, crossing, flows, lo, hi, X, n_returns, stride, h, c, w, points, counts):
    """returns_orbit for orbits lo..hi-1 together, as structure of arrays (see block_orbits): an
    orbit that has made its returns, stopped returning or left finite values keeps its state
    in X and drops out; its lane goes on being stepped, unread, until the block is done."""
    m = hi - lo
    table, scratch = flow_table(flows, h, w), np.empty((flows.shape[0], COLUMNS))
    Z, Phi, P_z, P_phi = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    before, running = np.empty((m, 4)), np.ones(m, dtype=np.bool_)
    count, quiet = np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int64)
    for i in range(m):
        Z[i], Phi[i], P_z[i], P_phi[i] = X[lo + i, 0], X[lo + i, 1], X[lo + i, 2], X[lo + i, 3]
        before[i, 0], before[i, 1], before[i, 2], before[i, 3] = Z[i], Phi[i], P_z[i], P_phi[i]
    patience = 8 * int(2.0 * math.pi / (w[0] * h)) + 64  # steps without a return: eight spring periods
    alive = m if n_returns > 0 else 0
    while alive > 0:
        block(Z, Phi, P_z, P_phi, h, table, c)
        for i in range(m):
            if not running[i]:
                continue
            s = (before[i, 0], before[i, 1], before[i, 2], before[i, 3])
            new = (Z[i], Phi[i], P_z[i], P_phi[i])
            if finite(new):
                made = returned(crossing, flows, s, new, h, scratch, w, c, count[i], stride, points, lo + i)
                quiet[i] = 0 if made > count[i] else quiet[i] + 1
                count[i] = made
                before[i, 0], before[i, 1], before[i, 2], before[i, 3] = new
            if not finite(new) or count[i] == n_returns or quiet[i] >= patience:
                running[i] = False
                alive -= 1
    for i in range(m):
        X[lo + i, 0], X[lo + i, 1], X[lo + i, 2], X[lo + i, 3] = before[i, 0], before[i, 1], before[i, 2], before[i, 3]
        counts[lo + i] = count[i]


# ---------------------------------------------------------------- tangent vectors


@njit(**INLINE)
def pointwise_tangent_block(tangent_step, Z, Phi, P_z, P_phi, dZ, dPhi, dP_z, dP_phi, h, table, c):
    """A one-orbit tangent step (a Runge-Kutta method's) on each orbit of a block, in place."""
    for i in range(Z.size):
        y = tangent_step((Z[i], Phi[i], P_z[i], P_phi[i]), (dZ[i], dPhi[i], dP_z[i], dP_phi[i]), h, c)
        Z[i], Phi[i], P_z[i], P_phi[i], dZ[i], dPhi[i], dP_z[i], dP_phi[i] = y


@njit(inline="always")
def folded(L, S, M, F, n2, t, h):
    """A tangent vector's growth after a step of h to time t, over which |v|^2 grew by n2:
    L = ln |v| / |v_0| (log_growth), S = sum_k t_k (L_k - L_(k-1)) (weighted), the integral of
    MEGNO's Y = 2 S / t over the steps (megno_sum), max_k L_k (fli)."""
    step = 0.5 * math.log(n2)
    L += step
    S += t * step
    M += 2.0 * S / t * h
    return L, S, M, max(F, L)


@njit(**INLINE)
def tangent_orbits(tangent_block, flows, lo, hi, X, V, done, n1, h, c, w, growth):
    """Orbits lo..hi-1 (rows of X) and their tangent vectors (rows of V, unit length) from step
    done[lo] to n1, together as structure of arrays. After each step the tangent vectors are
    renormalised to unit length and their growth folded in. Renormalising every step costs a
    square root and a division and needs no branch; a value that is not finite stays so, and
    Python reads it off.
    """
    m = hi - lo
    table = flow_table(flows, h, w)
    work = np.empty((12, m))
    Z, Phi, P_z, P_phi, dZ, dPhi, dP_z, dP_phi = work[0], work[1], work[2], work[3], work[4], work[5], work[6], work[7]
    L, S, M, F = work[8], work[9], work[10], work[11]
    for i in range(m):
        Z[i], Phi[i], P_z[i], P_phi[i] = X[lo + i, 0], X[lo + i, 1], X[lo + i, 2], X[lo + i, 3]
        dZ[i], dPhi[i], dP_z[i], dP_phi[i] = V[lo + i, 0], V[lo + i, 1], V[lo + i, 2], V[lo + i, 3]
        g = growth[lo + i]
        L[i], S[i], M[i], F[i] = g.log_growth, g.weighted, g.megno_sum, g.fli
    for n in range(done[lo], n1):
        tangent_block(Z, Phi, P_z, P_phi, dZ, dPhi, dP_z, dP_phi, h, table, c)
        t = (n + 1) * h
        for i in range(m):
            n2 = dZ[i] * dZ[i] + dPhi[i] * dPhi[i] + dP_z[i] * dP_z[i] + dP_phi[i] * dP_phi[i]
            r = 1.0 / math.sqrt(n2)
            dZ[i], dPhi[i], dP_z[i], dP_phi[i] = dZ[i] * r, dPhi[i] * r, dP_z[i] * r, dP_phi[i] * r
            L[i], S[i], M[i], F[i] = folded(L[i], S[i], M[i], F[i], n2, t, h)
    for i in range(m):
        o = lo + i
        X[o, 0], X[o, 1], X[o, 2], X[o, 3] = Z[i], Phi[i], P_z[i], P_phi[i]
        V[o, 0], V[o, 1], V[o, 2], V[o, 3] = dZ[i], dPhi[i], dP_z[i], dP_phi[i]
        g = growth[o]
        g.log_growth, g.weighted, g.megno_sum, g.fli = L[i], S[i], M[i], F[i]
        done[o] = max(done[o], n1)


@njit(**INLINE)
def adaptive_tangent_orbit(tangent_pair, i, X, V, clocks, t_stop, t_end, control, c, growth, counters):
    """Orbit i and its tangent vector (rows of X and V) with an embedded pair's steps until
    t_stop, landing on t_end: the error of the state alone controls the step, and the tangent
    vector takes the same steps. Its growth is folded in as tangent_orbits does."""
    count, clock, g = counters[i], clocks[i], growth[i]
    s = (X[i, 0], X[i, 1], X[i, 2], X[i, 3])
    v = (V[i, 0], V[i, 1], V[i, 2], V[i, 3])
    t, comp, h = clock.t, clock.compensation, clock.h
    L, S, M, F = g.log_growth, g.weighted, g.megno_sum, g.fli
    while t < t_stop:
        h_try, landing = trial(control, h, t, t_end)
        y, err = tangent_pair(s, v, h_try, c)
        new = (y[0], y[1], y[2], y[3])
        norm = error_norm(control, s, new, err)
        if not (norm <= 1.0 and finite(new)):
            h = rejected(control, norm, new, h_try, t, count, clock)
            if count.status != RUNNING:
                break
            continue
        t, comp = accepted(t, comp, h_try, t_end, landing, count, clock)
        n2 = y[4] * y[4] + y[5] * y[5] + y[6] * y[6] + y[7] * y[7]
        r = 1.0 / math.sqrt(n2)
        s, v = new, (y[4] * r, y[5] * r, y[6] * r, y[7] * r)
        L, S, M, F = folded(L, S, M, F, n2, t, h_try)
        if not landing:
            h = h_try * grown(control, norm)
        if t >= t_end:
            break
    X[i, 0], X[i, 1], X[i, 2], X[i, 3] = s
    V[i, 0], V[i, 1], V[i, 2], V[i, 3] = v
    clock.t, clock.compensation, clock.h = t, comp, h
    g.log_growth, g.weighted, g.megno_sum, g.fli = L, S, M, F


# ---------------------------------------------------------------- the entry points: every orbit of the arrays
# Each takes its orbit's driver as a kernel: the generated module's copy of it, compiled once
# and shared by the serial entry point and the one on every core.


@njit(**INLINE)
def run_fixed(fixed_orbit, flows, X, done, n1, h, c, w, probes, env, tail, samples, sampled, counters, crossings):
    """fixed_orbit for every running orbit (row of X) from its done[i] to n1."""
    for i in prange(X.shape[0]):
        if counters[i].status == RUNNING:
            fixed_orbit(flows, i, X, done, n1, h, c, w, probes, env, tail, samples, sampled, counters, crossings)


@njit(**INLINE)
def run_adaptive(adaptive_orbit, X, clocks, t_stop, t_end, control, c, w, probes, env, tail, samples, sampled, counters,
                 crossings):  # fmt: skip
    """adaptive_orbit for every running orbit until t_stop."""
    for i in prange(X.shape[0]):
        if counters[i].status == RUNNING:
            adaptive_orbit(i, X, clocks, t_stop, t_end, control, c, w, probes, env, tail, samples, sampled, counters,
                           crossings)  # fmt: skip


@njit(**INLINE)
def run_blocks(block, crossing, energy, flows, X, done, n1, h, c, w, probes, env, counters, crossings, size):
    """block_orbits over blocks of `size` orbits, one block per core at a time. Inlined here,
    not bound out of line, which runs slower (benchmarks/bench_core.py, docs/performance.md)."""
    for b in prange((X.shape[0] + size - 1) // size):
        block_orbits(block, crossing, energy, flows, b * size, min(X.shape[0], (b + 1) * size), X, done, n1, h, c,
                     w, probes, env, counters, crossings)  # fmt: skip


@njit(**INLINE)
def run_tangents(tangent_block, flows, X, V, done, n1, h, c, w, growth, size):
    """tangent_orbits over blocks of `size` orbits, one block per core at a time."""
    for b in prange((X.shape[0] + size - 1) // size):
        tangent_orbits(tangent_block, flows, b * size, min(X.shape[0], (b + 1) * size), X, V, done, n1, h, c, w, growth)


@njit(**INLINE)
def run_adaptive_tangents(adaptive_tangent_orbit, X, V, clocks, t_stop, t_end, control, c, growth, counters):
    """adaptive_tangent_orbit for every running orbit until t_stop."""
    for i in prange(X.shape[0]):
        if counters[i].status == RUNNING:
            adaptive_tangent_orbit(i, X, V, clocks, t_stop, t_end, control, c, growth, counters)


@njit(**INLINE)
def run_returns(returns_orbit, flows, X, n_returns, stride, h, c, w, points, counts):
    """returns_orbit for every orbit."""
    for i in prange(X.shape[0]):
        returns_orbit(flows, i, X, n_returns, stride, h, c, w, points, counts)


@njit(**INLINE)
def run_block_returns(block, crossing, flows, X, n_returns, stride, h, c, w, points, counts, size):
    """block_returns over blocks of `size` orbits, one block per core at a time."""
    for b in prange((X.shape[0] + size - 1) // size):
        block_returns(block, crossing, flows, b * size, min(X.shape[0], (b + 1) * size), X, n_returns, stride, h, c, w,
                      points, counts)  # fmt: skip
