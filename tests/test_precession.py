"""The stepwise precession of the swinging spring (eplab.analysis.precession): the spring's
coefficients against their closed forms, the three-wave quadratures against the three-wave flow
integrated by scipy, the mirror symmetry, and the measured step and period converging to the
prediction at the first order of the averaging as the amplitude falls."""

import math

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

import eplab
from eplab import models
from eplab.analysis.precession import Modulation, Spring

SPRING = models.get("swinging-spring")


def start(A, turn=0.05):
    """Swing 0.3 A in x, stretch A, a push turn * A in y: near the hanging equilibrium z = 1."""
    return [0.3 * A, 0.0, 1.0 + A, 0.0, turn * A, 0.0]


@pytest.mark.parametrize("k, l0, g", [(4.0, 0.75, 1.0), (4.0, 1.5, 2.0), (16.0, 0.75, 4.0)])
def test_the_spring_at_2_1_has_the_closed_form_coefficients(k, l0, g):
    """Hanging at l = l0 + g/k, swinging at w = sqrt(g/l), coupled by lam = k l0 / l^2 (the cubic
    term of k (r - l0)^2 / 2 about the hanging point); these three springs have sqrt(k) = 2 w."""
    spring = Spring.of(models.swinging_spring(k, l0, g))
    hanging = l0 + g / k
    assert math.isclose(spring.hanging, hanging, rel_tol=1e-14)
    assert math.isclose(spring.w, math.sqrt(g / hanging), rel_tol=1e-14)
    assert math.isclose(spring.lam, k * l0 / hanging**2, rel_tol=1e-14)
    assert math.isclose(spring.kappa, k * l0 / hanging**2 / (4 * (g / hanging) ** 0.75), rel_tol=1e-14)


def test_what_is_no_resonant_spring_is_refused_in_one_line():
    x, y, z, px, py, pz = sp.symbols("x y z p_x p_y p_z", real=True)
    r = sp.sqrt(x**2 + y**2 + z**2)
    cases = [
        (models.swinging_spring(k=5.0), "not at the 2:1 resonance: its spring's frequency is 2.1794"),
        (models.henon_heiles(), "2 degrees of freedom; a swinging spring has 3"),
        (eplab.model((px**2 + py**2 + pz**2) * (1 + x**2) / 2 + 2 * (r - 0.75) ** 2 - z, [x, y, z], [px, py, pz]),
         r"is not \|p\|\^2/2 \+ V\(q\)"),
        (eplab.model((px**2 + py**2 + pz**2) / 2 + 2 * (r - 0.75) ** 2 - z + y**2, [x, y, z], [px, py, pz]),
         "no spring symmetric about its vertical"),
    ]  # fmt: skip
    for system, message in cases:
        with pytest.raises(eplab.EplabError, match=message):
            Spring.of(system)


def three_wave(spring: Spring, state, t_end):
    """The three-wave flow i a_+' = kappa a_-* c, i a_-' = kappa a_+* c, i c' = kappa a_+ a_-
    (from H_bar = kappa (a_+* a_-* c + c.c.)), by DOP853, with the minima of Z = |c|^2 as events."""
    k = spring.kappa

    def f(t, u):
        plus, minus, c = u[0] + 1j * u[1], u[2] + 1j * u[3], u[4] + 1j * u[5]
        d = (-1j * k * np.conj(minus) * c, -1j * k * np.conj(plus) * c, -1j * k * plus * minus)
        return [v for z in d for v in (z.real, z.imag)]

    def rate(t, u):  # dZ/dt = 2 Re(c* c')
        return 2 * (u[4] * f(t, u)[4] + u[5] * f(t, u)[5])

    rate.direction = 1.0  # from falling to rising: a minimum
    u0 = [v for a in spring.amplitudes(np.array(state)) for v in (a[0].real, a[0].imag)]
    return solve_ivp(f, (0.0, t_end), u0, method="DOP853", rtol=1e-12, atol=1e-15, events=rate, dense_output=True)


