"""Crossings of Sigma = {z = 0, p_z > 0}: located to the method's own accuracy, in ensembles."""

import numpy as np
import pytest
from helpers import eplab

from eplab.errors import EplabError
from eplab.integration import Probe, integrate, integrate_ensemble
from eplab.methods import METHODS
from eplab.pendulum import Model, Resonance

SI, RK78 = METHODS["si"], METHODS["rk78"]
SECTION = Probe("energy", bins=10, tail=0.0, section=True)


@pytest.fixture(scope="module")
def decoupled():
    """eps = 1e-12: the coupling moves an orbit by ~eps t, far below what the test resolves."""
    return Model(Resonance.parse("4:1"), 1e-12, 5)


def exact_crossings(x0, k):
    """From Z = 0, P_z > 0: Z = P_z sin 4t rises through 0 at t = 2 pi k / 4; (Phi, P_phi) turn at rate 1."""
    t = 2 * np.pi * k / 4
    return t, x0[1] * np.cos(t) + x0[3] * np.sin(t), x0[3] * np.cos(t) - x0[1] * np.sin(t)


@pytest.mark.parametrize("method, kw, tol", [(SI, {"dt": 0.05}, 1e-12), (RK78, {"rtol": 1e-14, "atol": 1e-14}, 1e-10)],
                         ids=["si", "rk78"])  # fmt: skip
def test_decoupled_crossings_are_the_exact_ones(decoupled, method, kw, tol):
    x0 = decoupled.on_h2_surface(5.0, 0.0, 1.0, 0.5)
    tr = integrate(decoupled, method, x0, 100.0, probe=SECTION, **kw)
    t, phi, p_phi = exact_crossings(x0, np.arange(1, len(tr.crossings) + 1))
    assert len(tr.crossings) == 63  # 100 / (pi / 2) crossings
    assert np.abs(tr.crossings[:, 0] - t).max() < tol
    assert np.abs(tr.crossings[:, 1] - phi).max() < tol and np.abs(tr.crossings[:, 2] - p_phi).max() < tol


def test_crossing_points_lie_on_the_energy_surface_to_the_methods_energy_error(model41, energy_start):
    tr = integrate(model41, SI, energy_start, 500.0, dt=0.05, probe=Probe("energy", bins=50, section=True))
    along = np.nanmax(np.abs(tr.envelope))
    assert len(tr.crossings) > 300
    assert np.abs(tr.crossings[:, 3]).max() <= 1.5 * along  # partial steps err like full ones


@pytest.mark.parametrize("method, kw", [(SI, {"dt": 0.05}), (RK78, {"rtol": 1e-12, "atol": 1e-12})], ids=["si", "rk78"])
def test_the_section_of_a_mirrored_start_is_the_mirror_image(model41, method, kw):
    x0 = model41.on_h2_surface(5.0, 0.0, 1.2, 0.4)
    T = np.array([1, -1, 1, -1])
    a = integrate(model41, method, x0, 300.0, probe=SECTION, **kw).crossings
    b = integrate(model41, method, x0 * T, 300.0, probe=SECTION, **kw).crossings
    assert a.shape == b.shape
    np.testing.assert_allclose(b[:, [0, 3]], a[:, [0, 3]], rtol=0, atol=1e-13)
    np.testing.assert_allclose(b[:, [1, 2]], -a[:, [1, 2]], rtol=0, atol=1e-13)


@pytest.mark.parametrize("method, kw", [(SI, {"dt": 1.0}), (RK78, {"rtol": 1e-13, "atol": 1e-13, "h0": 1.0})],
                         ids=["si", "rk78"])  # fmt: skip
