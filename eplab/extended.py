"""Taylor's method in extended precision: a reference that judges errors down to 1e-15.

The series of eplab.methods.taylor (the same decomposition of the field, recurrences, order and
step rule), written as plain Python over a wider number type than double:

- numpy's long double where it is wider (the x87 80-bit format on x86-64 Linux: a 64-bit
  mantissa, eps 1.1e-19);
- otherwise mpmath's floats (where long double is double, as on arm64 macOS), slower.

The time is summed in the same precision, and the last step lands on t_end exactly. The
parameters' constants are the doubles every compiled method uses, so the reference solves the
same problem to a smaller error. Its own error is estimated by a second run at a tolerance a
thousand times smaller (a higher order, shorter steps). tests/test_taylor.py checks it against
mpmath at 40 digits over a short stretch.

Nothing here is compiled: a run to t = 1000 on a 2-degree-of-freedom polynomial field takes
seconds, which a reference computed once per orbit affords.
"""

from __future__ import annotations

import math
import types
from dataclasses import dataclass

import numpy as np

from eplab.methods.taylor import Taylor, _series, order_for
from eplab.system import System

TOLERANCE = 1e-20  # order 25; long double's own rounding is 1.1e-19
WIDE = np.finfo(np.longdouble).nmant > np.finfo(np.float64).nmant


@dataclass(frozen=True)
class Arithmetic:
    """A number type and the functions the series' source calls on it."""

    name: str
    number: object  # float -> the type
    math: types.SimpleNamespace
    array: object  # shape -> an array of the type


def long_double() -> Arithmetic:
    functions = types.SimpleNamespace(exp=np.exp, sin=np.sin, cos=np.cos, sqrt=np.sqrt, log=np.log, e=math.e,
                                      pi=np.longdouble(np.pi), inf=math.inf)  # fmt: skip
    return Arithmetic("long double (64-bit mantissa)", np.longdouble, functions,
                      lambda shape: np.zeros(shape, dtype=np.longdouble))  # fmt: skip


def multiple_precision(digits: int) -> Arithmetic:
    """mpmath's floats at `digits` decimal digits, in a context of their own (mpmath's global
    precision, which sympy shares, is left alone)."""
    import mpmath

    ctx = mpmath.MPContext()
    ctx.dps = digits
    functions = types.SimpleNamespace(exp=ctx.exp, sin=ctx.sin, cos=ctx.cos, sqrt=ctx.sqrt, log=ctx.log, e=math.e,
                                      pi=ctx.pi, inf=math.inf)  # fmt: skip
    return Arithmetic(f"mpmath at {digits} digits", ctx.mpf, functions, lambda shape: np.full(shape, ctx.mpf(0), dtype=object))


def default_arithmetic() -> Arithmetic:
    return long_double() if WIDE else multiple_precision(24)


@dataclass(frozen=True)
class Reference:
    state: np.ndarray  # at t_end, rounded to double
    wide: tuple  # the same in the arithmetic's own numbers
    samples: np.ndarray  # (len(times), dimension): the states at the times asked for, on the series
    steps: int
    order: int
    how: str


def series(system: System, arithmetic: Arithmetic):
    """The function (s, order, W, c) -> h of the system's series in this arithmetic, and the
    rows of W it fills."""
    rows, source = _series("taylor", system, list(system.state), list(system.field), system.dimension)
    namespace = {"math": arithmetic.math, "dot": np.dot}
    exec(rows + "\n" + source, namespace)  # noqa: S102 -- source written from the system's sympy field
    return namespace["taylor"], namespace["TAYLOR_ROWS"]


def integrate(system: System, x0, t_end: float, *, times=(), tolerance: float = TOLERANCE,
              arithmetic: Arithmetic | None = None, stop=None, progress=None) -> Reference | None:  # fmt: skip
    """The state at t_end from x0 by Taylor's method in extended precision, and at `times`
    (sorted, within [0, t_end]) on the series of the step that holds each; None if `stop` (a
    threading.Event) is set on the way. progress(fraction of t_end) is called every hundred
    steps."""
    from eplab import codegen

    arithmetic = arithmetic or default_arithmetic()
    kind = arithmetic.number
    order = min(order_for(tolerance), 2 * Taylor.max_order)
    taylor, rows = series(system, arithmetic)
    c = [kind(float(v)) for v in codegen.library(system).coefficients(system.values)]
    W = arithmetic.array((rows, order + 1))
    s = [kind(float(v)) for v in np.asarray(x0, dtype=float)]
    t, end = kind(0.0), kind(float(t_end))
    wanted = [kind(float(x)) for x in np.sort(np.asarray(times, dtype=float))]
    samples = np.full((len(wanted), system.dimension), np.nan)
    k = 0
    while k < len(wanted) and wanted[k] <= t:
        samples[k], k = np.asarray(x0, dtype=float), k + 1
    steps = 0
    while t < end:
        if stop is not None and stop.is_set():
            return None
        h = kind(float(taylor(s, order, W, c)))
        if not h > 0:
            raise ArithmeticError(f"Taylor's series allow no step at t = {float(t):g}")
        last = t + h >= end
        if last:
            h = end - t
        while k < len(wanted) and wanted[k] <= t + h:
            samples[k] = [float(_horner(W[q], wanted[k] - t)) for q in range(system.dimension)]
            k += 1
        s = [_horner(W[q], h) for q in range(system.dimension)]
        t = end if last else t + h
        steps += 1
        if progress is not None and steps % 100 == 0:
            progress(float(t / end))
    state = np.array([float(x) for x in s])
    return Reference(state, tuple(s), samples, steps, order, f"Taylor's method in {arithmetic.name}, order {order}, "
                                          f"tolerance {tolerance:.0e}, {steps} steps")  # fmt: skip


def _horner(row, h):
    y = row[-1]
    for a in row[-2::-1]:
        y = y * h + a
    return y


def estimate(system: System, x0, t_end: float, tolerance: float = TOLERANCE, stop=None, digits: int = 0, progress=None):
    """The reference, its error estimated by a run at tolerance / 1000, and how; None if
    stopped. digits = 0: in long double (or mpmath at 24 digits where that is double); else in
    mpmath at that many digits, for an orbit that amplifies long double's rounding (minutes
    where long double takes seconds). progress(fraction) over both runs."""
    arithmetic = multiple_precision(digits) if digits else None
    report = progress or (lambda fraction: None)
    ref = integrate(system, x0, t_end, tolerance=tolerance, arithmetic=arithmetic, stop=stop,
                    progress=lambda f: report(f / 2))  # fmt: skip
    finer = ref and integrate(system, x0, t_end, tolerance=tolerance / 1000, arithmetic=arithmetic, stop=stop,
                              progress=lambda f: report((1 + f) / 2))  # fmt: skip
    if finer is None:
        return None
    error = float(np.abs(ref.state - finer.state).max())
    return ref, error, f"against the same at tolerance {tolerance / 1000:.0e} (order {finer.order}, {finer.steps} steps)"
