"""Integrators: tableaus and compositions as data, measured orders, geometric properties."""

import dataclasses
from fractions import Fraction

import numpy as np
import pytest

from eplab.integration import Probe, integrate, step
from eplab.methods import METHODS
from eplab.methods.base import Composition
from eplab.pendulum import Model, Resonance

SI, STRANG, RK4, RK78, Y6, Y8 = (METHODS[n] for n in ("si", "strang", "rk4", "rk78", "yoshida6", "yoshida8"))
T1 = lambda x: x * np.array([1, -1, 1, -1])
R1 = lambda x: x * np.array([1, 1, -1, -1])  # R1: (z, phi, -p_z, -p_phi), t -> -t
R2 = lambda x: x * np.array([1, -1, -1, 1])  # R2: (z, -phi, -p_z, p_phi), t -> -t


def quadrature_conditions(b, c, order):
    """sum b_i c_i^(k-1) = 1/k for k = 1..order (the bushy-tree conditions), exactly."""
    return all(sum(bi * ci ** (k - 1) for bi, ci in zip(b, c)) == Fraction(1, k) for k in range(1, order + 1))


@pytest.mark.parametrize("method", [RK4, RK78], ids=lambda m: m.name)
def test_tableau_is_consistent(method):
    for i, row in enumerate(method.A):
        assert sum(row, Fraction(0)) == method.c[i]  # row sums are the nodes
    assert quadrature_conditions(method.b, method.c, method.order)
    assert not quadrature_conditions(method.b, method.c, method.order + 2)
    if method.b_hat is not None:
        assert quadrature_conditions(method.b_hat, method.c, method.order + 1)


def test_rkf78_error_estimate_uses_stages_1_11_12_13():
    e = [x - y for x, y in zip(RK78.b, RK78.b_hat)]
    assert [i + 1 for i, v in enumerate(e) if v] == [1, 11, 12, 13]
    assert e[0] == Fraction(41, 840) and e[11] == Fraction(-41, 840)


COMPOSITIONS = [m for m in METHODS.values() if isinstance(m, Composition)]


@pytest.mark.parametrize("method", COMPOSITIONS, ids=lambda m: m.name)
def test_composition_is_consistent_and_palindromic(method):
    for part in ("H1", "H2", "H3"):
        assert sum(a for p, a in method.flows if p == part) == pytest.approx(1.0, abs=1e-15)
    assert method.flows == method.flows[::-1]


def final_state(model, method, x0, t_end, dt):
    return integrate(model, method, x0, t_end, dt=dt, probe=Probe("none")).state


@pytest.fixture(scope="module")
def strong():
    """A strongly coupled model, so that every part of the splitting matters."""
    return Model(Resonance.parse("4:1"), 0.3, 5)


@pytest.fixture(scope="module")
def strong_start(strong):
    return strong.on_h2_surface(2.0, 0.1, 1.2, 0.3)


@pytest.fixture(scope="module")
def reference(strong, strong_start):
    """x(T = 8) from RKF7(8) at tolerance 1e-15, checked against scipy's DOP853."""
    ref = integrate(strong, RK78, strong_start, 8.0, rtol=1e-15, atol=1e-15, probe=Probe("none"))
    dop = integrate(strong, METHODS["dop853"], strong_start, 8.0, rtol=1e-13, atol=1e-13, probe=Probe("none"))
    assert np.abs(ref.state - dop.state).max() < 1e-10
    return ref.state


@pytest.mark.parametrize(
    "method, dts",
    [(STRANG, (0.04, 0.02)), (SI, (0.08, 0.04)), (Y6, (0.08, 0.04)), (Y8, (0.08, 0.04)), (RK4, (0.04, 0.02)),
     pytest.param(dataclasses.replace(RK78, b_hat=None), (0.16, 0.08), marks=pytest.mark.slow), *((METHODS[m], (0.1, 0.05)) for m in
                                                             ("bm4", "bm6", "aba864", "aba1064"))],
    ids=["strang", "si", "yoshida6", "yoshida8", "rk4", "rk78", "bm4", "bm6", "aba864", "aba1064"],
)
def test_measured_convergence_order(method, dts, strong, strong_start, reference):
    errors = [np.abs(final_state(strong, method, strong_start, 8.0, dt) - reference).max() for dt in dts]
    measured = np.log2(errors[0] / errors[1])
    assert errors[1] > 1e-12, "errors must stay above round-off for the order to mean anything"
    assert abs(measured - method.order) < 0.3, (errors, measured)


def test_si_is_time_symmetric(model41, energy_start, rng):
    for h in (0.01, 0.05, 0.2):
        x = energy_start + rng.normal(0, 0.1, 4)
        assert np.abs(step(model41, SI, step(model41, SI, x, h), -h) - x).max() < 1e-14


