"""The extended-precision reference (eplab.extended): Taylor's method in long double against
the same series in mpmath at 40 digits, the exact oscillator, and the work-precision study's
use of it."""

import mpmath
import numpy as np
import pytest
import sympy as sp

import eplab
from eplab import extended, models
from eplab.pendulum import Model, Resonance

pytestmark = pytest.mark.skipif(not extended.WIDE, reason="long double is double on this platform")


MP = mpmath.MPContext()  # the test's own arithmetic, at 50 digits: wider than anything it judges
MP.dps = 50


def exact(x):
    """A long double, or an mpmath float of another context, at 50 digits: every bit of it."""
    if isinstance(x, np.longdouble):
        n, d = x.as_integer_ratio()
        return MP.mpf(n) / d
    return MP.mpf(x)


@pytest.mark.parametrize("system, t_end", [("henon-heiles", 10.0), ("pendulum-full", 3.0)])
def test_long_double_agrees_with_mpmath_at_40_digits(system, t_end):
    # polynomial (products alone), and the untruncated pendulum (sines, cosines and powers)
    if system == "pendulum-full":
        model = Model(Resonance(4, 1), 0.05, 5, full=True)
        x0 = model.on_surface(5.0, 0.0, 1.55, 0.0, "H2")
        sys_ = model.system
    else:
        sys_, x0 = models.get(system), [0.0, 0.1, 0.4, 0.05]
    wide = extended.integrate(sys_, x0, t_end)
    digits = extended.integrate(sys_, x0, t_end, tolerance=1e-36, arithmetic=extended.multiple_precision(40))
    gap = max(abs(exact(a) - exact(b)) for a, b in zip(wide.wide, digits.wide))
    # long double rounds at 1.1e-19 a step, over some 20-60 steps: 1e-17 is far above that and far
    # below what a double-precision run reaches (1e-16 and more)
    assert gap < 1e-17, gap
    assert np.abs(wide.state - digits.state).max() <= 4.5e-16  # rounded to double: two ulps at |x| < 2


def test_the_oscillator_comes_back_to_the_last_bit():
    q, p, w = sp.symbols("q p omega", real=True)
    oscillator = eplab.model(p**2 / 2 + w**2 * q**2 / 2, [q], [p], parameters={w: 2.0}, name="oscillator")
    t_end = 100 * np.pi  # a double, near 100 periods: the exact solution there, from mpmath
    ref, error, how = extended.estimate(oscillator, [1.0, 0.0], t_end)
    T = MP.mpf(t_end)
    gap = max(abs(exact(ref.wide[0]) - MP.cos(2 * T)), abs(exact(ref.wide[1]) + 2 * MP.sin(2 * T)))
    assert gap < 1e-17, gap  # long double's rounding over a few hundred steps
    assert error <= 2.3e-16 and "1e-23" in how


def test_a_double_precision_run_is_what_the_reference_judges():
    # the reference is better than the best double-precision Taylor run by orders of magnitude
    hh = models.get("henon-heiles")
    x0 = [0.0, 0.1, 0.4, 0.05]
    ref, error, _ = extended.estimate(hh, x0, 200.0)
    double = eplab.integrate("taylor", x0, 200.0, rtol=1e-16, atol=1e-16, model=hh).final
    assert error <= 4.5e-16 < np.abs(double - ref.state).max() < 1e-12


def test_taylors_crossings_of_the_3_1_section_hold_to_round_off_where_rk78s_do_not():
    # the section Z = 0 of the 3:1 resonance to t = 200 (95 crossings): each method's crossing
    # times, and the reference's state there, read on its long-double series
    from eplab.integration import Probe, integrate_ensemble
    from eplab.methods import get_method

    model = Model(Resonance(3, 1), 0.05, 4)
    x0 = model.in_section(5.0, 1.0, 0.0)
    probe = Probe("energy", bins=10, tail=0.0, section=True)
    found = {}
    for name in ("taylor", "rk78"):
        C = integrate_ensemble(model, get_method(name), x0[None], 200.0, probe=probe, rtol=1e-12, atol=1e-12)[0].crossings
        ref = extended.integrate(model.system, x0, 200.0, times=C[:, 0]).samples
        found[name] = (np.abs(ref[:, 0]).max(), np.abs(ref[:, [1, 3]] - C[:, 1:3]).max(), len(C))
    assert found["taylor"][2] == found["rk78"][2] == 95
    # Z at Taylor's crossing times: the time's own rounding (ulp(200) = 2.8e-14) times dZ/dt ~ 3
    assert found["taylor"][0] < 5e-13 and found["taylor"][1] < 1e-12  # measured 1.7e-13 and 1.3e-13
    assert found["rk78"][1] > 1e-10  # its trajectory's error at tolerance 1e-12: measured 1.7e-9
