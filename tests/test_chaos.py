"""Tangent maps of the methods and the chaos indicators computed with them.

Tolerances and their reasons:
- central differences with h = 1e-4 err by h^2 |D^3 F| / 6 ~ 1e-9 (truncation) plus
  eps_mach |F| / h ~ 1e-12 (rounding), relative; 1e-6 leaves room and still catches any wrong
  entry of a Jacobian (one of order 1).
- J^T Omega J = Omega for the splittings: each step's Jacobian is symplectic to rounding, so
  1e4 steps leave ~1e4 eps_mach ||J||^2 at worst (random-walk growth measured 1e-14); 1e-12.
"""

import json
from fractions import Fraction

import numpy as np
import pytest
from helpers import eplab, libraries
from rerun.chunk import RrdReader

from eplab import api, recipes, review
from eplab.analysis.chaos import TangentRun, indicators, layer_across, tangent_directions, tangent_map
from eplab.analysis.resonance_domain import resonance_domain
from eplab.analysis.section_map import SectionMap
from eplab.engine import compile_ahead
from eplab.integration import Probe, integrate, integrate_ensemble, step
from eplab.methods import METHODS, get_method
from eplab.methods.base import Composition, RungeKutta, strang_flows, tableau_rows
from eplab.pendulum import Model, Resonance
from eplab.studies import chaos_map
from eplab.studies.base import model_of
from eplab.studies.chaos_map import map_warms

OMEGA = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.eye(2), np.zeros((2, 2))]])
# a user's own methods, built in Python and registered nowhere
LEAPFROG_321 = Composition("user-strang-321", 2, strang_flows("H3", "H2", "H1"), "a test's own")
HEUN = RungeKutta("user-heun", 2, (Fraction(0), Fraction(1)), tableau_rows({(2, 1): Fraction(1)}, 2),
                  (Fraction(1, 2), Fraction(1, 2)), "a test's own")  # fmt: skip


@pytest.fixture(scope="module")
def model31():
    """3:1 at eps = 0.45 (degree 8), the chaos map's default: a chaotic layer beside regular orbits."""
    return Model(Resonance.parse("3:1"), 0.45, 8)


@pytest.mark.parametrize("method", [METHODS["si"], METHODS["rk4"], pytest.param(METHODS["rk78"], marks=pytest.mark.slow),
                                    LEAPFROG_321, HEUN],
                         ids=lambda m: m.name)  # fmt: skip
def test_the_tangent_map_is_the_derivative_of_the_methods_own_step(model41, method):
    x = model41.in_section(5.0, 1.0, 0.2, "H")
    x_n, J = tangent_map(model41, method, x, 0.05, 10)

    def steps(y):
        for _ in range(10):
            y = step(model41, method, y, 0.05)
        return y

    h = 1e-4
    central = np.column_stack([(steps(x + h * e) - steps(x - h * e)) / (2 * h) for e in np.eye(4)])
    assert np.max(np.abs(J - central)) <= 1e-6 * np.max(np.abs(J))
    np.testing.assert_allclose(x_n, steps(x), rtol=0, atol=1e-13)


@pytest.mark.slow
def test_an_embedded_pairs_tangent_takes_the_states_steps(model41):
    """RK78 under error control: its tangent vectors take the steps the state's error sets, so
    the state is the plain adaptive run's, bit for bit, and the Jacobian is the exact flow's to
    the pair's accuracy (2.4e-11 from the fixed-step RK78's at dt = 0.01, measured)."""
    x = model41.in_section(5.0, 1.0, 0.2, "H")
    run = TangentRun(model41, METHODS["rk78"], np.tile(x, (4, 1)), None, np.eye(4), rtol=1e-13, atol=1e-13)
    run.advance(10.0)
    J = (run.V * np.exp(run.growth["log_growth"])[:, None]).T
    plain = integrate(model41, METHODS["rk78"], x, 10.0, rtol=1e-13, atol=1e-13, probe=Probe("none", bins=1, tail=0.0))
    np.testing.assert_array_equal(run.X[0], plain.state)
    assert run.orbit["accepted"][0] == plain.steps
    _, fixed = tangent_map(model41, METHODS["rk78"], x, 0.01, 1000)
    assert np.max(np.abs(J - fixed)) < 1e-9 * np.max(np.abs(J))