@pytest.mark.parametrize("turn", [0.05, 0.15, -0.05])
def test_the_quadratures_are_the_period_and_step_of_the_three_wave_flow(turn):
    """An independent route to the same two numbers: the three-wave equations integrated by
    scipy, the period read between the minima of Z and the step as the azimuth's change there.
    DOP853 at rtol 1e-12 over a few periods reads both to about 1e-9."""
    spring = Spring.of(SPRING)
    state = start(0.02, turn)
    predicted = Modulation.of(spring, state)
    flow = three_wave(spring, state, 4.2 * predicted.period)
    lows = flow.t_events[0]
    assert len(lows) >= 4
    t = np.linspace(lows[0], lows[-1], 20001)
    u = flow.sol(t)
    plus, minus, c = u[0] + 1j * u[1], u[2] + 1j * u[3], u[4] + 1j * u[5]
    phi = np.unwrap(np.angle(minus) - np.angle(plus)) / 2
    periods = len(lows) - 1
    assert abs((lows[-1] - lows[0]) / periods / predicted.period - 1) < 1e-9
    assert abs((phi[-1] - phi[0]) / periods / predicted.step - 1) < 1e-8
    # the flow keeps N, J and H_bar, the invariants the quadratures are written in
    N = np.abs(plus) ** 2 + np.abs(minus) ** 2 + 2 * np.abs(c) ** 2
    J = np.abs(plus) ** 2 - np.abs(minus) ** 2
    H = 2 * spring.kappa * (np.conj(plus) * np.conj(minus) * c).real
    assert np.max(np.abs(N - predicted.N)) < 1e-10 * predicted.N
    assert np.max(np.abs(J - predicted.J)) < 1e-10 * predicted.N
    assert np.max(np.abs(H - predicted.H_bar)) < 1e-10 * abs(predicted.H_bar)
    Z1, Z2, _ = predicted.roots
    assert Z1 - 1e-9 * predicted.N < np.min(np.abs(c) ** 2) and np.max(np.abs(c) ** 2) < Z2 + 1e-9 * predicted.N


def test_the_step_turns_with_the_angular_momentum_and_scales_out_of_the_amplitude():
    """y -> -y mirrors the orbit and reverses J: the same period and the opposite step. Every
    invariant scales as A^2 and H_bar as A^3, so T goes as 1/A and the step does not change."""
    spring = Spring.of(SPRING)
    a, mirrored, half = (Modulation.of(spring, s) for s in (start(0.02), start(0.02, -0.05), start(0.01)))
    assert math.isclose(mirrored.period, a.period, rel_tol=1e-12) and math.isclose(mirrored.step, -a.step, rel_tol=1e-12)
    assert math.isclose(half.period, 2 * a.period, rel_tol=1e-10) and math.isclose(half.step, a.step, rel_tol=1e-10)
    assert a.step < 0 < a.J  # the plane turns against the swing's sense of rotation


def test_the_precession_recipe_runs_records_and_refuses_bad_input(tmp_path):
    from eplab import review

    A = 0.04
    run = eplab.run("swinging-spring-precession", x0=start(A), t_end=1200.0, methods=["si"])
    si, predicted = run.metrics["si"], run.summary["predicted"]
    assert run.summary["status"] == "complete" and si["periods"] == 5
    assert abs(predicted["step"] - -0.33402) < 1e-5 and abs(predicted["period"] - 193.798) < 1e-3
    # first-order averaging: the departure is O(A), with a coefficient near 0.73 (see the slow test)
    assert 0.01 < si["step_error"] < 0.05 and abs(si["period_error"]) < 0.01
    assert si["max_abs_energy_error"] < 1e-8
    recorded = review.read(run.save(tmp_path))  # rerun's own reader
    t, phi = recorded.series["/precession/si/azimuth/phi"]
    assert len(t) == 1200 / 0.05 + 1 and abs(phi[-1] - phi[0]) > 5 * 0.3  # six steps of a third of a radian
    assert recorded.summary["predicted"]["step"] == predicted["step"]
    for overrides, message in (({"model": "henon-heiles"}, "2 degrees of freedom"),
                               ({"t_end": 300.0}, "fewer than two periods"),
                               ({"x0": [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]}, "the equilibrium itself"),
                               ({"x0": [0.1, 0.2]}, "must have 6 entries")):  # fmt: skip
        with pytest.raises(eplab.EplabError, match=message):
            eplab.run("swinging-spring-precession", **overrides)


@pytest.mark.slow
def test_the_measured_step_converges_to_the_prediction_at_first_order():
    """Halving the amplitude halves the step's departure from the three-wave prediction (the
    averaging's first order), and RKF7(8) reads the same step as SI: the departure is the
    physics', not the method's."""
    errors = []
    for A in (0.04, 0.02, 0.01):
        T = Modulation.of(Spring.of(SPRING), start(A)).period
        run = eplab.run("swinging-spring-precession", x0=start(A), t_end=float(round(6.1 * T)))
        si, rk78 = run.metrics["si"], run.metrics["rk78"]
        assert si["periods"] == 5 and rk78["periods"] == 5
        assert abs(si["step"] - rk78["step"]) < 1e-4 * abs(si["step"])
        assert abs(si["period"] - rk78["period"]) < 1e-4 * si["period"]
        errors.append((si["step_error"], si["period_error"]))
    (s4, p4), (s2, p2), (s1, p1) = errors
    assert 1.8 < s4 / s2 < 2.2 and 1.8 < s2 / s1 < 2.2 and 0 < s1 < 0.01
    assert abs(p4) > abs(p2) > abs(p1) and abs(p1) < 2e-3
