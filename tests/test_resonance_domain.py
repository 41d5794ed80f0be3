"""The automatic d_eps measurement on the 4:1 chain: periodic points, shooting, separatrices, the
independent pendulum estimate, the local exponent, and the deps-fit study end to end."""

import json
import signal
import time

import helpers
import numpy as np
import pytest
from rerun.chunk import RrdReader

from eplab.analysis import resonance_domain as domains
from eplab.analysis.periodic_orbits import find_chain, jacobian, locate_resonance, pendulum_width
from eplab.analysis.resonance_domain import FLAGGED_JOIN, SEED_DISTANCE, island_length, resonance_domain
from eplab.analysis.section_map import SectionMap
from eplab.errors import EplabError
from eplab.methods import get_method
from eplab.pendulum import Model, Resonance
from eplab.studies import deps_fit
from eplab.studies.deps_fit import Task, compile_tasks, fit_line, islands, measure

R41 = Resonance.parse("4:1")


def domain(eps, dt=0.05, resonance=R41):
    P = SectionMap(Model(resonance, eps, resonance.degree), get_method("si"), dt, 5.0)
    return P, resonance_domain(P, resonance)


def chain_at(resonance: str, eps: float, degree: int, method: str = "si", full: bool = False):
    """The twist and the chain of a resonance at eps, at dt = 0.025 and E0 = 5 (no separatrices)."""
    P = SectionMap(Model(Resonance.parse(resonance), eps, degree, full=full), get_method(method), 0.025, 5.0)
    r_max = float(np.sqrt(2 * P.energy / P.model.frequencies[1]))
    twist = locate_resonance(P, P.model.resonance, r_max, 1000, exclude=0.1 * r_max)
    return twist, find_chain(P, P.model.resonance, twist, r_max)


def coupling_row(twist, chain, **more) -> dict:
    """What deps_fit.couplings reads of a measured point."""
    return {"libration": chain.libration, "twist_slope": twist.slope,
            "periodic_points": [{"kind": p.kind, "xy": p.xy.tolist()} for p in chain.elliptic + chain.hyperbolic], **more}  # fmt: skip


@pytest.fixture(scope="module")
def d05():
    return domain(0.05)


def test_the_4_1_chain_has_four_elliptic_and_four_hyperbolic_points_of_p4(d05):
    P, d = d05
    chain = d.chain
    assert (len(chain.elliptic), len(chain.hyperbolic), chain.resonance.period) == (4, 4, 4)
    for p in chain.elliptic:
        assert abs(p.trace) < 2 and np.allclose(np.abs(p.eigenvalues), 1.0, atol=1e-5)
    for p in chain.hyperbolic:
        assert p.trace > 2 and np.all(np.isreal(p.eigenvalues))
    for p in chain.elliptic + chain.hyperbolic:
        # P is area-preserving: det DM = 1 to the finite-difference accuracy
        assert abs(np.prod(p.eigenvalues).real - 1.0) < 1e-5
        # and each is a fixed point of M = P^(k q), on the chain's radius: to round-off where it
        # was polished, to the partial-step error of its return where it is an image (2e-7)
        assert np.hypot(*(P(p.xy, chain.returns)[0] - p.xy)) < (1e-8 if p.polished else 1e-6)
        assert abs(np.hypot(*p.xy) - chain.twist.radius) < d.d_eps
    # DM at a point is conjugated from its orbit's polished point; M's own differences agree
    for p in chain.elliptic + chain.hyperbolic:
        J = jacobian(P, p.xy, chain.returns, 1e-6)[0]
        assert abs(np.trace(J) - p.trace) < 1e-3 * abs(p.trace - 2.0), (np.trace(J), p.trace)
    # one point of each orbit, and the first island's two saddles, were polished
    assert sum(p.polished for p in chain.elliptic + chain.hyperbolic) in (3, 4)
    # elliptic and hyperbolic points alternate around the chain
    kinds = [p.kind for p in sorted(chain.elliptic + chain.hyperbolic, key=lambda p: p.angle)]
    assert all(a != b for a, b in zip(kinds, kinds[1:] + kinds[:1]))


@pytest.mark.slow
def test_a_wide_chain_far_from_a_circle_is_found():
    """4:3 at eps = e^-0.5: the chain's points lie at r = 0.75 to 1.33 about the twist's radius
    0.85 on the ray, and all of them are found."""
    _, d = domain(0.6065307, dt=0.025, resonance=Resonance.parse("4:3"))
    radii = [np.hypot(*p.xy) for p in d.chain.elliptic + d.chain.hyperbolic]
    assert (len(d.chain.elliptic), len(d.chain.hyperbolic)) == (4, 4)
    assert np.ptp(radii) > 0.4 and abs(d.chain.twist.radius - 0.85) < 0.01
    assert abs(d.d_check / d.d_eps - 1.0) < 0.05  # the pendulum width: -3.7%