@pytest.mark.parametrize("R", [R1, R2], ids=["R1", "R2"])
def test_si_is_reversible_and_rk4_is_not(R, model41, energy_start):
    def defect(method):
        # R reverses time: R o Phi_h o R o Phi_h = id for a reversible method
        return np.abs(R(step(model41, method, R(step(model41, method, energy_start, 0.05)), 0.05)) - energy_start).max()

    assert defect(SI) < 1e-14
    assert defect(RK4) > 1e-9  # O(h^5) local defect: RK4 breaks R1 and R2


@pytest.mark.parametrize("method", [SI, STRANG, RK4, RK78], ids=lambda m: m.name)
def test_methods_are_t_equivariant(method, model41, energy_start):
    assert np.abs(step(model41, method, T1(energy_start), 0.05) - T1(step(model41, method, energy_start, 0.05))).max() < 1e-15


def jacobian(f, x, d=1e-3):
    """Fourth-order central differences: truncation ~ d^4/30 |f'''''|, round-off ~ 1e-16/d."""
    J = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = d
        J[:, j] = (f(x - 2 * e) - 8 * f(x - e) + 8 * f(x + e) - f(x + 2 * e)) / (12 * d)
    return J


OMEGA = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.eye(2), np.zeros((2, 2))]])


def test_si_is_symplectic_and_rk4_is_not(strong, strong_start):
    def defect(method, h):
        J = jacobian(lambda x: step(strong, method, x, h), strong_start)
        return np.abs(J.T @ OMEGA @ J - OMEGA).max()

    assert defect(SI, 0.1) < 1e-10
    assert defect(RK4, 0.1) > 1e-7


def test_si_reproduces_the_normal_mode_to_round_off(model41):
    amplitude = np.sqrt(2.5)
    s = np.linspace(900.0, 1000.0, 11)
    tr = integrate(model41, SI, [0.0, 0.0, amplitude, 0.0], 1000.0, dt=0.025, probe=Probe("normal_mode", samples=s))
    exact = amplitude * np.array([np.sin(4 * s), np.cos(4 * s)])
    # every flow is exact on the normal mode, so only rounding remains: at most one unit
    # round-off per flow and step (4e4 steps x 13 flows), against the exact sine
    bound = 4e4 * len(SI.flows) * np.finfo(float).eps * amplitude
    assert np.abs(tr.sampled[:, [0, 2]].T - exact).max() < bound  # about 9e-11
    rk4 = integrate(model41, RK4, [0.0, 0.0, amplitude, 0.0], 1000.0, dt=0.025, probe=Probe("normal_mode", samples=s))
    assert np.abs(rk4.sampled[:, 0] - exact[0]).max() > 1000 * bound  # a truncation error, for contrast
    assert np.all(tr.sampled[:, [1, 3]] == 0.0)


def test_given_frequencies_set_the_normal_modes_period():
    model = Model(Resonance.parse("4:1"), 0.05, 5, w=(8.0, 2.0))
    amplitude = 1.0
    s = np.array([10.0, 20.0])
    tr = integrate(model, SI, [0.0, 0.0, amplitude, 0.0], 20.0, dt=0.01, probe=Probe("normal_mode", samples=s))
    np.testing.assert_allclose(tr.sampled[:, 0], amplitude * np.sin(8.0 * s), atol=1e-12)


def test_frequencies_out_of_the_resonance_ratio_are_refused():
    from eplab.errors import EplabError

    with pytest.raises(EplabError, match="not in the ratio 4:1"):
        Model(Resonance.parse("4:1"), 0.05, 5, w=(8.0, 1.0))


# REBOUND's SABA tables (src/integrator_saba.c @ 6c44115):
# first halves of the A (drift) and B (kick) fractions
REBOUND_SABA = {
    "saba2": ((0.2113248654051871177454256097490212721762, 0.5773502691896257645091487805019574556476), (0.5,)),
    "saba3": ((0.1127016653792583114820734600217600389167, 0.3872983346207416885179265399782399610833),
              (0.2777777777777777777777777777777777777778, 0.4444444444444444444444444444444444444444)),
    "saba4": ((0.06943184420297371238802675555359524745214, 0.2605776340045981552106403648947824089476,
               0.3399810435848562648026657591032446872006),
              (0.1739274225687269286865319746109997036177, 0.3260725774312730713134680253890002963823)),
}  # fmt: skip


def stage_fractions(method, part):
    """The fractions of the step given to A (part H3) or to B (its H1 kick: chi and chi* meet there)."""
    return np.array([a for p, a in method.flows if p == part])


