"""The compiled contract of a system given by its Hamiltonian, and the drivers that run on it.

A system's module (written by eplab.codegen, shown by `eplab kernels show`) provides these
kernels, each on a state s, a tuple laid out (q..., p...), and the coefficient tuple c (the
parameters' values, then the constants derived from them):

    load(X, i) -> s                      row i of an (orbits, 2 d) array as a state
    energy(s, c) -> H
    surface(s, c) -> (g, dg/dt)          the section function, signed so that crossings go up
    fill_table(table, flows, h, c)       a composition's flow table at step h (none for a tableau)
    step(s, h, table, c) -> s            one step of the method
    output(s, h, table, c) -> s          the state as a run reads it: through the flows of the
                                         run's `post` table (a processed method's P^-1), else s
    pair(s, h, c) -> (s, error)          an embedded pair's step and its error estimate
    tangent_step(s, v, h, table, c) -> (s, v)     the step and its exact tangent map on v
    tangent_pair(s, v, h, c) -> (s, v, error)

The drivers below take the kernels they call first, then a few typed records:

- Fixed (flows, table, post, h, c, watch, omega) or Adaptive (flows, table, c, control, watch,
  omega): a run's constants, post the flow table the states pass through as they are read
  (empty but for a processed method), watch what each step folds into the envelope (UNWATCHED,
  ENERGY or MODE; omega the mode's angular frequency);
- Buffers (X, orbit, sample_t, sampled, crossings, envelope, tail): the orbits' states, one
  ORBIT record per orbit (status, clock and counters by name), the requested output times and
  states, the crossings of the section as crossing rows (t, state), the min/max envelope of
  the watched value in time bins (orbits, bins, 2), and the tail: every step's (t, state,
  value) from tail_from on;
- Tangents (V, growth): tangent vectors and their growth (GROWTH).

The entry table ENTRIES says which kernels each entry point binds; eplab.codegen writes one
function per entry into a system's module, so the binding is declared, and readable there.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from eplab.flows import INLINE

# an orbit's status
RUNNING, NONFINITE, STEP_UNDERFLOW = 0, 1, 2
# a tangent vector's growth, folded in step by step (see folded)
GROWTH = np.dtype([(name, np.float64) for name in ("log_growth", "weighted", "megno_sum", "fli")])
# an embedded pair's step-size controller
Control = namedtuple("Control", "rtol atol h_min h_max safety factor_min factor_max exponent")
ORBIT = np.dtype([
    ("status", np.int64), ("accepted", np.int64), ("rejected", np.int64), ("samples", np.int64),
    ("crossings", np.int64), ("returns", np.int64), ("tail", np.int64),  # counters
    ("t", np.float64), ("compensation", np.float64), ("h", np.float64),  # an adaptive orbit's clock
    ("h_min", np.float64), ("h_max", np.float64), ("failed_at", np.float64),
    ("h0", np.float64), ("bin_width", np.float64), ("tail_from", np.float64),  # the watch
    ("mode_cos", np.float64), ("mode_sin", np.float64),  # q[0]'s linear oscillation, for MODE
])  # fmt: skip
# what a run watches at every step (Fixed.watch, Adaptive.watch): nothing, H - H(0), or q[0]
# against its degree of freedom's linear oscillation mode_cos cos(omega t) + mode_sin sin(omega t)
# (the error on a normal mode, where that oscillation is the exact solution)
UNWATCHED, ENERGY, MODE = 0, 1, 2
# |g| at which a crossing counts as located on a method's own partial steps (each a step of the
# method: 1e-13 is far inside any method's error); on a Taylor series, which costs a sum to
# evaluate, the search goes on to round-off
STEP_TOLERANCE = 1e-13
FLOW = np.dtype([("part", np.int64), ("fraction", np.float64)])  # a composition's flows, as data
LANES = 8  # orbits in a block of Taylor's method (eplab.methods.taylor): two AVX2 vectors of doubles


def table_row(degrees: int) -> np.dtype:
    """A row of a flow table at step h: the part, its time, and for a rotation the shears of
    each degree of freedom's turn (eplab.flows.shears)."""
    d = (degrees,)
    return np.dtype([("part", np.int64), ("time", np.float64), ("tan_half", np.float64, d), ("sine", np.float64, d),
                     ("sign", np.float64, d)])  # fmt: skip


def crossing_row(dimension: int) -> np.dtype:
    return np.dtype([("t", np.float64), ("state", np.float64, (dimension,))])


Fixed = namedtuple("Fixed", "flows table post h c watch omega")
Adaptive = namedtuple("Adaptive", "flows table c control watch omega")
Buffers = namedtuple("Buffers", "X orbit sample_t sampled crossings envelope tail")
Tangents = namedtuple("Tangents", "V growth")


@njit(inline="always")
def finite(s):
    """Whether every entry of a state tuple is finite: one test of their sum."""
    total = 0.0
    for x in s:
        total += x
    return math.isfinite(total)