def test_a_double_crossing_within_one_step_is_found(decoupled, method, kw):
    # Z = -0.1 cos 4t + 0.3 sin 4t rises through 0 at t = atan2(0.1, 0.3)/4 = 0.080 and falls
    # back at 0.866: with dt = 1 both ends of the step have Z < 0 and no sign change
    x0 = np.array([-0.1, 0.0, 0.3, 0.0])
    tr = integrate(decoupled, method, x0, 1.0, probe=SECTION, **kw)
    if method is SI:
        assert tr.steps == 1
    assert len(tr.crossings) == 1
    assert tr.crossings[0, 0] == pytest.approx(np.arctan2(0.1, 0.3) / 4, abs=1e-10)


@pytest.mark.parametrize("method, kw", [(SI, {"dt": 0.05}), (RK78, {"rtol": 1e-12, "atol": 1e-12})], ids=["si", "rk78"])
def test_an_ensemble_is_its_orbits_run_one_by_one(model41, method, kw):
    X0 = np.array([model41.on_h2_surface(5.0, 0.0, p, 0.0) for p in np.linspace(0.3, 2.8, 5)])
    ensemble = integrate_ensemble(model41, method, X0, 200.0, probe=SECTION, **kw)
    # the same flows in the same order; the compiler may fuse multiply-adds differently in the
    # vectorised block path, so they agree to round-off (measured <= 1.3e-13 over 4000 steps)
    for x0, tr in zip(X0, ensemble):
        one = integrate(model41, method, x0, 200.0, probe=SECTION, **kw)
        assert one.crossings.shape == tr.crossings.shape
        np.testing.assert_allclose(one.crossings, tr.crossings, rtol=0, atol=1e-12)
        np.testing.assert_allclose(one.state, tr.state, rtol=0, atol=1e-12)


