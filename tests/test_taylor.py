"""Taylor's method on systems given by their Hamiltonian: exact solutions (the oscillator, Kepler's
ellipse), conserved integrals (Toda), the error following the tolerance, crossings located on the
series, and its variational equations against another method's indicators."""

import numpy as np
import pytest
import sympy as sp

import eplab
from eplab import models
from eplab.engine import Engine
from eplab.methods import get_method

q, p = sp.symbols("q p", real=True)


def test_the_oscillator_and_keplers_ellipse_come_back_to_round_off():
    w = sp.Symbol("omega", positive=True)
    oscillator = eplab.model(p**2 / 2 + w**2 * q**2 / 2, [q], [p], parameters={w: 2.0}, name="oscillator")
    orbit = eplab.integrate("taylor", [1.0, 0.0], 10 * np.pi, rtol=1e-15, atol=1e-15, model=oscillator)
    assert np.max(np.abs(orbit.final - [1.0, 0.0])) < 1e-13  # ten periods of pi
    # Kepler: H = |p|^2/2 - 1/r, a = 1, e = 0.5 from the perihelion; period 2 pi (the power -1/2 recurrence)
    x, y, px, py = sp.symbols("x y p_x p_y", real=True)
    kepler = eplab.model((px**2 + py**2) / 2 - 1 / sp.sqrt(x**2 + y**2), [x, y], [px, py], name="kepler")
    e = 0.5
    start = [1 - e, 0.0, 0.0, np.sqrt((1 + e) / (1 - e))]
    orbit = eplab.integrate("taylor", start, 2 * np.pi * 3, rtol=1e-15, atol=1e-15, model=kepler)
    assert np.max(np.abs(orbit.final - start)) < 1e-11 and orbit.max_energy_error < 1e-14


def test_the_toda_lattice_keeps_its_integrals_to_round_off():
    toda = models.get("toda")
    momentum, third = models.toda_integrals(toda)
    s0 = np.array([0.3, -0.1, -0.2, 0.2, -0.5, 0.3])
    orbit = eplab.integrate("taylor", s0, 200.0, rtol=1e-15, atol=1e-15, model=toda, times=list(np.linspace(0, 200, 21)))
    f = sp.lambdify([toda.state], (momentum, third))
    values = np.array([f(s) for s in orbit.states])
    assert np.max(np.abs(values - values[0])) < 1e-13 and orbit.max_energy_error < 1e-14  # exp's recurrence


def test_the_error_follows_the_tolerance_with_no_step_rejected():
    hh = models.get("henon-heiles")
    x0 = [0.0, 0.1, 0.4, 0.05]
    reference = eplab.integrate("taylor", x0, 100.0, rtol=1e-16, atol=1e-16, model=hh).final
    errors = []
    for tol in (1e-6, 1e-9, 1e-12):
        orbit = eplab.integrate("taylor", x0, 100.0, rtol=tol, atol=tol, model=hh)
        errors.append(np.max(np.abs(orbit.final - reference)))
    assert errors[0] > 30 * errors[1] > 900 * errors[2], errors
    assert errors[2] < 1e-10


def test_crossings_are_located_on_the_series_to_round_off():
    hh = models.get("henon-heiles")
    x0 = np.array([[0.0, 0.1, 0.4, 0.05]])
    located = {}
    for name, options in (("taylor", {"rtol": 1e-14, "atol": 1e-14}), ("rk78", {"rtol": 1e-13, "atol": 1e-13}),
                          ("yoshida8", {"dt": 0.0025})):  # fmt: skip
        run = Engine(hh, get_method(name)).integrate(x0, 200.0, crossings=64, **options)
        rows = run.crossings[0][: run.orbit[0]["crossings"]]
        located[name] = rows
        assert len(rows) == 31 and np.all(rows["state"][:, 2] > 0)
    assert np.max(np.abs(located["taylor"]["state"][:, 0])) < 1e-15  # |x| at the crossing, on the series
    assert np.max(np.abs(located["rk78"]["state"][:, 0])) < 1e-13  # on its own partial steps, to 1e-13
    # the same crossings as Yoshida 8's at a small step (its error about 1e-12 at t = 200)
    assert np.max(np.abs(located["taylor"]["t"] - located["yoshida8"]["t"])) < 1e-10


def test_an_ensemble_in_simd_lanes_is_the_orbits_one_by_one_bit_for_bit():
    # 11 orbits: a full block of LANES and one of 3 whose empty lanes idle; one orbit escapes
    # (E > 1/6 past the saddle) and leaves finite values, the others keep their crossings
    hh = models.get("henon-heiles")
    rng = np.random.default_rng(3)
    X = np.column_stack([np.zeros(11), rng.uniform(-0.2, 0.2, 11), rng.uniform(0.2, 0.35, 11), rng.uniform(-0.1, 0.1, 11)])
    X[5] = [0.0, 0.0, 0.2, 0.9]  # H = 0.425: gone to infinity
    engine = Engine(hh, get_method("taylor"))
    options = {"rtol": 1e-12, "atol": 1e-12, "crossings": 40, "bins": 4}
    lanes = engine.integrate(X, 300.0, **options)
    for i in range(11):
        one = engine.integrate(X[i : i + 1], 300.0, **options)
        assert lanes.status(i, 300.0) == one.status(0, 300.0) == ("nonfinite" if i == 5 else "complete")
        assert np.array_equal(lanes.X[i], one.X[0]) and lanes.t(i) == one.t(0)
        n = one.orbit[0]["crossings"]
        assert lanes.orbit[i]["crossings"] == n and (n > 20 or i == 5)
        assert np.array_equal(lanes.crossings[i][:n], one.crossings[0][:n])
        assert np.array_equal(lanes.envelope[i], one.envelope[0], equal_nan=True)
        assert lanes.orbit[i]["accepted"] == one.orbit[0]["accepted"]


