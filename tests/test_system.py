"""Systems given by their Hamiltonian (eplab.model): the derived splitting, the compiled
contract, and numbers against exact solutions, conserved quantities, convergence orders,
an independent integrator and what is known of Henon-Heiles, the Toda lattice and the
swinging spring."""

import pickle
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

import eplab
from eplab import codegen, engine, models
from eplab.methods import get_method
from eplab.pendulum import Model, Resonance
from eplab.system import SplitError

x, y, px, py = sp.symbols("x y p_x p_y", real=True)
HH = models.henon_heiles()


def henon_heiles_field(t, s):
    """Henon-Heiles' equations, written out by hand: an independent implementation."""
    X, Y, PX, PY = s
    return [PX, PY, -X - 2 * X * Y, -Y - X * X + Y * Y]


def reference(s0, t_end):
    return solve_ivp(henon_heiles_field, (0.0, t_end), s0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]


X0 = [0.0, 0.1, 0.4, 0.05]  # H = 0.0856: regular, below 1/12


def test_the_splitting_is_derived_where_the_structure_allows():
    assert [(p.kind, p.name) for p in HH.splitting.parts] == [("rotation", "rotation"), ("shear", "kick")]
    q, p = sp.symbols("q p", real=True)
    pendulum = eplab.model(p**2 / 2 - sp.cos(q), [q], [p])  # about its quadratic part at the origin, or T + V
    assert [p_.name for p_ in pendulum.splitting.parts] == ["rotation", "kick"]
    assert sp.simplify(pendulum.splitting.b[0].expression - (-sp.cos(q) - q**2 / 2)) == 0
    kinetic = eplab.model(p**2 / 2 - sp.cos(q), [q], [p], splitting="kinetic")
    assert [(p_.name, p_.expression) for p_ in kinetic.splitting.parts] == [("drift", p**2 / 2), ("kick", -sp.cos(q))]
    # the paper's truncated elastic pendulum: rotations, the kick of H^1 and the g(Z) P_phi^2 shear
    from eplab import hamiltonian as ham

    elastic = eplab.model(ham.truncated_hamiltonian(5), list(ham.STATE[:2]), list(ham.STATE[2:]),
                          parameters={"omega_z": 4.0, "omega_phi": 1.0, "epsilon": 0.05})  # fmt: skip
    names = [p_.name for p_ in elastic.splitting.parts]
    assert names == ["rotation", "kick", "shear"]
    assert sp.simplify(elastic.splitting.parts[2].expression - ham.split(ham.truncated_hamiltonian(5)).h2) == 0