def test_section_recipe_records_every_crossing_as_points(tmp_path):
    import json

    from rerun.chunk import RrdReader

    r = eplab("run", "section-4-1", "--t-end", "300", "--methods", "si,rk78", "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["methods"]["si"]["orbits"] == 20 and summary["methods"]["si"]["crossings"] > 20 * 180
    counts = {}
    for ch in RrdReader(summary["recording"]).stream().to_chunks():
        if ch.entity_path.endswith("/section"):
            batch = ch.to_record_batch()
            counts[ch.entity_path] = len(batch.column(batch.schema.names.index("Points2D:positions")).to_pylist()[0])
    assert counts == {f"/poincare_section/{m}/section": summary["methods"][m]["crossings"] for m in ("si", "rk78")}


@pytest.mark.parametrize(
    "setting, message",
    [("points=[[4.0, 0.0]]", "start point 0: start point (z=0.0, phi=4.0, p_phi=0.0) is off the energy surface"),
     ("points=[[1.0, 0.0, 2.0]]", "[x, y] pairs"),
     ("surface=H3", "must be 'H2' or 'H'"),
     ("start=grid", "must be 'ray' or 'points'")],
)  # fmt: skip
def test_bad_start_points_name_the_point(setting, message, tmp_path):
    r = eplab("run", "section-4-1", "--set", setting, "--out", str(tmp_path))
    assert r.returncode == 2 and message in r.stderr, r.stderr


def test_start_points_on_the_true_energy_surface(model41):
    x = model41.in_section(5.0, 1.2, 0.3, surface="H")
    assert x[0] == 0.0 and x[2] > 0 and model41.energy(x)[0] == pytest.approx(5.0, rel=1e-14)
    assert model41.h2(x) != pytest.approx(5.0, rel=1e-6)  # a different surface from the paper's


def test_an_orbit_that_escapes_stops_alone_in_its_block():
    # at eps = 0.9 the truncated potential lets the outermost orbit run off to infinity
    model = Model(Resonance.parse("4:1"), 0.9, 5)
    X0 = np.array([model.in_section(5.0, phi, 0.0) for phi in (0.3, 1.0, 2.0, 3.0)])
    ensemble = integrate_ensemble(model, SI, X0, 200.0, dt=0.05, probe=SECTION)
    assert [tr.status for tr in ensemble] == ["complete"] * 3 + ["nonfinite"]
    for x0, tr in zip(X0, ensemble):
        one = integrate(model, SI, x0, 200.0, dt=0.05, probe=SECTION)
        # the states are round-off apart, as above, which this chaotic eps amplifies to 1e-8:
        # what must agree is who stops, and when
        assert (one.status, one.t, one.failed_at) == (tr.status, tr.t, tr.failed_at)


def test_long_energy_series_become_min_max_envelopes():
    from eplab.studies.poincare_section import SERIES_POINTS, energy_series

    t = np.linspace(0.1, 1000.0, 3 * SERIES_POINTS)
    c = np.c_[t, np.zeros_like(t), np.zeros_like(t), np.sin(t)]
    lo, hi = energy_series("si", 3, c, 1000.0)
    assert lo.quantity == "energy/orbit_3/min" and hi.orbit == 3 and len(lo.t) == SERIES_POINTS // 2
    assert lo.values.min() == c[:, 3].min() and hi.values.max() == c[:, 3].max()
    assert np.all(lo.values <= hi.values)
    (short,) = energy_series("si", 0, c[:100], 1000.0)
    np.testing.assert_array_equal(short.values, c[:100, 3])


def test_the_mid_line_straightens_the_invariant_curves():
    """Curves r = r0 + H0(theta) + h_k with one bend H0 for all: the fit recovers every level
    to round-off and leaves out an island's orbit, which visits a third of the angles."""
    from eplab.analysis.mid_line import harmonics, mid_line

    rng = np.random.default_rng(3)
    shape = np.zeros(12)
    shape[[2, 6]] = 0.068, 0.0011  # cos 2 theta and cos 4 theta, as in 3:1's bend
    xy, orbit = [], []
    for k, (h, span) in enumerate([(-0.02, np.pi), (-0.01, np.pi), (0.003, np.pi / 3), (0.01, np.pi), (0.02, np.pi)]):
        theta = rng.uniform(-span, span, 2000)
        r = 1.7 + harmonics(theta) @ shape + h + (0.001 * np.cos(3 * theta) if span < np.pi else 0.0)
        xy.append(np.column_stack([r * np.cos(theta), r * np.sin(theta)]))
        orbit.append(np.full(2000, k))
    xy, orbit = np.concatenate(xy), np.concatenate(orbit)
    line = mid_line(xy, orbit)
    assert line.orbits == (0, 1, 3, 4)
    for k, h in [(0, -0.02), (1, -0.01), (3, 0.01), (4, 0.02)]:
        np.testing.assert_allclose(line.level(xy[orbit == k]), h, atol=1e-12)
    one = (orbit == 0) | (orbit == 2)
    with pytest.raises(EplabError, match="1 regular orbit"):
        mid_line(xy[one], orbit[one])


def test_sis_section_unrolls_to_straight_lines_and_rk4s_smears():
    """3:1 at eps = 0.05: each regular orbit of SI is a level h to 1e-3 of its 0.14 swing in r
    (measured 1.5e-4, the fit's residual); RK4's energy drift smears its orbits across levels
    (measured 180 times SI's spread; bound 30)."""
    import eplab

    r = eplab.run("section-3-1", t_end=4e4, methods=["si", "rk4"])
    u = r.computed.report["unrolled"]
    points = {p.method: p for p in r.computed.points if p.quantity == "section"}
    sets = {p.method: p for p in r.computed.points if p.quantity == "unrolled"}
    for k in u["regular"]:
        swing = np.ptp(np.hypot(*points["si"].xy[points["si"].orbit == k].T))
        assert swing > 0.13
        si = np.ptp(sets["si"].xy[sets["si"].orbit == k, 1]) * u["half"]
        assert si < 1e-3 * swing
        assert np.ptp(sets["rk4"].xy[sets["rk4"].orbit == k, 1]) * u["half"] > 30 * si