@njit(inline="always")
def hermite(z0, m0, z1, m1, u):
    """The cubic through (0, z0) and (1, z1) with slopes m0, m1, and its slope, at u."""
    p = z0 * (2 * u**3 - 3 * u**2 + 1) + m0 * (u**3 - 2 * u**2 + u) + z1 * (3 * u**2 - 2 * u**3) + m1 * (u**3 - u**2)
    dp = (z1 - z0) * (6 * u - 6 * u**2) + m0 * (3 * u**2 - 4 * u + 1) + m1 * (3 * u**2 - 2 * u)
    return p, dp


# ---------------------------------------------------------------- an embedded pair's step control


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
def rejected(control, norm, new, h_try, t, record):
    """The next step after a rejected one (the status set when it falls below h_min)."""
    record.rejected += 1
    factor = control.factor_min  # a step that left finite values shrinks the most
    if math.isfinite(norm) and finite(new):
        factor = max(factor, control.safety * norm ** (-control.exponent))
    h = h_try * factor
    if h < control.h_min:
        record.status = STEP_UNDERFLOW if finite(new) else NONFINITE
        record.failed_at = t
    return h


@njit(inline="always")
def accepted(t, comp, h_try, target, landing, record):
    """Time after an accepted step: a compensated sum, or the target it landed on."""
    if landing:
        t, comp = target, 0.0
    else:
        y = h_try - comp
        tn = t + y
        comp = (tn - t) - y
        t = tn
        if record.accepted > 0:  # the first step is the starting guess, not the controller's
            record.h_min = min(record.h_min, h_try)
            record.h_max = max(record.h_max, h_try)
    record.accepted += 1
    return t, comp


@njit(inline="always")
def grown(control, norm):
    return control.factor_max if norm == 0.0 else min(control.factor_max, control.safety * norm ** (-control.exponent))


@njit(inline="always")
def controlled(control, s, new, err, h, h_try, landing, t, record):
    """An embedded pair's verdict on the trial step h_try from s to new with error estimate err:
    whether it is accepted, and the step to try next. A rejected step shrinks (the status set
    if it falls below h_min); an accepted one grows, unless it was cut short to land on a
    target, when the controller's step h is kept."""
    norm = error_norm(control, s, new, err)
    if not (norm <= 1.0 and finite(new)):
        return False, rejected(control, norm, new, h_try, t, record)
    return True, (h if landing else h_try * grown(control, norm))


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


@njit(inline="always")
def store(X, i, s):
    for k in range(len(s)):
        X[i, k] = s[k]


@njit(inline="always")
def store_column(W, i, s):
    for k in range(len(s)):
        W[k, i] = s[k]


@njit(**INLINE)
def watched(energy, t, s, run, record, buf, i):
    """Fold orbit i's watched value at time t (run.watch: H(s) - H(0), or q[0] against its
    linear oscillation) into its min/max envelope; from record.tail_from on, keep the row
    (t, state, value) in its tail while there is room. (The arrays are indexed whole: a view of
    an orbit's row would cost a reference count on every step.)"""
    if run.watch == ENERGY:
        v = energy(s, run.c) - record.h0
    else:
        v = s[0] - (math.cos(run.omega * t) * record.mode_cos + math.sin(run.omega * t) * record.mode_sin)
    envelope, tail = buf.envelope, buf.tail
    b = min(int(t / record.bin_width), envelope.shape[1] - 1)
    envelope[i, b, 0] = min(envelope[i, b, 0], v)
    envelope[i, b, 1] = max(envelope[i, b, 1], v)
    n = record.tail
    if t >= record.tail_from and n < tail.shape[1]:
        tail[i, n, 0] = t
        for k in range(len(s)):
            tail[i, n, k + 1] = s[k]
        tail[i, n, len(s) + 1] = v
        record.tail = n + 1


# ---------------------------------------------------------------- the section g = 0, going up


@njit(**INLINE)
def partial(step, fill_table, s, tau, run, scratch):
    """The method's own step of length tau (for samples and crossings, between grid points)."""
    return step(s, tau, fill_table(scratch, run.flows, tau, run.c), run.c)