@pytest.mark.parametrize("full", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_the_elastic_pendulum_is_the_system_of_its_hamiltonian(full):
    """The paper's Hamiltonian given to eplab.model by hand derives the paper's splitting and
    runs as the pendulum's Model does, bit for bit: Model.system is that system."""
    from eplab import hamiltonian as ham
    from eplab.pendulum import Model, Resonance

    model = Model(Resonance(4, 1), 0.05, 5, full=full)
    H = ham.full_splitting().total if full else ham.truncated_hamiltonian(5)
    system = eplab.model(H, list(ham.STATE[:2]), list(ham.STATE[2:]), name="elastic-pendulum",
                         parameters={"omega_z": 4.0, "omega_phi": 1.0, "epsilon": 0.05})  # fmt: skip
    assert [p.name for p in system.splitting.parts] == ["rotation", "kick", "shear"]
    x0 = model.on_h2_surface(5.0, 0.0, 1.55, 0.0)
    for method in ("si", "rk4"):
        own, generic = (eplab.integrate(method, x0, 1000.0, dt=0.05, model=m) for m in (model, system))
        np.testing.assert_array_equal(own.final, generic.final)  # 20000 steps
        assert own.max_energy_error == generic.max_energy_error, method


def test_a_hamiltonian_that_cannot_be_split_names_its_term_and_still_runs_runge_kutta():
    q, p = sp.symbols("q p", real=True)
    system = eplab.model(p**2 / 2 + q**2 / 2 + q * p**3 / 10, [q], [p], name="unsplittable")
    with pytest.raises(SplitError, match=r"the term p\*\*3\*q/10 of H has no exact flow"):
        _ = system.splitting
    with pytest.raises(eplab.EplabError, match="si needs a splitting of H"):
        eplab.integrate("si", [0.1, 0.0], 1.0, dt=0.1, model=system)
    orbit = eplab.integrate("rk78", [0.1, 0.0], 10.0, model=system)
    assert orbit.status == "complete" and orbit.max_energy_error < 1e-10


UNSPLITTABLE = sp.symbols("q p", real=True)


@pytest.mark.slow
@pytest.mark.parametrize(("method", "order"), [("gauss4", 4), ("gauss6", 6)])
def test_gauss_legendre_keeps_its_order_and_the_energy_where_no_splitting_fits(method, order):
    q, p = UNSPLITTABLE
    system = eplab.model(p**2 / 2 + q**2 / 2 + q * p**3 / 10, [q], [p], name="unsplittable")
    s0 = [0.8, 0.3]
    exact = eplab.integrate("rk78", s0, 20.0, rtol=1e-14, atol=1e-14, model=system).final
    errors = [np.max(np.abs(eplab.integrate(method, s0, 20.0, dt=dt, model=system).final - exact)) for dt in (0.2, 0.1)]
    assert abs(np.log2(errors[0] / errors[1]) - order) < 0.4, errors
    # symplectic for this non-separable H: the energy error stays bounded, it does not drift
    short, long = (eplab.integrate(method, s0, t, dt=0.2, model=system).max_energy_error for t in (100.0, 2000.0))
    assert long < 1.5 * short, (short, long)
    rk4 = eplab.integrate("rk4", s0, 2000.0, dt=0.2, model=system).max_energy_error
    assert rk4 > 10 * long  # an explicit method of the same order drifts


def test_a_harmonic_oscillator_rotates_exactly_at_any_step_and_its_frequency_compiles_nothing():
    q, p, w = sp.symbols("q p omega", real=True)
    oscillators = [eplab.model(p**2 / 2 + w**2 * q**2 / 2, [q], [p], parameters={w: value}) for value in (1.0, 3.0)]
    assert codegen.library(oscillators[0]) is codegen.library(oscillators[1])
    for system, omega in zip(oscillators, (1.0, 3.0)):
        orbit = eplab.integrate("si", [1.0, 0.0], 100.0, dt=0.5, model=system, times=[37.5])
        t = orbit.times
        exact = np.column_stack([np.cos(omega * t), -omega * np.sin(omega * t)])
        assert np.max(np.abs(orbit.states - exact)) < 1e-12  # a rotation of determinant one, 200 steps


@pytest.mark.parametrize(("method", "order", "dts"), [("si", 4, (0.1, 0.05)), ("yoshida6", 6, (0.2, 0.1)),
                                                      ("rk4", 4, (0.1, 0.05))])  # fmt: skip
def test_the_methods_keep_their_orders_on_henon_heiles(method, order, dts):
    exact = reference(X0, 20.0)
    errors = [np.max(np.abs(eplab.integrate(method, X0, 20.0, dt=dt, model=HH).final - exact)) for dt in dts]
    assert abs(np.log2(errors[0] / errors[1]) - order) < 0.35, errors


def test_henon_heiles_agrees_with_an_independent_integrator():
    exact = reference(X0, 200.0)
    error = lambda orbit: np.max(np.abs(orbit.final - exact))
    assert error(eplab.integrate("yoshida8", X0, 200.0, dt=0.01, model=HH)) < 1e-9
    loose, tight = (error(eplab.integrate("rk78", X0, 200.0, rtol=tol, atol=tol, model=HH)) for tol in (1e-10, 1e-13))
    assert tight < 1e-8 and loose / tight > 30, (loose, tight)  # the error follows the tolerance
    si = eplab.integrate("si", X0, 200.0, dt=0.02, model=HH)
    assert si.max_energy_error < 2e-9 and np.max(np.abs(si.final - exact)) < 1e-6


def test_the_section_is_met_on_its_surface_going_up():
    engine_ = engine.Engine(HH, get_method("si"))
    run = engine_.returns(np.array([X0]), 30, 0.02)
    rows = run.crossings[0]["state"][: run.orbit[0]["crossings"]]
    assert len(rows) == 30
    assert np.max(np.abs(rows[:, 0])) < 1e-12 and np.all(rows[:, 2] > 0)
    assert np.max(np.abs(engine_.energy(rows) - HH.energy(np.array([X0]))[0])) < 1e-9
    P = eplab.section("si", [[0.1, 0.0], [0.6, 0.0]], 10, dt=0.02, E0=1 / 12, model=HH)
    assert P.shape == (2, 10, 2) and np.all(np.isfinite(P[0])) and np.all(np.isnan(P[1]))  # the second is off the level


def chaotic_share(system, energy, t_end=2000.0):
    """The share of a 12 x 10 grid of (y, p_y) inside the level whose <Y> exceeds 3."""
    Y, PY = np.meshgrid(np.linspace(-0.35, 0.55, 12), np.linspace(-0.35, 0.35, 10))
    points = np.column_stack([Y.ravel(), PY.ravel()])
    inside = np.all(np.isfinite(system.lift(points, energy)), axis=1)
    found = eplab.chaos("si", points[inside], t_end, dt=0.02, E0=energy, model=system)
    return float(np.mean(found.megno > 3)), int(inside.sum())


def test_henon_heiles_turns_chaotic_as_the_energy_rises_and_its_separable_cousin_does_not():
    low, _ = chaotic_share(HH, 1 / 12)
    high, _ = chaotic_share(HH, 1 / 7)
    assert low <= 0.1 and high >= 0.6, (low, high)  # Henon & Heiles (1964)
    separable, points = chaotic_share(models.get("henon-heiles-separable"), 1 / 24)
    assert separable == 0.0 and points >= 30


@pytest.mark.slow
def test_the_toda_lattice_keeps_its_integrals_and_reads_regular():
    toda = models.get("toda")
    assert [p.name for p in toda.splitting.parts] == ["drift", "kick"]
    momentum, third = models.toda_integrals(toda)
    bracket = lambda f, g: sum(sp.diff(f, q) * sp.diff(g, p) - sp.diff(f, p) * sp.diff(g, q) for q, p in
                               zip(toda.q, toda.p))  # fmt: skip
    assert sp.simplify(bracket(third, toda.hamiltonian)) == 0  # Henon (1974): the third integral
    s0 = np.array([0.3, -0.1, -0.2, 0.2, -0.5, 0.3])  # total momentum 0
    orbit = eplab.integrate("si", s0, 500.0, dt=0.01, model=toda, times=list(np.linspace(0, 500, 51)))
    f = sp.lambdify([toda.state], (momentum, third))
    values = np.array([f(s) for s in orbit.states])
    assert np.max(np.abs(values[:, 0])) < 1e-13  # the kicks depend on differences: sum p moves by round-off
    assert np.max(np.abs(values[:, 1] - values[0, 1])) < 1e-8 and orbit.max_energy_error < 1e-8
    found = eplab.chaos("si", [[-0.1, -0.2, -0.5, 0.3], [0.2, 0.0, 0.1, -0.2]], 2000.0, dt=0.02, E0=0.3, model=toda)
    assert np.all(np.abs(found.megno - 2) < 0.5), found.megno  # a torus: <Y> -> 2


@pytest.mark.slow
def test_the_swinging_spring_keeps_its_angular_momentum_and_its_plane_and_matches_polar_coordinates():
    spring = models.get("swinging-spring")
    assert [p.name for p in spring.splitting.parts] == ["rotation", "kick"]
    s0 = np.array([0.05, 0.02, 1.1, 0.0, 0.03, 0.0])
    orbit = eplab.integrate("si", s0, 200.0, dt=0.01, model=spring, times=list(np.linspace(0, 200, 41)))
    L = orbit.states[:, 0] * orbit.states[:, 4] - orbit.states[:, 1] * orbit.states[:, 3]
    assert np.max(np.abs(L - L[0])) < 1e-13  # every flow of the splitting commutes with turns about z
    planar = eplab.integrate("rk78", [0.1, 0.0, 1.0, 0.0, 0.0, 0.0], 30.0, model=spring)
    assert planar.final[1] == 0.0 and planar.final[4] == 0.0
    # the same plane in polar coordinates (r, theta from the downward vertical): another H, another code
    r, th, pr, pth = sp.symbols("r theta p_r p_theta", real=True)
    polar = eplab.model(pr**2 / 2 + pth**2 / (2 * r**2) + 4 * (r - 0.75) ** 2 / 2 - r * sp.cos(th), [r, th], [pr, pth],
                        name="spring-polar")  # fmt: skip
    # p_theta^2 / (2 r^2) is a shear, as the paper's g(Z) P_phi^2 is: r and p_theta stay along its flow
    assert [p.name for p in polar.splitting.parts] == ["drift", "kick", "shear"]
    start = [np.hypot(0.1, 1.0), np.arctan2(0.1, 1.0), 0.0, 0.0]
    for method, options in (("rk78", {}), ("yoshida8", {"dt": 0.005})):
        ring = eplab.integrate(method, start, 30.0, model=polar, **options)
        R, TH = ring.final[0], ring.final[1]
        assert abs(R * np.sin(TH) - planar.final[0]) < 1e-9 and abs(R * np.cos(TH) - planar.final[2]) < 1e-9, method


def test_a_system_pickled_to_another_process_names_the_same_module():
    """The compiling processes and dask workers get a system by pickle. The pendulum's truncated H
    is an expansion whose terms sympy's own pickling would reorder (another srepr, another
    digest, another module compiled in vain); the system keeps its trees term for term."""
    for system in (Model(Resonance.parse("4:1"), 0.1, 5).system, eplab.model(HH.hamiltonian, list(HH.q), list(HH.p),
                                                                           section=HH.q[1] - HH.p[0] / 3)):  # fmt: skip
        again = pickle.loads(pickle.dumps(system))
        assert sp.srepr(again.hamiltonian) == sp.srepr(system.hamiltonian)
        assert sp.srepr(again.section) == sp.srepr(system.section)
        assert again.digest == system.digest and again.values == system.values
        assert codegen.library(again, get_method("si"), "orbits") is codegen.library(system, get_method("si"), "orbits")
    expanded = Model(Resonance.parse("4:1"), 0.1, 5).system.hamiltonian
    assert sp.srepr(pickle.loads(pickle.dumps(expanded))) != sp.srepr(expanded)  # sympy's pickling reorders it


def test_the_cache_key_is_the_expressions_not_the_values():
    changed = eplab.model(HH.hamiltonian + x**4, list(HH.q), list(HH.p), name="henon-heiles")
    assert changed.digest != HH.digest
    a, b = (codegen.library(s).stem for s in (HH, changed))
    assert a != b and HH.digest[:4] not in b
    again = models.get("henon-heiles")
    assert codegen.library(again) is codegen.library(HH)


def test_the_reversors_are_detected():
    assert set(HH.reversors) == {(1, 1, -1, -1), (-1, 1, 1, -1)}  # time reversal, and x -> -x with it
    spring = models.get("swinging-spring")
    assert (1, 1, 1, -1, -1, -1) in spring.reversors and (-1, 1, 1, 1, -1, -1) in spring.reversors
    assert (1, 1, -1, -1, -1, 1) not in spring.reversors  # gravity breaks z -> -z


def test_bad_systems_are_refused_by_name():
    q, p, k = sp.symbols("q p k")
    with pytest.raises(eplab.EplabError, match="neither coordinates nor given parameters"):
        eplab.model(p**2 / 2 + k * q**2, [q], [p])
    with pytest.raises(eplab.EplabError, match="pair up"):
        eplab.model(p**2 / 2, [q, k], [p])
    with pytest.raises(TypeError, match="q must be a list of sympy symbols"):
        eplab.model(p**2 / 2, ["q"], [p])
    with pytest.raises(TypeError, match="the Hamiltonian must be a sympy expression"):
        eplab.model("p**2/2", [q], [p])
    with pytest.raises(ValueError, match="parameter k must be finite"):
        eplab.model(p**2 / 2 + k * q**2, [q], [p], parameters={"k": float("nan")})
    with pytest.raises(eplab.EplabError, match=r"x0 must have shape \(2,\)"):
        eplab.integrate("rk4", [0.1, 0.0, 0.0, 0.0], 1.0, dt=0.1, model=eplab.model(p**2 / 2 + q**2 / 2, [q], [p]))


def test_eplab_kernels_show_prints_the_c_a_method_runs_on():
    from helpers import eplab as cli

    shown = cli("kernels", "show", "henon-heiles", "rk4")
    assert shown.returncode == 0, shown.stderr
    path = Path(shown.stdout.splitlines()[0].removeprefix("# "))
    assert shown.stdout.split("\n", 1)[1] == path.read_text()
    assert path.name.startswith("eplab_rk4_henon_heiles_") and path.suffix == ".c"
    assert "static inline void step(double *s, double h, " in shown.stdout and '#include "drivers.c"' in shown.stdout
    assert "x**2*y" in shown.stdout.splitlines()[3]  # the unit says the H it was written from
    pendulum = cli("kernels", "show", "elastic-pendulum", "gauss4", "--degree", "6")  # every method runs on every model
    assert pendulum.returncode == 0 and "eplab_gauss4_elastic_pendulum_degree_6_" in pendulum.stdout.splitlines()[0]
    listed = cli("models")
    assert [line.split()[0] for line in listed.stdout.splitlines()] == ["elastic-pendulum", *models.MODELS]
    for args, message in ((("kernels", "show", "nope", "si"), "unknown model 'nope'"),
                          (("kernels", "show", "toda", "nope"), "unknown method 'nope'"),
                          (("kernels", "show", "elastic-pendulum", "si", "--degree", "2"), "degree = 2 must be between 3")):  # fmt: skip
        refused = cli(*args)
        assert refused.returncode == 2 and message in refused.stderr and len(refused.stderr.splitlines()) == 1


def test_a_recipe_names_a_system_and_its_study_records_and_draws(tmp_path):
    from eplab import review

    section = eplab.run("henon-heiles-section", t_end=200.0, methods=["si", "gauss4"])
    assert section.summary["status"] == "complete" and "resonance" not in section.parameters
    path = section.save(tmp_path)
    recorded = review.read(path)  # rerun's own reader
    xy, orbit = recorded.points["/poincare_section/si/section"]
    si = section.points["si"]["section"]
    assert np.array_equal(xy, si.astype(np.float32)) and len(np.unique(orbit)) == 12
    assert recorded.summary["coordinates"] == ["y", "p_y"]
    # every point of the section lies on the level of its orbit to SI's accuracy at this step
    assert section.metrics["si"]["max_abs_energy_error"] < 1e-7 and section.metrics["gauss4"]["max_abs_energy_error"] < 1e-7
    figure = review.figure([recorded])
    assert [ax.get_xlabel() for ax in figure.axes] == ["$y$"] * 4 and figure.axes[0].get_ylabel() == "$p_y$"
    wp = eplab.run("henon-heiles-work-precision", methods=["si", "gauss4", "rk78"], dts=[0.1, 0.05], tolerances=[1e-10],
                   repeats=1, t_end=100.0)  # fmt: skip
    runs = {(r["method"], r["value"]): r for r in wp.summary["orbits"]["x0"]["runs"]}
    order = lambda m: np.log2(runs[m, 0.1]["final_error"] / runs[m, 0.05]["final_error"])
    assert abs(order("si") - 4) < 0.4 and abs(order("gauss4") - 4) < 0.4
    with pytest.raises(eplab.EplabError, match="'eps' is a parameter of the elastic pendulum"):
        eplab.run("henon-heiles-section", eps=0.1)
    with pytest.raises(eplab.EplabError, match="'x0' is a parameter of a system"):
        eplab.run("work-precision", x0=[0.0, 0.1, 0.2, 0.3])


def test_the_energy_drift_of_a_chaotic_henon_heiles_orbit_is_bounded_for_si_and_linear_for_rk4():
    """The paper's Fig. 3 on another system: on a chaotic orbit at E = 1/8, SI keeps a modified
    Hamiltonian, so |H - H(0)| is as large over [1e4, 2e4] as over [0, 1e4]; RK4's energy decays
    at a steady rate, so its largest error doubles with the time (measured 1.0009 and 2.058)."""
    run = eplab.run("henon-heiles-energy-drift", t_end=2e4, methods=["si", "rk4"], bins=100)
    growth = {}
    for method in ("si", "rk4"):
        error = np.max(np.abs(run.computed.trajectories[method][0].envelope), axis=1)
        growth[method] = error[50:].max() / error[:50].max()
    assert growth["si"] < 1.2 and 1.7 < growth["rk4"] < 2.4
    assert run.metrics["rk4"]["final_energy_error"] < 0 < run.metrics["si"]["max_abs_energy_error"] < 1e-7
    with pytest.raises(eplab.EplabError, match=r"x0 = \[0.0, 0.1\] must have 4 entries"):
        eplab.run("henon-heiles-energy-drift", x0=[0.0, 0.1])


@pytest.mark.slow
def test_a_section_of_its_own_is_crossed_in_its_direction():
    """y = 0 crossed downward: every crossing on y = 0 with p_y < 0, the same crossings whichever
    method locates them."""
    down = eplab.model(HH.hamiltonian, list(HH.q), list(HH.p), section=y, direction=-1, name="henon-heiles-y")
    assert down.digest != HH.digest  # the section is part of what the code follows from
    located = {}
    for name, options in (("si", {"dt": 0.01}), ("rk78", {"rtol": 1e-13, "atol": 1e-13})):
        run = engine.Engine(down, get_method(name)).integrate(np.array([X0]), 100.0, crossings=64, **options)
        rows = run.crossings[0][: run.orbit[0]["crossings"]]
        assert len(rows) > 10 and np.max(np.abs(rows["state"][:, 1])) < 1e-12 and np.all(rows["state"][:, 3] < 0)
        located[name] = rows["t"]
    assert len(located["si"]) == len(located["rk78"]) and np.max(np.abs(located["si"] - located["rk78"])) < 1e-6
    with pytest.raises(eplab.EplabError, match="points lift onto the default section"):
        eplab.section("si", [[0.1, 0.0]], 5, dt=0.02, E0=0.1, model=down)


def test_a_compositions_ensemble_in_blocks_is_its_orbits_one_by_one_bit_for_bit():
    rng = np.random.default_rng(0)
    X = HH.lift(rng.uniform(-0.2, 0.2, (40, 2)), 0.1)
    X = X[np.all(np.isfinite(X), axis=1)]
    si = engine.Engine(HH, get_method("si"))
    blocks = si.integrate(X, 50.0, dt=0.02, crossings=32, bins=10)  # in blocks: no samples asked
    alone = si.integrate(X, 50.0, dt=0.02, crossings=32, bins=10, times=[50.0])  # one by one
    assert len(X) > 20 and np.array_equal(blocks.X, alone.X)
    assert np.array_equal(blocks.orbit["crossings"], alone.orbit["crossings"]) and blocks.orbit["crossings"].min() > 5
    assert np.array_equal(blocks.crossings, alone.crossings) and np.array_equal(blocks.envelope, alone.envelope)


def test_a_model_that_is_no_name_is_one_line():
    from helpers import eplab as cli

    for value in ("[1, 2]", "{a = 1}", "3"):
        refused = cli("run", "henon-heiles-section", "--set", f"model={value}")
        assert refused.returncode == 2 and len(refused.stderr.splitlines()) == 1, refused.stderr
        assert "model" in refused.stderr and "Traceback" not in refused.stderr


LOAD_ONE = """
import sys
import eplab
from eplab import codegen, models
from eplab.methods import get_method
from eplab.pendulum import Model, Resonance
hh = models.get("henon-heiles")
twins = [eplab.model(hh.hamiltonian, list(hh.q), list(hh.p), name=name) for name in sys.argv[1:]]
for twin in twins:
    codegen.library(twin, get_method("rk4"), "orbits")
print(codegen.library(twins[-1], get_method("rk4"), "orbits").stem)
"""


def test_a_tableaus_module_imports_its_own_systems_whatever_was_loaded_before(tmp_path):
    """Two systems of one H under two names: a tableau's module written after the first was loaded
    must name its own system's module, which a fresh process finds alone."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "EPLAB_CACHE_DIR": str(tmp_path)}
    first = subprocess.run([sys.executable, "-c", LOAD_ONE, "one", "two"], capture_output=True, text=True, env=env,
                           check=False)  # fmt: skip
    alone = subprocess.run([sys.executable, "-c", LOAD_ONE, "two"], capture_output=True, text=True, env=env,
                           check=False)  # fmt: skip
    assert first.returncode == 0 and alone.returncode == 0, (first.stderr[-300:], alone.stderr[-300:])
    assert first.stdout == alone.stdout and "_two_" in first.stdout


@pytest.mark.slow
def test_a_three_degree_of_freedom_section_keeps_the_angular_momentum_at_every_crossing():
    """The swinging spring's section x = 0 is four-dimensional: its start points lie in the slice
    (z, p_z) = (1, 0) and its crossings are drawn in (y, p_y). Every crossing keeps the start's
    angular momentum L_z = -y p_x, p_x read off H = E0 + (H - H(0)) at the crossing: SI's flows
    each commute with turns about the vertical (round-off), RKF7(8) drifts at its tolerance."""
    spring = models.get("swinging-spring")
    run = eplab.run("swinging-spring-section", t_end=500.0)
    E0, points = run.parameters["E0"], run.parameters["points"]
    assert run.summary["coordinates"] == ["y", "p_y"]
    for method, tolerance in (("si", 1e-12), ("rk78", 1e-7)):
        drawn = run.points[method]["section"]
        assert len(drawn) == run.metrics[method]["crossings"] > 400
        for k, tr in enumerate(run.computed.trajectories[method]):
            y, z, p_y, p_z, dH = tr.crossings[:, 1:].T
            zero = np.zeros_like(y)
            p_x = np.sqrt(2 * (E0 + dH - spring.energy(np.column_stack([zero, y, z, zero, p_y, p_z]))))
            x0 = spring.lift([[points[k][0], 1.0, points[k][1], 0.0]], E0)[0]
            assert x0[2] == 1.0 and x0[5] == 0.0  # started in the slice
            L0 = x0[0] * x0[4] - x0[1] * x0[3]
            assert np.max(np.abs(-y * p_x - L0)) < tolerance, (method, k)


@pytest.mark.slow
def test_the_swinging_springs_chaos_grows_with_the_energy_and_lives_at_small_angular_momentum():
    """Near the hanging point the map reads regular: there the spring is its three-wave
    averaging, which is integrable (N, J and H_bar). Higher up, the chaotic share grows with the
    energy, and it sits at small |y|, the near-planar swings of small L_z = -y p_x: the orbits
    that circle the vertical keep to their tori."""
    share = {}
    for E0 in (0.1, 1.5, 2.5):
        run = eplab.run("swinging-spring-chaos-map", E0=E0, grid=[30, 30], points=[[0.05, 0.1]])
        share[E0] = run.metrics["si"]["chaotic_fraction"]
        if E0 == 1.5:
            (megno,) = [r.values for r in run.computed.rasters if r.path == "si/map/megno"]
            x0, x1, _, _ = run.summary["chaos"]["box"]
            y = x0 + (np.arange(30) + 0.5) * (x1 - x0) / 30
            chaotic = megno > 4.0
            inner, outer = np.abs(y) < 0.05 * x1, np.abs(y) > 0.4 * x1  # 0.73 and 0.03 of them measured
            reached = np.isfinite(megno)
            assert chaotic[:, inner].sum() / reached[:, inner].sum() > 0.5
            assert chaotic[:, outer].sum() / reached[:, outer].sum() < 0.1
    assert share[0.1] == 0.0 and 0.05 < share[1.5] < share[2.5]  # measured 0, 0.115, 0.159


@pytest.mark.slow
def test_the_swinging_spring_work_precision_recipe_keeps_the_orders_against_its_reference():
    """On three degrees of freedom, against the long-double Taylor reference: SI's final-state
    error falls as dt^4 and Yoshida 6's as dt^6 on the recipe's orbit out of the vertical plane."""
    wp = eplab.run("swinging-spring-work-precision", methods=["si", "yoshida6", "rk78"], dts=[0.1, 0.05],
                   tolerances=[1e-10], repeats=1, t_end=100.0)  # fmt: skip
    runs = {(r["method"], r["value"]): r for r in wp.summary["orbits"]["x0"]["runs"]}
    order = lambda m: np.log2(runs[m, 0.1]["final_error"] / runs[m, 0.05]["final_error"])
    assert abs(order("si") - 4) < 0.4 and abs(order("yoshida6") - 6) < 0.6
    assert runs["rk78", 1e-10]["final_error"] < 1e-7


def test_the_studies_of_the_pendulums_own_objects_refuse_a_system_in_one_line(tmp_path):
    """error-vs-time (the normal mode's exact solution), deps-fit and continuation (the m:n
    chains) have nothing to measure on another system: a recipe that names one is refused."""
    from helpers import eplab as cli

    from eplab import recipes

    for study, message in (("error-vs-time", "error-vs-time measures the elastic pendulum's normal mode"),
                           ("deps-fit", "model = 'henon-heiles' must be truncated, full or both"),
                           ("continuation", "continuation follows the elastic pendulum's resonance chains")):  # fmt: skip
        text = recipes.available()[study].read_text().replace("[parameters]", '[parameters]\nmodel = "henon-heiles"', 1)
        # the recipe's own model goes, and error-vs-time's pendulum parameters, refused by name otherwise
        dropped = ("model = ", *(("resonance ", "w_z ", "w_phi ", "eps ", "degree ") if study == "error-vs-time" else ()))
        lines = [line for line in text.splitlines() if line == 'model = "henon-heiles"' or not line.startswith(dropped)]
        path = tmp_path / f"{study}.toml"
        path.write_text("\n".join(lines) + "\n")
        refused = cli("run", str(path), "--out", str(tmp_path))
        assert refused.returncode == 2 and message in refused.stderr and len(refused.stderr.splitlines()) == 1, study
    assert not list(tmp_path.glob("*.rrd"))