@pytest.mark.parametrize("name", ["si", "strang", "yoshida8"])
def test_the_splittings_tangent_maps_are_symplectic(model41, name):
    x = model41.in_section(5.0, 1.0, 0.0, "H")  # an invariant circle inside the 4:1 chain
    _, J = tangent_map(model41, METHODS[name], x, 0.05, 10_000)
    assert np.max(np.abs(J.T @ OMEGA @ J - OMEGA)) <= 1e-12 * np.linalg.norm(J, 2) ** 2


def test_rk4s_tangent_map_is_not_symplectic(model41):
    """The contrast that makes the test above mean something: 3e-3 measured."""
    _, J = tangent_map(model41, METHODS["rk4"], model41.in_section(5.0, 1.0, 0.0, "H"), 0.05, 10_000)
    assert np.max(np.abs(J.T @ OMEGA @ J - OMEGA)) > 1e-4 * np.linalg.norm(J, 2) ** 2


def test_the_normal_modes_tangent_map_in_closed_form(model41):
    """On the normal mode (Phi = P_phi = 0) H^1 and H^2 have no Z-only part and Phi enters
    evenly, so every step's Jacobian is block-diagonal and its (Z, P_z) block is the rotation
    by w_z h: after n steps, by w_z n h."""
    n, h = 1000, 0.05
    _, J = tangent_map(model41, METHODS["si"], np.array([0.3, 0.0, 1.2, 0.0]), h, n)
    a = model41.frequencies[0] * n * h
    np.testing.assert_allclose(J[np.ix_([0, 2], [0, 2])], [[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]],
                               rtol=0, atol=1e-12)  # fmt: skip
    assert not J[np.ix_([0, 2], [1, 3])].any() and not J[np.ix_([1, 3], [0, 2])].any()
    assert abs(np.linalg.det(J[np.ix_([1, 3], [1, 3])]) - 1) < 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("name", ["si", "strang"])
def test_a_tangent_run_follows_the_methods_own_orbit_bit_for_bit(model31, name):
    X0 = np.array([model31.in_section(5.0, phi, 0.0, "H") for phi in np.linspace(0.5, 3.0, 20)])
    run = TangentRun(model31, METHODS[name], X0, 0.05)
    run.advance(100.0)
    plain = integrate_ensemble(model31, METHODS[name], X0, 100.0, dt=0.05, probe=Probe("none", bins=1, tail=0.0))
    np.testing.assert_array_equal(run.X, [t.state for t in plain])
    alone = integrate(model31, METHODS[name], X0[7], 100.0, dt=0.05, probe=Probe("none", bins=1, tail=0.0))
    np.testing.assert_array_equal(run.X[7], alone.state)


def test_the_ensemble_equals_single_orbits(model31):
    X0 = np.array([model31.in_section(5.0, phi, p, "H") for phi in (0.5, 1.5, 2.5) for p in (0.0, 0.7)] * 6)
    together = indicators(model31, METHODS["si"], X0, 200.0, 0.05)
    for k in (0, 5, 17, 35):
        alone = indicators(model31, METHODS["si"], X0[k], 200.0, 0.05)
        for field in ("megno", "fli", "lyapunov"):
            np.testing.assert_array_equal(getattr(alone, field)[0], getattr(together, field)[k])
        np.testing.assert_array_equal(alone.tangents[0], together.tangents[k])


@pytest.mark.slow
def test_megno_tends_to_2_on_invariant_tori(model41):
    """<Y> = 2 - O(ln t / t) where |v| grows linearly; at eps = 0.05 the twist is weak, so this
    needs t = 2e6 (1.97 and 1.976 measured, 1.92 at t = 1e6)."""
    X0 = np.array([model41.in_section(5.0, phi, 0.0, "H") for phi in (1.0, 2.0)])  # inside and outside the chain
    found = indicators(model41, METHODS["si"], X0, 2e6, 0.1)
    assert np.all(np.abs(found.megno - 2) < 0.05)


def test_megno_tends_to_0_at_an_elliptic_periodic_point(model41):
    """There |v| stays bounded (v on the energy surface), and <Y> decays like 1/t: 0.26 at
    t = 1e4, 0.044 at 1e5 measured. An orbit 0.02 beside it lies on a torus: <Y> climbs to 2."""
    P = SectionMap(model41, METHODS["si"], 0.05, 5.0)
    elliptic = resonance_domain(P, model41.resonance).chain.elliptic[0].xy
    found = indicators(model41, METHODS["si"], P.lift(np.array([elliptic, elliptic + [0.02, 0.0]])), 1e5, 0.05)
    assert found.megno[0] < 0.1 and found.megno[1] > 0.25