@njit(**INLINE)
def crossing(step, fill_table, surface, s, new, h, run, scratch, tolerance):
    """(tau, state) where the method's own step from s meets g = 0 going up within (0, h], or
    tau = -1. A sign change of g brackets it; without one, g may have risen through 0 and
    fallen back within the step, which the Hermite cubic of g and dg/dt at both ends tells,
    and its peak brackets it. Then Newton steps on tau with dg/dtau, bisection where they
    leave the bracket, each evaluation a partial step of the method, until |g| <= tolerance or
    Newton's correction falls to round-off."""
    g0, r0 = surface(s, run.c)
    g1, r1 = surface(new, run.c)
    a, b = 0.0, h
    if not (g0 < 0.0 <= g1):
        if not (g0 < 0.0 and g1 < 0.0 and r0 > 0.0 and r1 < 0.0):
            return -1.0, s
        m0, m1 = r0 * h, r1 * h
        qa = 6.0 * g0 + 3.0 * m0 - 6.0 * g1 + 3.0 * m1
        qb = -6.0 * g0 - 4.0 * m0 + 6.0 * g1 - 2.0 * m1
        if qa == 0.0:
            u = -m0 / qb
        else:
            root = math.sqrt(max(qb * qb - 4.0 * qa * m0, 0.0))
            u = (-qb - root) / (2.0 * qa)
            if not 0.0 < u < 1.0:
                u = (-qb + root) / (2.0 * qa)
        if hermite(g0, m0, g1, m1, u)[0] <= 0.0:
            return -1.0, s
        peak = partial(step, fill_table, s, u * h, run, scratch)
        g1, r1 = surface(peak, run.c)
        if g1 < 0.0:
            return -1.0, s
        b = u * h
    tau = g0 * b / (g0 - g1)
    y = new
    for _ in range(60):
        y = partial(step, fill_table, s, tau, run, scratch)
        g, r = surface(y, run.c)
        if abs(g) <= tolerance or b - a <= 4e-16 * h:
            break
        if g < 0.0:
            a = tau
        else:
            b = tau
        newton = tau - g / r if r > 0.0 else -1.0
        if abs(newton - tau) <= 4e-16 * h:
            break
        tau = newton if a < newton < b else 0.5 * (a + b)
    return tau, y


@njit(inline="always")
def crosses_up(g0, r0, g1, r1):
    """Whether a step with the section's (g, dg/dt) = (g0, r0) at its start and (g1, r1) at its
    end can hold an upward crossing (decided without a partial step)."""
    return g0 < 0.0 and (g1 >= 0.0 or (r0 > 0.0 and r1 < 0.0))


@njit(inline="always")
def may_cross(surface, s, new, c):
    """Whether a step from s to new can hold an upward crossing."""
    g0, r0 = surface(s, c)
    g1, r1 = surface(new, c)
    return crosses_up(g0, r0, g1, r1)


@njit(inline="always")
def keep(crossings, i, record, t, y):
    """The crossing (t, y) as orbit i's next crossing row, while there is room."""
    n = record.crossings
    if n < crossings.shape[1]:
        row = crossings[i, n]
        row.t = t
        for k in range(len(y)):
            row.state[k] = y[k]
        record.crossings = n + 1


@njit(**INLINE)
def kept(step, fill_table, surface, t, s, new, h, run, scratch, crossings, i, record, tolerance=STEP_TOLERANCE):
    """Keep orbit i's upward crossing in the step from s (at time t) to new, if there is one and room."""
    if may_cross(surface, s, new, run.c):
        located(step, fill_table, surface, t, s, new, h, run, scratch, crossings, i, record, tolerance)


@njit(**INLINE)
def located(step, fill_table, surface, t, s, new, h, run, scratch, crossings, i, record, tolerance=STEP_TOLERANCE):
    """kept, for a step that crosses_up has already said may cross."""
    tau, y = crossing(step, fill_table, surface, s, new, h, run, scratch, tolerance)
    if tau >= 0.0:
        keep(crossings, i, record, t + tau, y)


# ---------------------------------------------------------------- orbits


@njit(**INLINE)
def fixed_orbit(step, output, fill_table, energy, surface, load, i, n1, run, buf):
    """Orbit i from its step record.accepted to n1 at t = n h; samples by partial steps from
    the grid point before them; the section's crossings if buf has room for them."""
    record = buf.orbit[i]
    scratch = np.empty_like(run.table)
    s = load(buf.X, i)
    k = record.samples
    next_sample = buf.sample_t[k] if k < buf.sample_t.size else np.inf
    sectioning = buf.crossings.shape[1] > 0
    h = run.h
    for n in range(record.accepted, n1):
        t = n * h
        while next_sample < t + h * (1.0 - 1e-9):
            tau = next_sample - t
            y = output(partial(step, fill_table, s, tau, run, scratch) if tau > 1e-9 * h else s, h, run.post, run.c)
            for q in range(len(y)):
                buf.sampled[i, k, q] = y[q]
            k += 1
            next_sample = buf.sample_t[k] if k < buf.sample_t.size else np.inf
        new = step(s, h, run.table, run.c)
        if not finite(new):
            record.status = NONFINITE
            record.failed_at = t + h
            break
        if sectioning:  # g at both ends of the step: kept in locals across steps, it slowed SI from 75 to 111 ns
            kept(step, fill_table, surface, t, s, new, h, run, scratch, buf.crossings, i, record)
        s = new
        record.accepted = n + 1
        if run.watch != UNWATCHED:
            watched(energy, (n + 1) * h, output(s, h, run.post, run.c), run, record, buf, i)
    store(buf.X, i, s)
    record.samples = k