@pytest.mark.parametrize("name", REBOUND_SABA)
def test_saba_nodes_are_rebounds_gauss_legendre_tables(name):
    a, b = REBOUND_SABA[name]
    drifts, kicks = stage_fractions(METHODS[name], "H3"), stage_fractions(METHODS[name], "H1")
    np.testing.assert_allclose(drifts[: len(a)], a, rtol=0, atol=2e-16)
    np.testing.assert_allclose(kicks[: len(b)], b, rtol=0, atol=2e-16)  # each B step kicks once by H^1


def test_corrector_coefficients_are_rebounds():
    from eplab.methods.saba import corrector_coefficient, gauss_legendre

    # reb_saba_cc in REBOUND's src/integrator_saba.c, and Laskar & Robutel's closed forms
    rebound = [1 / 12, 0.01116454968463011276968973577058865137738, 0.005634593363122809402267823769797538671562,
               0.003396775048208601331532157783492144]  # fmt: skip
    for n, g in enumerate(rebound, start=1):
        assert corrector_coefficient(*gauss_legendre(n)[::-1]) == pytest.approx(g, rel=1e-13)
    assert rebound[1] == pytest.approx((2 - np.sqrt(3)) / 24, rel=1e-15)


def test_sbab_nodes_are_gauss_lobatto():
    # Laskar & Robutel (2001) sec. 3: SBAB4 kicks 1/20, 49/180, 16/45 and drifts 1/2 -+ sqrt(21)/14
    sbab4 = METHODS["sbab4"]
    np.testing.assert_allclose(stage_fractions(sbab4, "H1"), [1 / 20, 49 / 180, 16 / 45, 49 / 180, 1 / 20], atol=1e-15)
    r = np.sqrt(21) / 14
    np.testing.assert_allclose(stage_fractions(sbab4, "H3"), [0.5 - r, r, r, 0.5 - r], atol=1e-15)


def orbit_errors(eps, methods, dts, t_end=8.0):
    """Final-state error of each method at each dt against RKF7(8) at tolerance 1e-15."""
    model = Model(Resonance.parse("4:1"), eps, 5)
    x0 = model.on_h2_surface(2.0, 0.1, 1.2, 0.3)
    ref = integrate(model, RK78, x0, t_end, rtol=1e-15, atol=1e-15, probe=Probe("none")).state
    return {m: [np.abs(final_state(model, METHODS[m], x0, t_end, dt) - ref).max() for dt in dts] for m in methods}


# Orders in dt where a method's eps-term dominates (see eplab.methods.saba, blanes2013):
# SABA_n's eps h^(2n) at small eps (its eps^2 h^2 is then 1e-5 smaller or less), ABA(8,6,4)'s
# and ABA(10,6,4)'s eps^2 h^6 at eps = 0.01, SABAC2's eps h^4 + eps^2 h^4 at eps = 0.03 (the
# corrector took away eps^2 h^2). The tolerance allows for the next term, relative h^2: 0.04
# at h = 0.2 (measured 4.06 and 4.04 for SABA2, SBAB2), 0.25 at h = 0.5 (6.36, 6.39 for SABA3,
# SBAB3, whose errors at smaller h reach round-off).
@pytest.mark.parametrize(
    "eps, dts, names, term, tol",
    [(1e-5, (0.2, 0.1), ("saba2", "sbab2"), 0, 0.1),
     (1e-6, (0.5, 0.25), ("saba3", "sbab3"), 0, 0.5),
     (0.01, (0.4, 0.2), ("aba864", "aba1064"), 1, 0.5),
     (0.03, (0.2, 0.1), ("sabac2",), 1, 0.3)],
    ids=["saba2", "saba3", "aba", "sabac"],
)  # fmt: skip
def test_measured_order_in_dt(eps, dts, names, term, tol):
    """term: which of the method's eps_orders (s, n, m) dominates, eps h^s or eps^2 h^n."""
    for name, errors in orbit_errors(eps, names, dts).items():
        assert errors[1] > 1e-13, (name, errors)  # round-off over <= 80 steps of an O(1) state: ~2e-14
        expected = METHODS[name].eps_orders[term]
        assert abs(np.log2(errors[0] / errors[1]) - expected) < tol, (name, errors, expected)


def test_measured_order_in_eps():
    """At fixed h, Strang's error is O(eps h^2); SABA_n's and SBAB_n's, n >= 2, O(eps^2 h^2):
    the step resolves the rotations and the eps^2 term is what remains; with the corrector,
    SABAC2's is O(eps h^4) again."""
    names = ["strang", "saba1", "sbab1", "saba2", "saba3", "saba4", "sbab2", "sbab3", "sbab4", "sabac2"]
    at = [orbit_errors(eps, names, (0.05,)) for eps in (0.03, 0.003)]
    for name in names:
        measured = np.log10(at[0][name][0] / at[1][name][0])
        expected = 1 if name in ("strang", "saba1", "sbab1", "sabac2") else 2
        assert abs(measured - expected) < 0.1, (name, measured)