@pytest.mark.slow
def test_a_chaotic_orbits_lyapunov_exponent_two_ways(model31):
    """The same orbit (the tangent run follows the method's own, bit for bit) and its neighbour
    at 1e-8, renormalised every unit of time (Benettin): their exponents agree to 5% (5e-5
    measured); beyond the orbit's horizon of predictability, ln(1e16) / lambda ~ 3e3, two
    computations that differ by rounding would follow different orbits of the layer."""
    x0 = model31.in_section(5.0, 3.2256410, -0.6102564, "H")  # in the chaotic layer of the map
    found = indicators(model31, METHODS["si"], x0, 1e4, 0.05)
    lam = found.lyapunov[0]
    assert lam > 3e-3  # chaotic (0.0101 measured): on a torus L_n / t is about ln(t) / t, 9e-4 here
    a, b = x0.copy(), x0 + 1e-8 * tangent_directions(model31, x0[None])[0]
    total, probe = 0.0, Probe("none", bins=1, tail=0.0)
    for _ in range(10_000):
        a, b = (tr.state for tr in integrate_ensemble(model31, METHODS["si"], np.array([a, b]), 1.0, dt=0.05,
                                                      probe=probe))  # fmt: skip
        d = np.linalg.norm(b - a)
        total += np.log(d / 1e-8)
        b = a + (b - a) * 1e-8 / d
    assert abs(total / 1e4 / lam - 1) < 0.05


@pytest.mark.slow
def test_megno_grows_like_lambda_t_over_2_on_a_chaotic_orbit():
    """In the chaotic sea of 3:1 at eps = 0.55. Finite-time exponents of an orbit in a mixed
    phase space wander (the fitted slope of <Y> over [0, t] was 0.90..0.99 of lambda / 2 for
    four orbits at t = 1e6, 0.84..1.37 at t = 1e5), hence 15% at t = 1e6."""
    model = Model(Resonance.parse("3:1"), 0.55, 8)
    run = TangentRun(model, METHODS["si"], model.in_section(5.0, 0.82068966, 1.05517241, "H")[None], 0.05)
    t, megno = [], []
    for k in range(1, 101):
        run.advance(1e4 * k)
        found = run.indicators()
        t.append(found.t[0])
        megno.append(found.megno[0])
    slope = np.polyfit(t, megno, 1)[0]
    assert found.lyapunov[0] > 0.02 and abs(slope / (found.lyapunov[0] / 2) - 1) < 0.15


@pytest.mark.slow
def test_the_classification_barely_moves_from_dt_to_dt_over_2(model31):
    """99.6% of a 40 x 40 grid measured; the points that change sit on the layer's edge."""
    P = SectionMap(model31, METHODS["si"], 0.05, 5.0)
    g = np.linspace(-3.4, 3.4, 40)
    X = P.lift(np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2))
    X = X[np.all(np.isfinite(X), axis=1)]
    coarse = indicators(model31, METHODS["si"], X, 2000.0, 0.05).megno > 4
    fine = indicators(model31, METHODS["si"], X, 2000.0, 0.025).megno > 4
    assert 0.01 < coarse.mean() < 0.2  # a layer, neither nothing nor a sea
    assert np.mean(coarse == fine) >= 0.98