@njit(**INLINE)
def block_orbits(step_block, step, output, fill_table, energy, surface, load, column, lo, hi, n1, run, buf):
    """Orbits lo..hi-1 at fixed steps to n1 together, as the columns of a block (coordinates,
    orbits): a composition's flows each one SIMD loop over them; then each orbit's checks,
    crossings and energy watch. No samples (fixed_orbit takes those). The running orbits of a
    block share their step count. The states before the step are a copy of the block made by
    one loop, and the section's g, dg/dt at the step's start are kept per orbit."""
    m, D = hi - lo, buf.X.shape[1]
    W, before = np.empty((D, m)), np.empty((D, m))
    running = np.empty(m, dtype=np.bool_)
    g0, r0 = np.empty(m), np.empty(m)
    for i in range(m):
        store_column(W, i, load(buf.X, lo + i))
        running[i] = buf.orbit[lo + i].status == RUNNING
        g0[i], r0[i] = surface(column(W, i), run.c)
    alive = running.sum()
    scratch = np.empty_like(run.table)
    h = run.h
    sectioning = buf.crossings.shape[1] > 0
    steps = buf.orbit[lo].accepted
    for n in range(steps, n1):
        if alive == 0:
            break
        before[:] = W
        step_block(W, h, run.table, run.c)
        for i in range(m):
            if not running[i]:
                continue
            o = lo + i
            new = column(W, i)
            if not finite(new):
                running[i] = False
                alive -= 1
                record = buf.orbit[o]
                record.status, record.failed_at, record.accepted = NONFINITE, (n + 1) * h, n
                store(buf.X, o, column(before, i))
                continue
            if sectioning:
                g1, r1 = surface(new, run.c)
                if crosses_up(g0[i], r0[i], g1, r1):
                    located(step, fill_table, surface, n * h, column(before, i), new, h, run, scratch, buf.crossings, o,
                            buf.orbit[o])  # fmt: skip
                g0[i], r0[i] = g1, r1
            if run.watch != UNWATCHED:
                watched(energy, (n + 1) * h, output(new, h, run.post, run.c), run, buf.orbit[o], buf, o)
        steps = n + 1
    for i in range(m):
        if running[i]:
            buf.orbit[lo + i].accepted = steps
            store(buf.X, lo + i, column(W, i))


@njit(inline="always")
def landing_target(buf, record, t_end):
    """Where a step of an orbit that picks its steps must land next: its next sample time, or t_end."""
    k = record.samples
    return min(t_end, buf.sample_t[k]) if k < buf.sample_t.size else t_end


@njit(inline="always")
def landed(buf, i, record, t, s):
    """Keep s as orbit i's next sample if a step has just landed on its time."""
    k = record.samples
    if k < buf.sample_t.size and t == buf.sample_t[k]:
        for q in range(len(s)):
            buf.sampled[i, k, q] = s[q]
        record.samples = k + 1


@njit(**INLINE)
def adaptive_orbit(pair, step, fill_table, energy, surface, load, i, t_stop, t_end, run, buf):
    """Orbit i with an embedded pair's steps under error control until t_stop, landing on the
    sample times and on t_end; time a compensated sum of the accepted steps; the section's
    crossings if buf has room for them."""
    record = buf.orbit[i]
    scratch = np.empty_like(run.table)
    control = run.control
    s = load(buf.X, i)
    t, comp, h = record.t, record.compensation, record.h
    while t < t_stop:
        target = landing_target(buf, record, t_end)
        h_try, landing = trial(control, h, t, target)
        new, err = pair(s, h_try, run.c)
        ok, h = controlled(control, s, new, err, h, h_try, landing, t, record)
        if not ok:
            if record.status != RUNNING:
                break
            continue
        if buf.crossings.shape[1] > 0:
            kept(step, fill_table, surface, t, s, new, h_try, run, scratch, buf.crossings, i, record)
        t, comp = accepted(t, comp, h_try, target, landing, record)
        s = new
        if landing:
            landed(buf, i, record, t, s)
        if run.watch != UNWATCHED:
            watched(energy, t, s, run, record, buf, i)
        if t >= t_end:
            break
    store(buf.X, i, s)
    record.t, record.compensation, record.h = t, comp, h


@njit(**INLINE)
def returned(step, fill_table, surface, s, new, t, h, run, scratch, crossings, i, record, stride) -> bool:
    """Whether the step from s (at time t) to new, which crosses_up says may cross the section,
    does: counted in record.returns, and kept as a crossing row if it is a stride-th one."""
    tau, y = crossing(step, fill_table, surface, s, new, h, run, scratch, STEP_TOLERANCE)
    if tau < 0.0:
        return False
    record.returns += 1
    if record.returns % stride == 0:
        keep(crossings, i, record, t + tau, y)
    return True


@njit(**INLINE)
def returns_orbit(step, fill_table, surface, load, i, n_returns, stride, patience, run, buf):
    """Fixed steps of orbit i until its n_returns-th upward crossing (record.returns counts
    them), every stride-th of them kept in buf.crossings[i]; or until `patience` steps pass
    without one, or it leaves finite values. The orbit goes on from where it is: a later call
    continues the same trajectory, never restarted at a section point. The step count and the
    section's g, dg/dt at the step's start are kept in locals: the record's step count is
    written at the end, not every step."""
    record = buf.orbit[i]
    scratch = np.empty_like(run.table)
    s = load(buf.X, i)
    g0, r0 = surface(s, run.c)
    quiet, n = 0, record.accepted
    h = run.h
    while record.returns < n_returns and quiet < patience:
        new = step(s, h, run.table, run.c)
        if not finite(new):
            record.status = NONFINITE
            break
        g1, r1 = surface(new, run.c)
        made = crosses_up(g0, r0, g1, r1) and returned(step, fill_table, surface, s, new, n * h, h, run, scratch,
                                                       buf.crossings, i, record, stride)  # fmt: skip
        quiet = 0 if made else quiet + 1
        s, g0, r0 = new, g1, r1
        n += 1
    record.accepted = n
    store(buf.X, i, s)