@pytest.mark.parametrize("name, pendulum", [("2:3", 0.02), ("1:3", 0.02)])
def test_a_chain_of_two_islands_is_traced_around_its_own_island(name, pendulum):
    """2:3 and 1:3 at e^-2.5 (N = 5 and 8): two islands, so the saddles lie half a turn apart
    and the shorter way from one to the other is no guide. Each branch goes round the island
    of its elliptic point: the outer one passes outside it, the inner one inside, and
    d_eps agrees with the pendulum width (measured -1.0% and -0.4%). Taking the shorter way
    had traced them swapped (a negative width)."""
    _, d = domain(0.0820850, dt=0.025, resonance=Resonance.parse(name))
    e = d.centre
    for s, sign in zip(d.separatrices[:2], (1, -1)):
        r, theta = np.hypot(*s.points.T), np.arctan2(s.points[:, 1], s.points[:, 0])
        near = np.abs(np.angle(np.exp(1j * (theta - e.angle)))) < 0.05
        assert near.any() and np.all(sign * (r[near] - np.hypot(*e.xy)) > 0), s.side
    assert abs(d.d_check / d.d_eps - 1) < pendulum, (d.d_check, d.d_eps)


def test_separatrices_that_bound_no_island_are_a_failure_not_a_width(monkeypatch):
    """Branches started from the wrong saddles (here: the pair swapped) run the wrong way round,
    the outer one inside the inner: one line saying so, not a negative d_eps."""
    import eplab.analysis.resonance_domain as rd

    swapped = rd.island_saddles
    monkeypatch.setattr(rd, "island_saddles", lambda e, h: swapped(e, h)[::-1])
    with pytest.raises(EplabError, match="bound no island"):
        domain(0.05)


def test_the_chains_orbits_start_on_a_fixed_set_and_return_to_it(d05):
    """Each symmetric orbit starts on Fix(R1) or Fix(R2) on H = E0 and is back on the same set
    half a period later, to the shooting's tolerance; R1 and R2 find the same two orbits of 4:1
    (even m), 4e-7 apart (the returns are located on partial steps)."""
    from eplab.analysis.symmetric_orbits import FAMILIES, TOLERANCE, sampled, symmetric_orbits

    P, d = d05
    orbits = [o for o in symmetric_orbits(P, R41) if abs(np.hypot(*o.points[0]) - d.chain.twist.radius) < d.d_eps]
    assert sorted(o.family for o in orbits) == ["R1", "R1", "R2", "R2"]
    for o in orbits:
        slots, other = FAMILIES[o.family]
        assert np.all(np.delete(o.start, list(slots)) == 0.0)
        assert abs(P.model.energy(o.start[None])[0] - P.energy) < 1e-12
        back = sampled(P, o.start[None], np.array([o.half_period]))[0, 0]
        assert abs(back[2]) < 1e3 * TOLERANCE and abs(back[other]) < 1e3 * TOLERANCE
    r1 = [o.points for o in orbits if o.family == "R1"]
    for o in (o for o in orbits if o.family == "R2"):
        gap = min(np.min(np.hypot(*(p[:, None] - o.points[None]).transpose(2, 0, 1))) for p in r1)
        assert gap < 1e-3 * d.d_eps, gap  # the same orbit: measured 2e-6 of a width apart


def test_the_separatrices_run_from_saddle_to_saddle(d05):
    _, d = d05
    assert len(d.separatrices) == 2 * 4  # outer and inner of every island
    for s in d.separatrices:
        assert s.join <= FLAGGED_JOIN
    # the traced half starts at a seed SEED_DISTANCE island lengths from its saddle, and the
    # reversor puts the end of the reflected half as near the next saddle (measured 0.98-1.01 of it)
    saddles = np.array([h.xy for h in d.chain.hyperbolic])
    for s in d.separatrices[:2]:
        near = [np.min(np.hypot(*(saddles - end).T)) / island_length(d.chain) for end in (s.points[0], s.points[-1])]
        assert all(0.9 * SEED_DISTANCE < x < 1.1 * SEED_DISTANCE for x in near), near
        assert np.hypot(*(s.points[0] - s.points[-1])) > 0.5 * island_length(d.chain)  # two saddles, not one
    assert d.flags == []


