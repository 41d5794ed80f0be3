"""The geometric high-accuracy end: processed splittings, SABAC_n beyond n = 4, extrapolation of
a symmetric splitting. Each is measured on a near-integrable Henon-Heiles, H = H2 + eps V3 (one
kick part, so every B step is exact), against the extended-precision reference."""

from fractions import Fraction

import numpy as np
import pytest
import sympy as sp

import eplab
from eplab import extended
from eplab.engine import Engine
from eplab.errors import EplabError
from eplab.methods import get_method
from eplab.methods.extrapolated import weights

x, y, px, py = sp.symbols("x y p_x p_y", real=True)
epsilon = sp.Symbol("epsilon")
X0 = np.array([0.0, 0.1, 0.4, 0.05])
T = 200.0


@pytest.fixture(scope="module")
def near():
    """Henon-Heiles with its cubic scaled by eps = 0.1, and its reference at T."""
    system = eplab.model((px**2 + py**2) / 2 + (x**2 + y**2) / 2 + epsilon * (x**2 * y - y**3 / 3), [x, y], [px, py],
                         parameters={epsilon: 0.1}, name="near-henon-heiles")  # fmt: skip
    return system, extended.integrate(system, X0, T).state


def errors(system, reference, name, dts):
    engine = Engine(system, get_method(name))
    return [float(np.abs(engine.integrate(X0[None], T, dt=dt).X[0] - reference).max()) for dt in dts]


def test_richardsons_weights_are_exact():
    assert weights(2, (1, 2)) == (Fraction(-1, 3), Fraction(4, 3))  # (4 T(h/2) - T(h)) / 3
    g = weights(2, (1, 2, 3, 4))
    assert sum(g) == 1 and all(sum(w * Fraction(1, n**m) for w, n in zip(g, (1, 2, 3, 4))) == 0 for m in (2, 4, 6))


def test_extrapolated_strang_has_order_eight(near):
    system, reference = near
    e = errors(system, reference, "extrap8", (0.4, 0.2))
    assert np.log2(e[0] / e[1]) > 7.5, e  # measured 7.97; the next halving meets round-off
    assert get_method("extrap8").order == 8 and get_method("extrap12").order == 12


def test_the_processor_raises_the_kernels_order(near):
    system, reference = near
    method = get_method("plf764")
    e = errors(system, reference, "plf764", (0.1, 0.05))
    # effective (7, 6, 4): at fixed eps the eps^3 h^4 term leads at small h (measured 4.09)
    assert 3.7 < np.log2(e[0] / e[1]) < 4.5, e
    # the same kernel without its processor is second order, and far less accurate
    kernel = eplab.methods.base.Composition("plf764-kernel", 2, method.flows, "its kernel alone")
    bare = Engine(system, kernel).integrate(X0[None], T, dt=0.05).X[0]
    assert np.abs(bare - reference).max() > 100 * e[1]
    # P^-1 P is the identity, to round-off
    engine = Engine(system, method)
    X = X0[None].copy()
    engine._processed(X, 0.1, inverse=False)
    assert np.abs(X - X0).max() > 0.01
    engine._processed(X, 0.1, inverse=True)
    assert np.abs(X - X0).max() < 1e-15


def test_a_processed_method_refuses_crossings_in_one_line(near):
    system, _ = near
    with pytest.raises(EplabError, match="processed method: it finds no section crossings"):
        Engine(system, get_method("plf764")).integrate(X0[None], 10.0, dt=0.1, crossings=10)


def test_sabac_beyond_four_keeps_eps2_h4_with_a_smaller_constant(near):
    system, reference = near
    e4, e8 = errors(system, reference, "sabac4", (0.1, 0.05)), errors(system, reference, "sabac8", (0.1, 0.05))
    assert 3.8 < np.log2(e8[0] / e8[1]) < 4.2  # eps^2 h^4 leads: measured 4.00
    assert e8[1] < e4[1] / 4  # measured 1.1e-11 against 9.8e-11