@njit(**INLINE)
def block_returns(step_block, step, fill_table, surface, load, column, lo, hi, n_returns, stride, patience, run, buf):
    """returns_orbit for orbits lo..hi-1 together, as the columns of a block (see block_orbits):
    an orbit that has made its returns, stopped returning or left finite values is written back
    and drops out; its column goes on being stepped, unread, until the block is done. Per orbit
    the steps taken here and the section's g, dg/dt at the step's start are kept in arrays, and
    the states before the step in a copy of the block made by one loop."""
    m, D = hi - lo, buf.X.shape[1]
    W, before = np.empty((D, m)), np.empty((D, m))
    running = np.empty(m, dtype=np.bool_)
    quiet = np.zeros(m, dtype=np.int64)
    start = np.empty(m, dtype=np.int64)
    g0, r0 = np.empty(m), np.empty(m)
    for i in range(m):
        store_column(W, i, load(buf.X, lo + i))
        record = buf.orbit[lo + i]
        running[i] = record.status == RUNNING and record.returns < n_returns
        start[i] = record.accepted
        g0[i], r0[i] = surface(column(W, i), run.c)
    alive = running.sum()
    scratch = np.empty_like(run.table)
    h = run.h
    n = 0  # the steps of the block so far
    while alive > 0:
        before[:] = W
        step_block(W, h, run.table, run.c)
        for i in range(m):
            if not running[i]:
                continue
            o = lo + i
            new = column(W, i)
            if not finite(new):
                record = buf.orbit[o]
                record.status, record.accepted = NONFINITE, start[i] + n
                running[i] = False
                alive -= 1
                store(buf.X, o, column(before, i))
                continue
            g1, r1 = surface(new, run.c)
            made = crosses_up(g0[i], r0[i], g1, r1) and returned(
                step, fill_table, surface, column(before, i), new, (start[i] + n) * h, h, run, scratch, buf.crossings, o,
                buf.orbit[o], stride)  # fmt: skip
            g0[i], r0[i] = g1, r1
            quiet[i] = 0 if made else quiet[i] + 1
            if buf.orbit[o].returns >= n_returns or quiet[i] >= patience:
                buf.orbit[o].accepted = start[i] + n + 1
                running[i] = False
                alive -= 1
                store(buf.X, o, new)
        n += 1


@njit(inline="always")
def renormalised(V, i, w) -> float:
    """The tangent vector w into row i of V at unit length; |w|^2, for its growth. A value that
    is not finite stays so, and Python reads it off."""
    n2 = 0.0
    for x in w:
        n2 += x * x
    store(V, i, w)
    r = 1.0 / math.sqrt(n2)
    for k in range(len(w)):
        V[i, k] *= r
    return n2


@njit(**INLINE)
def tangent_orbit(tangent_step, load, i, n1, run, buf, tangents):
    """Orbit i and its tangent vector at fixed steps to n1, the vector renormalised each step
    and its growth folded in (folded: MEGNO, FLI, Lyapunov)."""
    record, g = buf.orbit[i], tangents.growth[i]
    s, v = load(buf.X, i), load(tangents.V, i)
    L, S, M, F = g.log_growth, g.weighted, g.megno_sum, g.fli
    h = run.h
    for n in range(record.accepted, n1):
        s, w = tangent_step(s, v, h, run.table, run.c)
        n2 = renormalised(tangents.V, i, w)
        v = load(tangents.V, i)
        L, S, M, F = folded(L, S, M, F, n2, (n + 1) * h, h)
    record.accepted = max(record.accepted, n1)
    store(buf.X, i, s)
    store(tangents.V, i, v)
    g.log_growth, g.weighted, g.megno_sum, g.fli = L, S, M, F