def test_the_second_half_of_a_branch_traced_on_lies_on_the_reflection_of_the_first(d05):
    """The reversor K fixes the island's elliptic point and swaps its saddles; traced on to 0.85
    of the way to the next saddle, the branch's second half runs along K of its first half:
    the reflection is the branch, not a guess at it."""
    import eplab.analysis.resonance_domain as rd

    P, d = d05
    centre, family, shift = rd.island_reversor(P, d.chain)
    assert centre is d.centre
    before, after = rd.island_saddles(centre, d.chain.hyperbolic)
    a, b = (before, after) if d.chain.twist.slope > 0 else (after, before)
    # K swaps the island's saddles, to the partial-step error of its return (R1's and R2's orbits
    # lie 4e-7 apart at dt = 0.025, so 3e-5 widths at dt = 0.05; measured 4e-6)
    for x, y in ((a, b), (b, a)):
        assert np.hypot(*(rd.reflect(P, family, x.xy[None], shift)[0] - y.xy)) < 1e-4 * d.d_eps
    for (start, target), side, joined in zip(((a, b), (b, a)), ("outer", "inner"), d.separatrices[:2]):
        # in place of K: a point at 0.85 of the way, which a branch stays ahead of until it passes it
        rest = rd.wrap(target.angle - centre.angle)
        mark = np.hypot(*target.xy) * np.array([np.cos(centre.angle + 0.85 * rest), np.sin(centre.angle + 0.85 * rest)])
        towards = lambda xy, mark=mark: np.broadcast_to(mark, xy.shape)
        (traced,) = rd.trace_branches(P, d.chain, centre, [(start, target)], [side], d.d_check, towards)
        # the traced points well past the middle, where the joined branch is K of its first half
        share = rd.wrap(rd.polar(traced)[1] - centre.angle) / rest
        ahead = traced[(share > 0.3) & (np.hypot(*(traced - target.xy).T) > 0.1 * island_length(d.chain))]
        assert len(ahead) > 100
        off = [distance_to_polyline(x, joined.points) for x in ahead[:: max(1, len(ahead) // 1000)]]
        assert max(off) < 1e-4 * d.d_eps, max(off) / d.d_eps  # measured 8.5e-7 and 5.9e-7


def test_d_eps_does_not_depend_on_how_far_out_its_seeds_start(monkeypatch):
    """Seeds on the unstable manifold to second order (the bend from M's second difference) are
    off it by O(s^3), which moves d_eps by O(s^4). 3:1 at e^-2.5: seeds at 0.02 island lengths and
    at a tenth of it gave d_eps 7.4e-6 apart; on the tangent line (no bend) 4.4e-3."""
    r = Resonance.parse("3:1")
    P = SectionMap(Model(r, 0.0820850, r.degree), get_method("si"), 0.05, 5.0)
    far = resonance_domain(P, r).d_eps
    monkeypatch.setattr(domains, "SEED_DISTANCE", SEED_DISTANCE / 10)
    near = resonance_domain(P, r).d_eps
    assert abs(far / near - 1) < 3e-5, far / near - 1


def distance_to_polyline(x: np.ndarray, curve: np.ndarray) -> float:
    a, b = curve[:-1], curve[1:]
    u = np.clip(np.einsum("ij,ij->i", x - a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0.0, 1.0)
    return float(np.min(np.hypot(*(a + u[:, None] * (b - a) - x).T)))


def test_d_eps_agrees_with_the_pendulum_estimate_and_converges_in_dt(d05):
    _, d = d05
    assert abs(d.d_check / d.d_eps - 1) < 0.02  # measured: 0.15%
    # the islands of one chain differ by O(eps): 4:1 has two pairs
    assert max(d.widths) == d.d_eps and min(d.widths) > 0.95 * d.d_eps
    _, half = domain(0.05, dt=0.025)
    assert abs(half.d_eps / d.d_eps - 1) < 1e-3  # 4th order in dt: measured 3e-5


def test_the_local_exponent_is_close_to_one_half_at_small_eps(d05):
    _, d = d05
    _, small = domain(0.03)
    slope = np.log(d.d_eps / small.d_eps) / np.log(0.05 / 0.03)
    assert abs(slope - 0.5) < 0.03, slope
    # the pendulum model gives the same exponent from different data
    check = np.log(d.d_check / small.d_check) / np.log(0.05 / 0.03)
    assert abs(check - slope) < 0.01


@pytest.fixture(scope="module")
def every_other_image(d05):
    """d05 measured again keeping every other P^q image of its trace (k = 42), with its progress."""
    P, d = d05
    said = []
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(domains, "KEPT_IMAGES", d.chain.k // 2)
        return resonance_domain(P, R41, progress=said.append), said


def test_a_trace_that_keeps_every_other_image_gives_the_same_d_eps(d05, every_other_image):
    """The cap on kept images (2e5 an M at 6:1, e^-3.5) leaves d_eps where it was: the widths
    interpolate between kept images, and halving them here moves d_eps by 1.2e-6 of itself
    (measured; 2.4e-7 with the seeds at 1e-3 island lengths), a 25th of d_eps's change from dt to
    dt/2 here (3e-5); a capped M still keeps 16384, twenty times all of 4:3's at e^-2.5 (k = 810)."""
    _, d = d05
    halved, _ = every_other_image
    assert halved.chain.k == d.chain.k and abs(halved.d_eps / d.d_eps - 1) < 5e-6
    assert all(len(h.points) < 0.6 * len(s.points) for h, s in zip(halved.separatrices[:2], d.separatrices[:2]))


def test_a_measurement_says_its_progress_as_the_separatrices_grow(every_other_image):
    """Found the chain, then after each M the slowest branch's way round in ln of its angle from
    the saddle (the time a separatrix takes grows like that log), to the trace's end."""
    _, said = every_other_image
    assert said[0] == domains.CHAIN_DONE and said[-1] == domains.TRACE_DONE
    assert np.all(np.diff(said) >= 0) and len(set(said)) > 10
    # about evenly in M: no step of the trace more than a tenth of it (4:1: 66 steps, at most 0.011)
    assert np.max(np.diff(said)) < 0.1 * (domains.TRACE_DONE - domains.CHAIN_DONE)


def test_pendulum_width_scales_like_the_libration_over_the_twist():
    assert pendulum_width(R41, 0.01, 0.2) == pytest.approx(2 * pendulum_width(R41, 0.005, 0.2))
    assert pendulum_width(R41, 0.01, -0.2) == pendulum_width(R41, 0.01, 0.2)


def test_fit_line_recovers_known_coefficients_and_their_errors(rng):
    x = np.linspace(-3, -1, 8)
    y = 0.3 + 1.5 * x - 2.0 * np.exp(2 * x) + rng.normal(0, 1e-3, x.size)
    coef, err = fit_line(x, y, np.exp(2 * x))
    assert np.all(np.abs(coef - [0.3, 1.5, -2.0]) < 5 * err) and np.all(err < 0.05)
    _, none = fit_line(x[:2], y[:2])
    assert np.isnan(none).all()  # no degree of freedom: no error bar


def test_the_section_maps_returns_continue_and_are_each_orbits_alone():
    """A composition's ensemble goes in blocks (SIMD loops over each flow), a single orbit on its
    own; both give the same returns, to the round-off that contracting multiply-adds in vector
    and scalar code may move (6:1 at degree 7 moved by 2e-16 over 600 returns). A later call
    continues the same orbits, so 60 + 60 returns are the 120 of one call, bit for bit."""
    P = SectionMap(Model(R41, 0.05, 5), get_method("si"), 0.05, 5.0)
    xy = np.column_stack([np.linspace(0.3, 1.8, 7), np.zeros(7)])
    X = P.lift(xy)
    (first, ok1), (second, ok2) = P.advance(X, 60, stride=3), P.advance(X, 60, stride=3)
    assert ok1.all() and ok2.all() and first.shape == (7, 20, 2) and np.isfinite(second).all()
    Y = P.lift(xy)
    points, ok = P.advance(Y, 120, stride=3)
    assert ok.all()
    np.testing.assert_array_equal(points, np.concatenate([first, second], axis=1))
    np.testing.assert_array_equal(X, Y)
    for i in (0, 6):
        alone, _ = P.advance(P.lift(xy[i : i + 1]), 120, stride=3)
        np.testing.assert_allclose(alone[0], points[i], rtol=0, atol=1e-12)


def test_the_section_map_refuses_adaptive_methods():
    with pytest.raises(EplabError, match="fixed-step"):
        SectionMap(Model(R41, 0.05, 5), get_method("rk78"), 0.05, 5.0)


def eplab(*args, **kw):
    return helpers.eplab(*args, **kw)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--set", "resonances=4:2"], "coprime"),
        (["--set", "eps=[0.05, 1.5]"], "eps = 1.5"),
        (["--methods", "rk78"], "fixed-step"),
        (["--set", "fit_points=1"], "fit_points"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    p = eplab("run", "deps-fit", *args, "--out", str(tmp_path))
    assert p.returncode == 2 and message in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.glob("*.rrd"))


@pytest.fixture(scope="module")
def short_fit(tmp_path_factory):
    out = tmp_path_factory.mktemp("fit")
    args = ["run", "deps-fit", "--set", "resonances=4:1", "--set", "eps=[0.03, 0.04, 0.05]", "--set", "fit_points=3",
            "--dt", "0.05", "--set", f"cache={out / 'cache'}",
            "--out", str(out), "--json"]  # fmt: skip
    p = eplab(*args)
    assert p.returncode == 0, p.stderr
    again = eplab(*args)  # from the cache: same numbers, no task measured again
    return json.loads(p.stdout), json.loads(again.stdout)


def test_deps_fit_json_has_the_table_and_the_points(short_fit):
    summary, again = short_fit
    r = summary["resonances"]["4:1"]
    assert r["analytic"] == 0.5 and r["paper"] == pytest.approx(0.5091568)
    assert [p["eps"] for p in r["points"]] == [0.03, 0.04, 0.05]
    assert r["window"] == pytest.approx(list(np.log([0.03, 0.05])))
    assert abs(r["exponent"] - 0.5) < 0.05 and abs(r["power_law"]["exponent"] - 0.5) < 0.02
    for p in r["points"]:
        assert abs(p["d_eps_check"] / p["d_eps"] - 1) < 0.02 and abs(p["d_eps_half_dt"] / p["d_eps"] - 1) < 0.01
        kinds = [q["kind"] for q in p["periodic_points"]]
        assert kinds.count("elliptic") == 4 and kinds.count("hyperbolic") == 4
    assert again["cached"] == 6 and again["resonances"] == summary["resonances"]  # 3 points at dt and dt/2
    # at eps <= 0.05 no chaotic layer shows on the line through a saddle at t = 1e4
    assert summary["layer"]["t"] == 1e4 and all(p["layer"]["fraction"] == 0 for p in r["points"])


def test_deps_fit_recording_draws_the_fit_and_the_measured_islands(short_fit):
    summary, _ = short_fit
    store = RrdReader(summary["recording"]).store().stream().collect()
    entity = "/deps_fit/figure"  # Fig. 6 as eplab.figures draws it from the summary (test_figures checks it)
    png = store.reader(index=None, contents=entity).to_arrow_table()[f"{entity}:EncodedImage:blob"][0].as_py()[0]
    assert bytes(png[:8]) == b"\x89PNG\r\n\x1a\n"
    view = "/deps_fit/si/4_1/eps_0.05"
    for kind in ("elliptic", "hyperbolic"):
        tb = store.reader(index=None, contents=f"{view}/{kind}").to_arrow_table()
        pts = np.array(tb[f"{view}/{kind}:Points2D:positions"][0].as_py())
        assert pts.shape == (4, 2) and np.all(np.abs(pts[:, 1]) < 0.6)  # on the islands' mid-lines
    strips = store.reader(index=None, contents=f"{view}/separatrices").to_arrow_table()
    assert len(strips[f"{view}/separatrices:LineStrips2D:strips"][0].as_py()) >= 8
    line = store.reader(index=None, contents=f"{view}/layer_regular").to_arrow_table()
    assert len(line[f"{view}/layer_regular:Points2D:positions"][0].as_py()) == 128  # the layer's line, all regular


def test_islands_unroll_to_eyes_of_height_one(d05):
    _, d = d05
    seps = [{"points": s.points} for s in d.separatrices]
    chain = islands(seps)
    assert len(chain) == 4
    heights = [np.ptp(np.concatenate([chain[i].height(seps[2 * i + j]["points"], d.d_eps) for j in (0, 1)]))
               for i in range(4)]  # fmt: skip
    np.testing.assert_allclose(heights, np.array(d.widths) / d.d_eps, rtol=0.05)


@pytest.mark.slow
def test_a_deps_fit_recording_replays_identically(short_fit):
    summary, _ = short_fit
    p = eplab("replay", summary["recording"])
    assert p.returncode == 0 and "replay: identical" in p.stdout, p.stdout + p.stderr


@pytest.mark.slow
def test_an_interrupted_fit_keeps_its_finished_tasks_and_resumes(tmp_path):
    cache = tmp_path / "cache"
    # 4:1 at 0.05 takes seconds, 3:1 at 0.05 a minute, and 3:1 goes first (the costliest): with
    # three workers 4:1's two tasks finish beside it; interrupt then
    common = ["--set", "eps=[0.05]", "--set", "fit_points=3", "--set", "layer_t=100", "--set", f"cache={cache}",
              "--out", str(tmp_path), "--json"]  # fmt: skip
    p = helpers.start("run", "deps-fit", "--set", "resonances=4:1,3:1", "--set", "workers=3", *common)
    waiting = {"si 4:1 eps=0.05 dt=0.025: 100%", "si 4:1 eps=0.05 dt=0.0125: 100%"}
    deadline = time.monotonic() + 300
    while waiting and time.monotonic() < deadline:
        line = p.stderr.readline()
        if not line:
            break
        waiting.discard(line.strip())
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "Traceback" not in err, err
    summary = json.loads(out)
    finished = len(list(cache.glob("*.json")))  # 4:1 at dt and dt/2, perhaps a 3:1 task
    assert summary["status"] == "partial" and summary["finished"] == finished and finished in (2, 3)
    assert len(summary["resonances"]["4:1"]["points"]) == 1 and summary["resonances"]["3:1"]["points"] == []
    store = RrdReader(summary["recording"]).store().stream().collect()  # the finished point is recorded
    view = "/deps_fit/si/4_1/eps_0.05/elliptic"
    assert len(store.reader(index=None, contents=view).to_arrow_table()[f"{view}:Points2D:positions"][0].as_py()) == 4
    resumed = eplab("run", "deps-fit", "--set", "resonances=4:1", *common)
    assert json.loads(resumed.stdout)["cached"] == 2


def test_show_prints_the_fit_parameters():
    p = eplab("show", "deps-fit")
    assert p.returncode == 0, p.stderr
    shown = helpers.shown_parameters(p.stdout)
    ln_eps = [-3.0, -2.5, -2.1, -1.7, -1.3, -0.9, -0.5]  # the paper's grid, to its 7 printed digits
    assert [float(e) for e in shown["eps"][0].split(",")] == pytest.approx(np.exp(ln_eps), rel=1e-6)
    assert shown["k_max"][0] == "100000" and "k of M" in shown["k_max"][1]


@pytest.mark.parametrize("full", [False, True], ids=["truncated", "full"])
def test_only_eps_squared_E0_enters_the_dynamics(full):
    """H_eps(s Y) = s^2 H_(eps s)(Y) for either model, and SI's flows commute with the scaling:
    d_eps at (eps, s^2 E0) is s d_eps at (eps s, E0), to rounding (the measurement's every
    length scales with the level's radius). Here s = 2: (0.05, 20) against (0.1, 5)."""
    r = Resonance.parse("4:1")
    d = {}
    for eps, E0 in ((0.05, 20.0), (0.1, 5.0)):
        P = SectionMap(Model(r, eps, 5, full=full), get_method("si"), 0.05, E0)
        d[E0] = resonance_domain(P, r).d_eps
    assert d[20.0] == pytest.approx(2 * d[5.0], rel=1e-6)


@pytest.mark.slow
def test_deps_fit_puts_the_full_model_beside_the_truncated_one(tmp_path):
    args = ["run", "deps-fit", "--set", "resonances=4:1", "--set", "eps=[0.05, 0.082085, 0.1224564]", "--set",
            "fit_points=3", "--set", "model=both", "--dt", "0.05", "--set", "layer_t=100", "--set",
            f"cache={tmp_path / 'cache'}",
            "--out", str(tmp_path)]  # fmt: skip
    p = eplab(*args, "--json")
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert set(summary["resonances"]) == {"4:1 truncated", "4:1 full"}
    t = summary["truncation"]["4:1"]
    assert [q["eps"] for q in t["points"]] == [0.05, 0.082085, 0.1224564]
    for q in t["points"]:
        # the terms the truncation drops are O(eps) below the resonant one: a difference of a few
        # percent at most here, growing with eps
        assert q["full"] == pytest.approx(q["truncated"], rel=0.05) and q["relative"] != 0
    assert t["power"] > 0.5 and abs(t["exponents"]["full"] - 0.5) < 0.05
    table = eplab(*args).stdout  # from the cache
    assert "truncated against full" in table and "|relative| ~ eps^q" in table


@pytest.mark.slow
def test_deps_law_fits_what_it_measures_and_says_why_it_cannot(tmp_path):
    """deps-law's recipe cut to two resonances and three eps: 2:3 (N = 5, two islands) measured
    at each, within 1% at dt/2, and fitted; 4:3 with k_max = 100, measured at e^-1.7 alone (it
    needs k = 434 and 110 at e^-2.5 and e^-2.1): a one-line reason in the table instead of an
    exponent."""
    p = eplab("run", "deps-law", "--set", 'resonances=["2:3", "4:3"]', "--set", "eps=[0.082085, 0.1224564, 0.1826835]",
              "--set", "fit_points=3", "--set", "k_max=100", "--set", "layer_t=100", "--set", "cache=",
              "--out", str(tmp_path), "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    two, four = summary["resonances"]["2:3"], summary["resonances"]["4:3"]
    assert len(two["points"]) == 3 and two["exponent"] is not None and not two["failures"]
    for q in two["points"]:  # the pendulum width: -1.0% and -1.4%, then +17.5% where the chain is wide
        assert abs(q["d_eps_half_dt"] / q["d_eps"] - 1) < 0.01
        assert abs(q["d_eps_check"] / q["d_eps"] - 1) < (0.02 if q["eps"] < 0.15 else 0.2)
    assert four["exponent"] is None and [q["eps"] for q in four["points"]] == [0.1826835]
    assert four["reason"].startswith(f"measured at 1 of 3 eps, 3 needed; at eps = {0.082085:.4g}:")
    assert all("> k_max = 100 " in f["error"] for f in four["failures"])
    table = deps_fit.table(summary)
    assert f"4:3: not fitted: {four['reason']}" in table and f"{two['exponent'] - 0.5:+.4f}" in table


@pytest.mark.slow
def test_k_is_chosen_again_where_polishing_moves_the_libration():
    """2:7 at e^-2.5: the shooting's points lie 0.24 widths off M's fixed points, where tr DM
    foretold k = 166; at the polished points M turns the elliptic points by k omega_0 close to
    0.1 only with k chosen again (825)."""
    _, chain = chain_at("2:7", 0.082085, 9)
    assert 0.05 < chain.k * chain.libration < 0.2, (chain.k, chain.libration)


def test_2_5_falls_one_power_of_eps_faster_than_the_law():
    """2:5 (N = 7, resonant monomial Z^5 Phi^2): between e^-2.5 and e^-2.1 d_eps grows like
    eps^2.51, not like eps^((N - 4)/2) = eps^1.5, with the pendulum width within 1.2% at both.
    deps-law measures the same for every Phi^2 resonance whose instability interval of the swing
    about the normal mode is closed (eplab.analysis.normal_mode)."""
    d = {eps: domain(eps, dt=0.025, resonance=Resonance.parse("2:5"))[1] for eps in (0.082085, 0.1224564)}
    slope = np.log(d[0.1224564].d_eps / d[0.082085].d_eps) / 0.4
    assert abs(slope - 2.5) < 0.05, slope
    assert all(abs(x.d_check / x.d_eps - 1) < 0.02 for x in d.values())


@pytest.mark.slow
def test_2_5s_coupling_on_the_full_model_is_of_the_laws_order():
    """On the untruncated H, 2:5's coupling A = omega_0^2 / (n^2 nu) grows like eps^(N - 2) = eps^5,
    the law's order, where the model truncated at N = 7 has eps^N = eps^7 (measured between e^-2.1
    and e^-1.7 with bm6, whose libration holds on the full model's thin chain: 5.11 and 7.03)."""
    slopes = {}
    for full in (True, False):
        rows = [coupling_row(*chain_at("2:5", eps, 7, "bm6", full)) for eps in (0.1224564, 0.1826835)]
        A = deps_fit.couplings(Resonance.parse("2:5"), rows)
        slopes[full] = float(np.log(A[1] / A[0]) / 0.4)
    assert abs(slopes[True] - 5) < 0.5 and abs(slopes[False] - 7) < 0.5, slopes


def test_2_3s_coupling_changes_sign_between_e_minus_3_5_and_e_minus_2_5():
    """2:3's third instability interval is open (eplab.analysis.normal_mode): a weak coupling of the
    law's order eps^(N - 2) beside the stronger eps^N one of the closed intervals. They cancel
    between e^-3 and e^-2.5: the chain's elliptic points at e^-3.5 stand where its saddles stood
    at e^-2.5, and the other way round (measured 0.036 and 0.032 rad apart, where a half-island is
    pi / 2)."""
    chains = {eps: chain_at("2:3", eps, 5)[1] for eps in (0.082085, 0.0301974)}
    wide, deep = chains[0.082085], chains[0.0301974]
    for e in deep.elliptic:
        assert min(abs(np.angle(np.exp(1j * (e.angle - h.angle)))) for h in wide.hyperbolic) < 0.1
    for e in wide.elliptic:
        assert min(abs(np.angle(np.exp(1j * (e.angle - h.angle)))) for h in deep.hyperbolic) < 0.1


def test_2_3s_coupling_vanishes_near_e_minus_2_77():
    """The two couplings of 2:3 cancel where A / eps^(N - 2) = alpha + beta eps^2 has its root: the
    chain's signed coupling A = omega_0^2 / (n^2 nu), read at five eps around it, changes sign
    between e^-2.8 and e^-2.7, and A / eps^3 lies on one line in eps^2 across the change (measured
    at ln eps = -3.5 .. -2.6: within 1% of it), so the root is the crossover's location."""
    rows = [coupling_row(*chain_at("2:3", float(np.exp(log_eps)), 5), task={"eps": float(np.exp(log_eps))})
            for log_eps in (-3.0, -2.9, -2.8, -2.7, -2.6)]
    A = deps_fit.couplings(Resonance.parse("2:3"), rows)
    assert [np.sign(a) for a in A] == [1, 1, 1, -1, -1], A
    eps = np.array([r["task"]["eps"] for r in rows])
    c = deps_fit.crossover(Resonance.parse("2:3"), eps, A)
    assert c["between"] == [eps[2], eps[3]] and c["window"] == list(eps[1:5])
    assert -2.8 < c["ln_eps"] < -2.7, c
    line = c["alpha"] + c["beta"] * eps**2
    assert np.allclose(np.array(A) / eps**3, line, rtol=0.03, atol=0.01 * abs(c["alpha"])), (np.array(A) / eps**3, line)


def test_a_coupling_that_keeps_its_sign_has_no_crossover():
    rows = [{"task": {"eps": e}, "libration": 0.1 * e**2, "twist_slope": 0.3,
             "periodic_points": [{"kind": "elliptic", "xy": [1.0, 0.0]}, {"kind": "hyperbolic", "xy": [0.0, 1.0]}]}
            for e in (0.05, 0.08, 0.12)]  # fmt: skip
    A = deps_fit.couplings(Resonance.parse("4:1"), rows)
    assert all(a > 0 for a in A) and deps_fit.crossover(Resonance.parse("4:1"), np.array([0.05, 0.08, 0.12]), A) is None
    # the same chains with the elliptic and hyperbolic points traded from the second eps on
    for r in rows[1:]:
        r["periodic_points"] = [{"kind": "elliptic", "xy": [0.0, 1.0]}, {"kind": "hyperbolic", "xy": [1.0, 0.0]}]
    A = deps_fit.couplings(Resonance.parse("4:1"), rows)
    assert [np.sign(a) for a in A] == [1, -1, -1]
    assert A[0] == pytest.approx(0.1**2 * 0.05**4 / (4**2 * 2 * np.pi * 4 * 0.3))  # n = q = 4


def test_a_deps_fit_task_calls_only_what_compile_tasks_made_ready():
    """compile_tasks compiles, or loads, every driver a task calls before the workers start,
    so the workers only load them (each used to compile the symmetric orbits' sampled
    ensemble and MEGNO's tangents itself: 20 s each per model on the AMD EPYC). In one
    process: the task loads no library that compile_tasks had not."""
    task = Task("4:1", 0.05, "truncated", 5, 5.0, 0.05, "si", 10000, 100.0, 4.0)
    compile_tasks([task])
    before = helpers.libraries()
    measured = measure(task)
    assert measured["error"] is None and "layer" in measured
    assert helpers.libraries() == before


@pytest.mark.slow
def test_3_1s_seed_error_lies_below_its_step_error_at_e_minus_3_5(monkeypatch):
    """3:1 at e^-3.5, deps-fit-deep's smallest eps for it: seeds at SEED_DISTANCE and at a quarter
    of it give d_eps closer together than the step's change from dt = 0.025 to dt/2 does (measured:
    4.3e-7 against 6.9e-6 with a fifth of it at 0.002; seeds at 0.02 island lengths were 2.6e-5 off)."""
    r = Resonance.parse("3:1")
    model = Model(r, 0.0301974, r.degree)
    at = lambda dt: resonance_domain(SectionMap(model, get_method("si"), dt, 5.0), r, k_max=300000).d_eps
    d, half = at(0.025), at(0.0125)
    monkeypatch.setattr(domains, "SEED_DISTANCE", SEED_DISTANCE / 4)
    near = at(0.025)
    assert abs(d / near - 1) < 0.25 * abs(half / d - 1), (d / near - 1, half / d - 1)