@pytest.mark.slow
def test_chaos_map_run_its_recording_and_json(tmp_path):
    r = eplab("run", "chaos-map", "--set", "grid=[24,20]", "--t-end", "500", "--methods", "si,rk78", "--out",
              str(tmp_path), "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    row, chaos = summary["methods"]["si"], summary["chaos"]
    # RK78 under error control sees the same chaos (its orbits differ by its error, not its map's)
    assert abs(summary["methods"]["rk78"]["chaotic_fraction"] - row["chaotic_fraction"]) < 0.02
    assert "needs a fixed-step method" in chaos["chains"]["rk78"]["reason"]
    assert 0 < row["chaotic_fraction"] < 0.5 and row["escaped"] == 0
    assert chaos["threshold"] == 4 and chaos["grid"] == [24, 20] and chaos["chains"]["si"]["found"]
    store = RrdReader(summary["recording"]).store().stream().collect()
    image = store.reader(index=None, contents="/chaos_map/si/map/megno").to_arrow_table()
    buffer = image.column("/chaos_map/si/map/megno:DepthImage:buffer")[0].as_py()
    assert len(buffer[0]) == 24 * 20 * 4  # float32 pixels
    assert any("/chaos_map/si/map/elliptic" in str(c) for c in store.schema())
    # the figure from the recording alone: the map read back is the run's, its axes the paper's
    fig = review.figure([review.read(summary["recording"])])
    megno_axes, fli_axes = fig.axes[:2]  # then their colour bars
    values = megno_axes.get_images()[0].get_array()
    assert values.shape == (20, 24) and values.mask.sum() > 0  # the corners are off the level
    assert np.mean(values.compressed() > 4) == pytest.approx(row["chaotic_fraction"], abs=1e-12)
    assert (megno_axes.get_xlabel(), megno_axes.get_ylabel()) == (r"$\phi$", r"$p_\phi$")
    assert megno_axes.get_images()[0].get_clim() == (0.0, 8.0) and "FLI" in fli_axes.get_title()
    assert len(megno_axes.lines) == 2 * 6  # the separatrices: outer and inner of 3:1's six islands


@pytest.mark.slow
def test_a_chaos_map_runs_only_what_it_compiled_before_it_started():
    """A first chaos-map compiles each method's tangents, its drawn orbits and the chain's
    section map one per core before the map starts (it used to compile them one at a time in
    the map's own clock, in silence): after that, the map loads no library it had not."""
    params = recipes.resolve(recipes.load("chaos-map"), {"grid": [4, 4], "t_end": 10.0, "methods": ["si", "rk78"]})
    model = model_of(params)
    compile_ahead(map_warms(model, [get_method(m) for m in params["methods"]], params))
    before = libraries()
    result = chaos_map.run(params)
    assert result.report["chaos"]["chains"]["si"]["found"] and len(result.trajectories["rk78"]) == 4
    assert libraries() == before


@pytest.mark.parametrize("args, message", [
    (["--set", "grid=[1,20]"], "grid = [1.0, 20.0] must be [n_phi, n_p_phi]"),
    (["--set", "methods=dop853"], "method dop853 has no tangent map"),
    (["--set", "direction=[1,0]"], "direction = [1.0, 0.0] must have 4 components"),
    (["--set", "domain=3"], "domain must be bool"),
    (["--t-end", "100.01"], "is not a whole number of steps"),
])  # fmt: skip
def test_chaos_map_bad_input_is_one_line_and_exit_2(args, message, tmp_path):
    r = eplab("run", "chaos-map", *args, "--out", str(tmp_path))
    assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_the_chaotic_layer_across_a_saddle():
    """3:1 at eps = 0.45, where the chaos map shows the chain beside a chaotic region: the layer
    on the line through a saddle reaches 0.58% (in) and 0.78% (out) of d_eps at t = 1e4; at
    eps = 0.27 (a point of deps-fit's grid) nothing chaotic within 1.5e-4 d_eps. The samples
    are a factor 1.16 apart in distance, so each extent is known to 16%."""
    widths = {}
    for eps in (0.45, 0.2725318):
        d = api.resonance_domain("3:1", eps, dt=0.025)
        P = SectionMap(api.paper_model("3:1", eps), METHODS["si"], 0.025, 5.0)
        layer = layer_across(P, d.chain.hyperbolic[0].xy, 1.5 * d.d_eps, 1e4, 4.0)
        assert layer.s.size == 128 and not np.any(layer.s == 0)
        widths[eps] = np.array(layer.extent) / d.d_eps
    assert np.all((widths[0.45] > 0.004) & (widths[0.45] < 0.012))
    assert not widths[0.2725318].any()


@pytest.mark.slow
def test_a_chaos_map_replays_identically_pixels_included(tmp_path):
    """Run twice, the second replayed: the first may compile the kernels, and the chain's
    pendulum check of a run on freshly compiled kernels differs from one on cached kernels
    by 3e-9 (measured; the maps themselves agree bit for bit)."""
    args = ["run", "chaos-map", "--set", "grid=[24,20]", "--t-end", "500", "--out", str(tmp_path), "--json"]
    eplab(*args)
    summary = json.loads(eplab(*args).stdout)
    p = eplab("replay", summary["recording"])
    assert p.returncode == 0 and "replay: identical" in p.stdout, p.stdout + p.stderr