@njit(**INLINE)
def tangent_blocks(tangent_step_block, load, column, lo, hi, n1, run, buf, tangents):
    """tangent_orbit for orbits lo..hi-1 together, as the columns of a block: each flow and its
    Jacobian one SIMD loop over them, then each vector renormalised and its growth folded in.
    The block's orbits share their step count."""
    m, D = hi - lo, buf.X.shape[1]
    W, U = np.empty((D, m)), np.empty((D, m))
    L, S, M, F = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    for i in range(m):
        store_column(W, i, load(buf.X, lo + i))
        store_column(U, i, load(tangents.V, lo + i))
        g = tangents.growth[lo + i]
        L[i], S[i], M[i], F[i] = g.log_growth, g.weighted, g.megno_sum, g.fli
    n2, r = np.empty(m), np.empty(m)
    h = run.h
    for n in range(buf.orbit[lo].accepted, n1):
        tangent_step_block(W, U, h, run.table, run.c)
        # |v|^2, 1 / |v| and the renormalised vectors, each a loop over the orbits (SIMD lanes)
        n2[:] = 0.0
        for k in range(D):
            for i in range(m):
                n2[i] += U[k, i] * U[k, i]
        for i in range(m):
            r[i] = 1.0 / math.sqrt(n2[i])
        for k in range(D):
            for i in range(m):
                U[k, i] *= r[i]
        for i in range(m):
            L[i], S[i], M[i], F[i] = folded(L[i], S[i], M[i], F[i], n2[i], (n + 1) * h, h)
    for i in range(m):
        record, g = buf.orbit[lo + i], tangents.growth[lo + i]
        record.accepted = max(record.accepted, n1)
        store(buf.X, lo + i, column(W, i))
        store(tangents.V, lo + i, column(U, i))
        g.log_growth, g.weighted, g.megno_sum, g.fli = L[i], S[i], M[i], F[i]


@njit(**INLINE)
def adaptive_tangent_orbit(tangent_pair, load, i, t_stop, t_end, run, buf, tangents):
    """Orbit i and its tangent vector under an embedded pair's error control on the state
    alone; the tangent vector takes the same steps."""
    record, g = buf.orbit[i], tangents.growth[i]
    control = run.control
    s, v = load(buf.X, i), load(tangents.V, i)
    t, comp, h = record.t, record.compensation, record.h
    L, S, M, F = g.log_growth, g.weighted, g.megno_sum, g.fli
    while t < t_stop:
        h_try, landing = trial(control, h, t, t_end)
        new, w, err = tangent_pair(s, v, h_try, run.c)
        ok, h = controlled(control, s, new, err, h, h_try, landing, t, record)
        if not ok:
            if record.status != RUNNING:
                break
            continue
        t, comp = accepted(t, comp, h_try, t_end, landing, record)
        n2 = renormalised(tangents.V, i, w)
        s, v = new, load(tangents.V, i)
        L, S, M, F = folded(L, S, M, F, n2, t, h_try)
        if t >= t_end:
            break
    store(buf.X, i, s)
    record.t, record.compensation, record.h = t, comp, h
    g.log_growth, g.weighted, g.megno_sum, g.fli = L, S, M, F


# ---------------------------------------------------------------- entry points: orbits lo..hi-1
# Serial and free of the GIL: eplab.engine runs blocks of orbits on threads, one per core.
# (numba's parallel loops lose writes into arrays held in a record, so the records stay out of them.)


@njit(**INLINE)
def run_fixed(step, output, fill_table, energy, surface, load, lo, hi, n1, run, buf):
    for i in range(lo, hi):
        if buf.orbit[i].status == RUNNING:
            fixed_orbit(step, output, fill_table, energy, surface, load, i, n1, run, buf)


@njit(**INLINE)
def run_adaptive(pair, step, fill_table, energy, surface, load, lo, hi, t_stop, t_end, run, buf):
    for i in range(lo, hi):
        if buf.orbit[i].status == RUNNING:
            adaptive_orbit(pair, step, fill_table, energy, surface, load, i, t_stop, t_end, run, buf)


@njit(**INLINE)
def run_returns(step, fill_table, surface, load, lo, hi, n_returns, stride, patience, run, buf):
    for i in range(lo, hi):
        if buf.orbit[i].status == RUNNING:
            returns_orbit(step, fill_table, surface, load, i, n_returns, stride, patience, run, buf)


@njit(**INLINE)
def run_tangents(tangent_step, load, lo, hi, n1, run, buf, tangents):
    for i in range(lo, hi):
        tangent_orbit(tangent_step, load, i, n1, run, buf, tangents)


@njit(**INLINE)
def run_adaptive_tangents(tangent_pair, load, lo, hi, t_stop, t_end, run, buf, tangents):
    for i in range(lo, hi):
        if buf.orbit[i].status == RUNNING:
            adaptive_tangent_orbit(tangent_pair, load, i, t_stop, t_end, run, buf, tangents)


# ---------------------------------------------------------------- self-stepping methods (Taylor's)
# The method's kernel fills the coefficient array W of its series at s and says the step they
# allow; `dense` sums the series at any tau in it (the "step" the crossing search calls, with W
# as its table: crossings are found on the series, with no further step).


