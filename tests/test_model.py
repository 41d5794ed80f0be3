"""The symbolic model against the paper's printed formulas and the general-term table."""

import mpmath
import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from eplab import codegen, engine, orbits
from eplab import hamiltonian as m
from eplab.errors import EplabError
from eplab.integration import Probe, integrate
from eplab.methods import METHODS
from eplab.pendulum import NAMED_RESONANCES, Model, Resonance

Z, Phi, P_z, P_phi, wz, wp = m.Z, m.Phi, m.P_z, m.P_phi, m.w_z, m.w_phi
R = sp.Rational

# Tuwankotta & Quispel, the expansion (eq. 4) as printed
PAPER = {
    2: R(1, 2) * wz * (Z**2 + P_z**2) + R(1, 2) * wp * (Phi**2 + P_phi**2),
    3: wp / sp.sqrt(wz) * (R(1, 2) * Z * Phi**2 - Z * P_phi**2),
    4: R(3, 2) * (wp / wz) * Z**2 * P_phi**2 - R(1, 24) * Phi**4,
    5: -1 / sp.sqrt(wz) * (R(1, 24) * Z * Phi**4 + 2 * (wp / wz) * Z**3 * P_phi**2),
}


def general_term(d):
    """The general term of degree d >= 3 of H/eps^2 (docs/model.md)."""
    n = d - 2
    total = R(1, 2) * (-1) ** n * (n + 1) * wp * wz ** (-R(n, 2)) * Z**n * P_phi**2
    if d % 2 == 0:
        k = d // 2
        total += (-1) ** (k + 1) * wp ** (2 - k) * Phi ** (2 * k) / sp.factorial(2 * k)
    else:
        k = (d - 1) // 2
        total += (-1) ** (k + 1) * wp ** (2 - k) * wz ** R(-1, 2) * Z * Phi ** (2 * k) / sp.factorial(2 * k)
    return total


@pytest.mark.parametrize("d", [2, 3, 4, 5])
def test_expansion_equals_the_papers_printed_terms(d):
    assert sp.simplify(m.expansion(5)[d - 2] - PAPER[d]) == 0


@pytest.mark.parametrize("resonance", NAMED_RESONANCES, ids=str)
@pytest.mark.parametrize("d", range(3, 11))
def test_general_term_table_holds(resonance, d):
    values = {wz: resonance.m, wp: resonance.n}
    derived = m.expansion(10)[d - 2].subs(values)
    assert sp.expand(derived - general_term(d).subs(values)) == 0


@pytest.mark.parametrize(
    "text, order, exponent", [("4:1", 5, 0.5), ("6:1", 7, 1.5), ("4:3", 7, 1.5), ("3:1", 8, 2.0), ("5:2", 14, 5.0)]
)
def test_resonance_order_follows_the_t_symmetry_rule(text, order, exponent):
    r = Resonance.parse(text)
    assert (r.order, r.degree, r.analytic_exponent) == (order, order, exponent)


@pytest.mark.parametrize("text", ["4:2", "0:1", "abc", "4", "-4:1", "4:1:1"])
def test_bad_resonances_are_refused(text):
    with pytest.raises(EplabError, match="positive coprime"):
        Resonance.parse(text)


def test_splitting_parts_have_the_papers_structure():
    parts = m.split(m.truncated_hamiltonian(8))
    assert sp.simplify(parts.h3 - PAPER[2]) == 0
    assert parts.h1.free_symbols & {P_z, P_phi} == set()  # positions only
    assert parts.g.free_symbols & {Phi, P_z, P_phi} == set()  # g(Z)
    assert sp.expand(parts.total - m.truncated_hamiltonian(8)) == 0


def test_full_model_coefficient_of_the_split_g_is_the_closed_form():
    # for the untruncated H, g(Z) = 1/2 w_phi ((1 + eps Z/sqrt(w_z))^-2 - 1)
    closed = R(1, 2) * wp * ((1 + m.eps * Z / sp.sqrt(wz)) ** -2 - 1)
    g = m.split(m.truncated_hamiltonian(9)).g
    series = sp.series(closed, m.eps, 0, 8).removeO()
    assert sp.expand(g - series) == 0