def test_its_variational_equations_read_chaos_as_si_does():
    hh = models.get("henon-heiles")
    points = [[0.1, 0.0], [0.2, 0.1], [0.5, 0.0], [0.0, 0.3]]
    taylor = eplab.chaos("taylor", points, 500.0, dt=None, E0=1 / 7, model=hh, rtol=1e-13, atol=1e-13)
    si = eplab.chaos("si", points, 500.0, dt=0.005, E0=1 / 7, model=hh)
    assert np.array_equal(taylor.megno > 3, si.megno > 3)
    regular = si.megno < 3
    assert np.max(np.abs(taylor.megno[regular] - si.megno[regular])) < 0.05


def test_a_function_with_no_recurrence_is_named():
    system = eplab.model(p**2 / 2 + sp.tanh(q), [q], [p], name="tanh")
    with pytest.raises(eplab.EplabError, match="tanh has no Taylor recurrence here"):
        eplab.integrate("taylor", [0.1, 0.0], 1.0, model=system)


@pytest.mark.parametrize("full", [False, True])
def test_the_elastic_pendulum_runs_taylor_on_its_system_twin(full):
    """A method the pendulum's kernels do not take runs on the system of the same H: the 4:1
    energy-drift orbit against Yoshida 8 at dt = 0.005 (its own error about 6e-12), and its
    section crossings against Yoshida 8's at dt = 0.0025."""
    from eplab.integration import Probe, integrate_ensemble
    from eplab.pendulum import Model, Resonance

    model = Model(Resonance(4, 1), 0.05, 5, full=full)
    x0 = model.on_h2_surface(5.0, 0.0, 1.55, 0.0)
    taylor = eplab.integrate("taylor", x0, 1000.0, rtol=1e-15, atol=1e-15, model=model)
    yoshida8 = eplab.integrate("yoshida8", x0, 1000.0, dt=0.005, model=model)
    assert np.max(np.abs(taylor.final - yoshida8.final)) < 2e-11 and taylor.max_energy_error < 1e-13
    probe = Probe("energy", bins=10, tail=0.0, section=True)
    X = np.array([model.in_section(5.0, phi, 0.0) for phi in (1.0, 1.8)])
    series, steps = (integrate_ensemble(model, get_method(m), X, 200.0, probe=probe, **kw)
                     for m, kw in (("taylor", {"rtol": 1e-15, "atol": 1e-15}), ("yoshida8", {"dt": 0.0025})))  # fmt: skip
    for a, b in zip(series, steps):
        assert len(a.crossings) == len(b.crossings) > 100
        assert np.max(np.abs(a.crossings[:, :3] - b.crossings[:, :3])) < 1e-11  # t, Phi, P_phi


def test_symmetric_shooting_finds_henon_heiles_axis_orbit_with_its_quadrature_period():
    """Shooting along Fix(R) of the reversor (q, p) -> (q, -p) at E = 1/12 finds the oscillation
    along the y axis (x = p_x = 0, y'' = -y + y^2) and its two images under the system's 120-degree
    turns. Its half period against the quadrature of dt = dy / sqrt(2 (E - V(y))) between the
    turning points. It starts on y = 1/2, an inflection of V, where the last orders' coefficients
    vanish and the step rule once took the whole half period in one step."""
    from scipy.integrate import quad

    from eplab.analysis.shooting import symmetric_orbits

    hh, E = models.get("henon-heiles"), 1 / 12
    y1, y2, y3 = np.sort(np.roots([1 / 3, -1 / 2, 0, E]).real)  # E - V(y) on x = 0, times 3
    exact = quad(lambda y: 1 / np.sqrt(2 / 3 * (y3 - y)), y1, y2, weight="alg", wvar=(-0.5, -0.5), epsabs=1e-13,
                 epsrel=1e-13)[0]  # fmt: skip
    found = symmetric_orbits(hh, "taylor", E, (1, 1, -1, -1), t_max=8.0, angles=72, samples=1600)
    axis = [o for o in found if abs(o.start[0]) < 1e-9]  # from y = 1/2 and from y = y1
    assert sorted(round(o.start[1], 9) for o in axis) == [round(y1, 9), round(y2, 9)]
    assert all(abs(o.half_period - exact) < 1e-11 for o in axis), [o.half_period - exact for o in axis]
    turned = [o for o in found if abs(o.half_period - exact) < 1e-9]  # the axis orbit turned by 120 degrees
    radii = sorted({round(float(np.hypot(*o.start[:2])), 8) for o in turned})
    assert len(turned) == 6 and radii == [round(-y1, 8), round(y2, 8)]