@njit(**INLINE)
def taylor_orbit(taylor, dense, fill_table, energy, surface, load, rows_n, i, t_stop, t_end, order, run, buf):
    """Orbit i with the method's own steps until t_stop, landing on the sample times and t_end."""
    record = buf.orbit[i]
    W = np.empty((rows_n, order + 1))
    s = load(buf.X, i)
    t, comp = record.t, record.compensation
    while t < t_stop:
        target = landing_target(buf, record, t_end)
        h_try, landing = trial(run.control, taylor(s, order, W, run.c), t, target)
        new = dense(s, h_try, W, run.c)
        if not finite(new):
            record.status = NONFINITE
            record.failed_at = t
            break
        if buf.crossings.shape[1] > 0:
            kept(dense, fill_table, surface, t, s, new, h_try, run, W, buf.crossings, i, record, 0.0)  # on the series: to round-off
        t, comp = accepted(t, comp, h_try, target, landing, record)
        s = new
        if landing:
            landed(buf, i, record, t, s)
        if run.watch != UNWATCHED:
            watched(energy, t, s, run, record, buf, i)
        if t >= t_end:
            break
    store(buf.X, i, s)
    record.t, record.compensation = t, comp


@njit(**INLINE)
def taylor_tangent_orbit(tangent_taylor, dense_tangent, load, rows_n, i, t_stop, t_end, order, run, buf, tangents):
    """Orbit i and its tangent vector on the series of the variational equations; the step
    from the state's coefficients alone."""
    record, g = buf.orbit[i], tangents.growth[i]
    W = np.empty((rows_n, order + 1))
    s, v = load(buf.X, i), load(tangents.V, i)
    t, comp = record.t, record.compensation
    L, S, M, F = g.log_growth, g.weighted, g.megno_sum, g.fli
    while t < t_stop:
        h_try, landing = trial(run.control, tangent_taylor(s, v, order, W, run.c), t, t_end)
        new, w = dense_tangent(h_try, W)
        if not finite(new):
            record.status = NONFINITE
            record.failed_at = t
            break
        t, comp = accepted(t, comp, h_try, t_end, landing, record)
        n2 = renormalised(tangents.V, i, w)
        s, v = new, load(tangents.V, i)
        L, S, M, F = folded(L, S, M, F, n2, t, h_try)
        if t >= t_end:
            break
    store(buf.X, i, s)
    store(tangents.V, i, v)
    record.t, record.compensation = t, comp
    g.log_growth, g.weighted, g.megno_sum, g.fli = L, S, M, F


@njit(inline="always")
def summed(W, h, S):
    """Each lane's series summed at its own step: column l of S becomes sum_i W[k, i, l] h[l]^i
    (Horner, as `dense` sums one orbit's), the lanes innermost."""
    order = W.shape[1] - 1
    for k in range(S.shape[0]):
        for l in range(S.shape[1]):
            S[k, l] = W[k, order, l]
        for i in range(order - 1, -1, -1):
            for l in range(S.shape[1]):
                S[k, l] = S[k, l] * h[l] + W[k, i, l]


@njit(**INLINE)
def taylor_lanes(taylor_block, dense, fill_table, energy, surface, load, column, rows_n, lo, hi, t_stop, t_end, order, run,
                 buf):  # fmt: skip
    """Orbits lo..hi-1 by Taylor's method together, as the lanes of one block (heyoka's batch
    mode): every recurrence one SIMD loop over them, each lane its own step from its own
    coefficients. Then each orbit's checks, crossings (on its series) and energy watch; a lane
    that has reached t_stop idles at a step of 0, and so do the lanes a block of fewer than
    LANES orbits leaves empty (holding the first orbit's state). No samples (taylor_orbit takes
    those)."""
    m, D = hi - lo, buf.X.shape[1]
    S, before = np.empty((D, LANES)), np.empty((D, LANES))
    W = np.empty((rows_n, order + 1, LANES))
    h, t, comp = np.zeros(LANES), np.empty(m), np.empty(m)
    active = np.empty(m, dtype=np.bool_)
    landing = np.zeros(m, dtype=np.bool_)
    for i in range(LANES):
        store_column(S, i, load(buf.X, lo + min(i, m - 1)))
    for i in range(m):
        t[i], comp[i] = buf.orbit[lo + i].t, buf.orbit[lo + i].compensation
    before[:] = S
    sectioning = buf.crossings.shape[1] > 0
    while True:
        alive = 0
        for i in range(m):
            active[i] = buf.orbit[lo + i].status == RUNNING and t[i] < t_stop
            alive += active[i]
        if alive == 0:
            break
        taylor_block(S, order, W, run.c, h)
        for i in range(m):
            h[i], landing[i] = trial(run.control, h[i], t[i], t_end) if active[i] else (0.0, False)
        summed(W, h, S)
        for i in range(m):
            if not active[i]:
                continue
            o = lo + i
            record = buf.orbit[o]
            s, new = column(before, i), column(S, i)
            if not finite(new):  # the orbit keeps its last finite state; its lane idles
                record.status, record.failed_at = NONFINITE, t[i]
                store(buf.X, o, s)
                continue
            if sectioning:
                kept(dense, fill_table, surface, t[i], s, new, h[i], run, W[:, :, i], buf.crossings, o, record, 0.0)
            t[i], comp[i] = accepted(t[i], comp[i], h[i], t_end, landing[i], record)
            if run.watch != UNWATCHED:
                watched(energy, t[i], new, run, record, buf, o)
            store_column(before, i, new)
    for i in range(m):
        if buf.orbit[lo + i].status == RUNNING:
            store(buf.X, lo + i, column(S, i))
        buf.orbit[lo + i].t, buf.orbit[lo + i].compensation = t[i], comp[i]