@settings(max_examples=40, deadline=None)
@given(
    resonance=st.sampled_from(NAMED_RESONANCES),
    eps=st.floats(0.01, 0.5),
    state=st.lists(st.floats(-2, 2), min_size=4, max_size=4),
)
def test_compiled_energy_and_field_equal_the_symbolic_ones(resonance, eps, state):
    model = Model(resonance, eps, resonance.degree)
    H = m.truncated_hamiltonian(model.degree).subs({wz: resonance.m, wp: resonance.n, m.eps: eps})
    point = dict(zip(m.STATE, state))
    exact = float(H.subs(point))
    assert model.energy(np.array(state))[0] == pytest.approx(exact, rel=1e-13, abs=1e-13)
    grad = [float(sp.diff(H, s).subs(point)) for s in m.STATE]
    field = engine.field(model.system, np.array(state))[0]
    np.testing.assert_allclose(field, [grad[2], grad[3], -grad[0], -grad[1]], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("resonance, full", [(r, False) for r in NAMED_RESONANCES] + [(NAMED_RESONANCES[0], True)],
                         ids=[*map(str, NAMED_RESONANCES), "4:1-full"])  # fmt: skip
def test_each_exact_subflow_conserves_its_own_part(resonance, full, rng):
    """Every part of the splitting the system derives (the rotations of H2, the kick of H^1,
    the shear g(Z) P_phi^2) is conserved by its own compiled flow, at any time, backwards too."""
    model = Model(resonance, 0.2, resonance.degree, full=full)
    system = model.system
    library = codegen.library(system, METHODS["si"], "orbits")
    c = library.coefficients(system.values)
    values = dict(system.parameters)
    parts = [sp.lambdify(m.STATE, part.expression.subs(values)) for part in system.splitting.parts]
    for code, H in enumerate(parts):
        for _ in range(20):
            x = tuple(rng.uniform(-1.5, 1.5, 4))
            t = rng.uniform(-3, 3)
            table, s = np.zeros(1, dtype=orbits.table_row(2)), np.array(x)
            library.call("flow_table", table, np.array([(code, 1.0)], dtype=orbits.FLOW), 1, t, c)
            library.call("step", s, t, table, 1, c)
            before, after = H(*x), H(*s)
            assert abs(after - before) <= 1e-14 * max(1.0, abs(before)), (code, x, t)
    # and the parts add up to the compiled energy
    x = rng.uniform(-1, 1, 4)
    assert sum(p(*x) for p in parts) == pytest.approx(model.energy(x)[0], rel=1e-14)


def test_model_refuses_eps_outside_the_unit_interval():
    for eps in (0.0, 1.0, -0.1, 2.0):
        with pytest.raises(EplabError, match="eps"):
            Model(Resonance.parse("4:1"), eps, 5)


def test_start_point_off_the_energy_surface_is_refused(model41):
    with pytest.raises(EplabError, match="off the energy surface"):
        model41.on_h2_surface(5.0, 0.0, 4.0, 0.0)


def test_start_points_on_either_energy_surface(model41):
    on_h = model41.on_surface(5.0, 0.2, 1.3, -0.4, surface="H")
    on_h2 = model41.on_surface(5.0, 0.2, 1.3, -0.4, surface="H2")
    assert abs(model41.energy(on_h)[0] - 5.0) < 1e-13 and abs(model41.h2(on_h2) - 5.0) < 1e-13
    assert on_h[2] > 0 and abs(on_h[2] - on_h2[2]) > 1e-4  # the surfaces differ there (by 5.5e-4 in p_z)
    # on the normal mode's plane (phi = p_phi = 0) H is H2: the normal mode starts on both at once
    x = model41.on_surface(5.0, 0.3, 0.0, 0.0, surface="H")
    assert abs(model41.h2(x) - 5.0) < 1e-13
    with pytest.raises(EplabError, match="surface"):
        model41.on_surface(5.0, 0.0, 1.0, 0.0, surface="H3")


def test_energy_drift_can_start_on_the_true_energy_surface():
    from eplab import recipes

    recipe = recipes.load("energy-drift")
    params = recipes.resolve(recipe, {"t_end": 20.0, "dt": 0.05, "methods": ["si"], "surface": "H", "bins": 10})
    result = recipe.study.run(params)
    model = Model(Resonance.parse("4:1"), 0.05, 5)
    x0 = model.on_surface(5.0, 0.0, 1.55, 0.0, surface="H")
    assert abs(model.energy(x0)[0] - 5.0) < 1e-13
    assert abs(result.metrics["si"]["final_energy_error"]) < 1e-5  # H - H(0) with H(0) = 5: bounded, as on H2


def test_full_splitting_expands_to_the_truncated_one():
    full, truncated = m.full_splitting(), m.split(m.truncated_hamiltonian(8))
    for part in ("h1", "g"):
        series = sp.series(getattr(full, part), m.eps, 0, 7).removeO()  # H_d carries eps^(d-2)
        assert sp.expand(series - getattr(truncated, part)) == 0, part
    assert sp.expand(full.h3 - truncated.h3) == 0


@settings(max_examples=20, deadline=None)
@given(eps=st.floats(0.01, 0.5), state=st.lists(st.floats(-2, 2), min_size=4, max_size=4))
def test_full_models_energy_is_the_physical_hamiltonian(eps, state):
    """H(z, phi, p_z, p_phi) - H(0) at the unscaled point, over eps^2: the closed forms, with
    1 - cos written 2 sin^2, lose nothing to cancellation (rtol 1e-13 at eps = 0.01)."""
    model = Model(Resonance.parse("4:3"), eps, 7, full=True)
    wz_, wp_ = 4.0, 3.0
    Z_, Phi_, Pz_, Pphi_ = state
    x = (eps * Z_ / wz_**0.5, eps * Phi_ / wp_**0.5, eps * wz_**0.5 * Pz_, eps * wp_**0.5 * Pphi_)
    H = sp.lambdify((m.z, m.phi, m.p_z, m.p_phi), m.full_hamiltonian().subs({wz: 4, wp: 3}), "mpmath")
    with mpmath.workdps(40):
        exact = float((H(*map(mpmath.mpf, x)) - H(0, 0, 0, 0)) / mpmath.mpf(eps) ** 2)
    assert model.energy(np.array(state))[0] == pytest.approx(exact, rel=1e-13, abs=1e-13)


def test_full_and_truncated_models_agree_to_order_eps_to_the_n_minus_1():
    """Truncating at degree N drops eps^(N-1) H_(N+1) and beyond: over t = 8 the orbits part
    by O(eps^(N-1)); the measured exponent between eps = 0.1, 0.05, 0.025 is N - 1 = 4 for 4:1.
    Yoshida 8 at dt = 0.02 integrates both to 1e-13, far below the difference."""
    differences = []
    for eps in (0.1, 0.05, 0.025):
        x0 = Model(Resonance.parse("4:1"), eps, 5).on_h2_surface(2.0, 0.1, 1.2, 0.3)
        states = [integrate(Model(Resonance.parse("4:1"), eps, 5, full=full), METHODS["yoshida8"], x0, 8.0, dt=0.02,
                            probe=Probe("none")).state for full in (False, True)]  # fmt: skip
        differences.append(np.abs(states[0] - states[1]).max())
    exponents = np.log2(np.array(differences[:-1]) / differences[1:])
    assert np.all(np.abs(exponents - 4) < 0.2), (differences, exponents)


def test_full_models_energy_is_conserved_by_its_flows():
    """Every flow is exact, so the method's energy error is its truncation error alone:
    10^-13 for Yoshida 8 at dt = 0.01, and fourth order in dt for SI."""
    model = Model(Resonance.parse("4:1"), 0.1, 5, full=True)
    x0 = model.on_surface(2.0, 0.1, 1.2, 0.3, surface="H")
    run = lambda name, dt: integrate(model, METHODS[name], x0, 8.0, dt=dt, probe=Probe("energy", bins=8, tail=0.0))
    assert np.nanmax(np.abs(run("yoshida8", 0.01).envelope)) < 1e-13
    si = [np.nanmax(np.abs(run("si", dt).envelope)) for dt in (0.04, 0.02)]
    assert abs(np.log2(si[0] / si[1]) - 4) < 0.3, si