@njit(**INLINE)
def run_taylor_blocks(taylor_block, dense, fill_table, energy, surface, load, column, rows_n, lo, hi, t_stop, t_end, order,
                      run, buf):  # fmt: skip
    for b in range(lo, hi, LANES):
        taylor_lanes(taylor_block, dense, fill_table, energy, surface, load, column, rows_n, b, min(b + LANES, hi), t_stop,
                     t_end, order, run, buf)  # fmt: skip


@njit(**INLINE)
def run_taylor(taylor, dense, fill_table, energy, surface, load, rows_n, lo, hi, t_stop, t_end, order, run, buf):
    for i in range(lo, hi):
        if buf.orbit[i].status == RUNNING:
            taylor_orbit(taylor, dense, fill_table, energy, surface, load, rows_n, i, t_stop, t_end, order, run, buf)


@njit(**INLINE)
def run_taylor_tangents(tangent_taylor, dense_tangent, load, rows_n, lo, hi, t_stop, t_end, order, run, buf, tangents):
    for i in range(lo, hi):
        if buf.orbit[i].status == RUNNING:
            taylor_tangent_orbit(tangent_taylor, dense_tangent, load, rows_n, i, t_stop, t_end, order, run, buf,
                                 tangents)  # fmt: skip


@njit(**INLINE)
def flow_table(fill_table, table, rows, h, c):
    fill_table(table, rows, h, c)


@njit(**INLINE)
def flowed(output, load, X, table, h, c):
    """Every row of X through the flows of `table` at step h, in place (a processor's, once)."""
    for i in range(X.shape[0]):
        store(X, i, output(load(X, i), h, table, c))


@njit(**INLINE)
def watched_rows(energy, load, t, X, run, buf):
    """watched() at each (t[k], X[k]) of orbit 0: a trajectory computed elsewhere (scipy's)."""
    record = buf.orbit[0]
    for k in range(t.size):
        watched(energy, t[k], load(X, k), run, record, buf, 0)


@njit(**INLINE)
def energies(energy, load, X, c):
    out = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        out[i] = energy(load(X, i), c)
    return out


@njit(**INLINE)
def fields(field, load, X, c):
    out = np.empty_like(X)
    for i in range(X.shape[0]):
        store(out, i, field(load(X, i), c))
    return out


Entry = namedtuple("Entry", "name driver kernels arguments")
# what each entry point of a system's module binds, in the driver's order, and what Python passes it
ENTRIES = (
    Entry("run_fixed", run_fixed, ("step", "output", "fill_table", "energy", "surface", "load"), "lo, hi, n1, run, buf"),
    Entry("run_blocks", block_orbits, ("step_block", "step", "output", "fill_table", "energy", "surface", "load", "column"),
          "lo, hi, n1, run, buf"),
    Entry("run_adaptive", run_adaptive, ("pair", "step", "fill_table", "energy", "surface", "load"),
          "lo, hi, t_stop, t_end, run, buf"),
    Entry("run_returns", run_returns, ("step", "fill_table", "surface", "load"), "lo, hi, n_returns, stride, patience, run, buf"),
    Entry("run_block_returns", block_returns, ("step_block", "step", "fill_table", "surface", "load", "column"),
          "lo, hi, n_returns, stride, patience, run, buf"),
    Entry("run_tangents", run_tangents, ("tangent_step", "load"), "lo, hi, n1, run, buf, tangents"),
    Entry("run_tangent_blocks", tangent_blocks, ("tangent_step_block", "load", "column"), "lo, hi, n1, run, buf, tangents"),
    Entry("run_adaptive_tangents", run_adaptive_tangents, ("tangent_pair", "load"), "lo, hi, t_stop, t_end, run, buf, tangents"),
    Entry("run_taylor", run_taylor, ("taylor", "dense", "fill_table", "energy", "surface", "load", "TAYLOR_ROWS"),
          "lo, hi, t_stop, t_end, order, run, buf"),
    Entry("run_taylor_blocks", run_taylor_blocks, ("taylor_block", "dense", "fill_table", "energy", "surface", "load",
                                                   "column", "TAYLOR_BLOCK_ROWS"), "lo, hi, t_stop, t_end, order, run, buf"),
    Entry("run_taylor_tangents", run_taylor_tangents, ("tangent_taylor", "dense_tangent", "load", "TANGENT_TAYLOR_ROWS"),
          "lo, hi, t_stop, t_end, order, run, buf, tangents"),
    Entry("flow_table", flow_table, ("fill_table",), "table, rows, h, c"),
    Entry("flowed", flowed, ("output", "load"), "X, table, h, c"),
    Entry("energies", energies, ("energy", "load"), "X, c"),
    Entry("watched_rows", watched_rows, ("energy", "load"), "t, X, run, buf"),
    Entry("fields", fields, ("field", "load"), "X, c"),
)
