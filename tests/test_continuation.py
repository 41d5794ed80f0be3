"""The chain's orbits followed in E0: the scaling law, located bifurcations, the recipe."""

import json

import numpy as np
import pytest
from helpers import eplab

from eplab import review
from eplab.analysis.continuation import BISECTION_TOLERANCE, Continuer
from eplab.analysis.resonance_domain import resonance_domain
from eplab.analysis.section_map import SectionMap
from eplab.analysis.symmetric_orbits import symmetric_orbits
from eplab.methods import get_method
from eplab.pendulum import Model, Resonance
from eplab.studies.continuation import STUDY, start_angle


@pytest.mark.parametrize("full", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["truncated", "full"])
def test_an_orbit_at_4_E0_is_twice_the_orbit_at_twice_eps(full):
    """H_eps(s Y) = s^2 H_(eps s)(Y), time unscaled: the orbit at (eps, s^2 E0) is s times the one
    at (eps s, E0), with the same half period and trace (s = 2; to the shooting's tolerance)."""
    r = Resonance.parse("4:1")
    orbits = {}
    for eps, E0 in ((0.05, 20.0), (0.1, 5.0)):
        model = Model(r, eps, 5, full=full)
        (o, *_) = symmetric_orbits(SectionMap(model, get_method("si"), 0.05, E0), r)
        orbits[E0] = Continuer(model, get_method("si"), 0.05).orbit(o.family, E0, start_angle(o), o.half_period)
    big, small = orbits[20.0], orbits[5.0]
    np.testing.assert_allclose(big.points, 2 * small.points, atol=1e-9)
    assert big.half_period == pytest.approx(small.half_period, rel=1e-10)
    assert big.trace == pytest.approx(small.trace, abs=1e-7) and big.k == small.k


@pytest.fixture(scope="module")
def chain43(tmp_path_factory):
    out = tmp_path_factory.mktemp("cont")
    p = eplab("run", "continuation", "--set", "resonances=4:3", "--set", "model=truncated", "--set", "E0_max=300",
              "--set", "domain_points=0", "--out", str(out), "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


@pytest.mark.slow
def test_the_truncated_4_3_chains_orbits_exchange_stability(chain43):
    """The truncated 4:3 chain's two symmetric orbits cross tr = 2 in opposite senses near
    E0 = 229 at eps = 0.05 (eps = 0.338 at E0 = 5; dt = 0.025: 229.12 and 229.63, at 0.0125:
    228.92 and 229.19), and keep their kinds elsewhere up to E0 = 300."""
    r = chain43["continuation"]["4:3"]
    assert sorted(b["starts"] for b in r["branches"]) == ["elliptic", "hyperbolic"]
    crossings = sorted(r["bifurcations"], key=lambda f: f["E0"])
    assert [f["type"] for f in crossings] == ["exchange of stability"] * 2 and {f["branch"] for f in crossings} == {0, 1}
    lo, hi = (f["E0"] for f in crossings)
    assert 227 < lo < hi < 231
    for f in crossings:
        (a, b) = f["bracket"]
        assert np.log(b / a) <= BISECTION_TOLERANCE and (f["before"]["trace"] - 2) * (f["after"]["trace"] - 2) < 0
        assert f["before"]["kind"] != f["after"]["kind"] and f["partner"] != f["branch"]
        assert f["flags"] == [] and abs(f["E0_half_dt"] / f["E0"] - 1) < 0.005  # measured: 228.92, 229.19 at dt/2
    for b in r["branches"]:
        assert b["end"] == "reached E0 = 300" and b["points"][-1]["kind"] != b["starts"]
        assert {p["kind"] for p in b["points"] if p["E0"] < lo} == {b["starts"]}
        # multipliers lambda, 1 / lambda of an area-preserving map, to the central differences'
        # error at h = 1e-6 (det DP^q - 1 up to 1.1e-6 measured on these branches)
        for p in b["points"]:
            (l1, l2) = (complex(*m) for m in p["multipliers"])
            assert abs(l1 * l2 - 1) < 1e-5 and (l1 + l2).real == pytest.approx(p["trace"], abs=1e-6)


@pytest.mark.slow
def test_crossings_that_are_the_steps_own_are_flagged(tmp_path):
    """At dt = 0.05 the 4:3 chain's orbits swap stability near E0 = 12, and not at dt/2: there
    tr - 2 is about 1e-8 and the step's error decides it. The check at dt/2 says so."""
    p = eplab("run", "continuation", "--set", "resonances=4:3", "--set", "model=truncated", "--set", "E0_max=20",
              "--set", "domain_points=0", "--dt", "0.05", "--out", str(tmp_path), "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    found = json.loads(p.stdout)["continuation"]["4:3"]["bifurcations"]
    assert len(found) == 2 and all(10 < f["E0"] < 14 and f["E0_half_dt"] is None for f in found)
    assert all(f["flags"] == ["at dt/2: no crossing within 5% of E0"] for f in found)


@pytest.mark.slow
def test_the_recording_and_the_table_show_the_branches(chain43, tmp_path):
    from rerun.chunk import RrdReader

    store = RrdReader(chain43["recording"]).store().stream().collect()
    table = store.reader(index=None, contents="/continuation/4_3/trace/bifurcations").to_arrow_table()
    xy = np.array(table["/continuation/4_3/trace/bifurcations:Points2D:positions"][0].as_py())
    found = chain43["continuation"]["4:3"]["bifurcations"]
    np.testing.assert_allclose(np.sort(xy[:, 0]), np.sort(np.log([f["E0"] for f in found])))
    fig = review.figure([review.read(chain43["recording"])])
    _, trace, d_eps = fig.axes
    assert (trace.get_xscale(), trace.get_ylabel()) == ("log", "tr $DP^q$") and not d_eps.lines  # no domain measured
    marked = sorted(line.get_xdata()[0] for line in trace.lines if line.get_marker() == "o")
    np.testing.assert_allclose(marked, sorted(f["E0"] for f in found))
    p = eplab("run", "continuation", "--set", "resonances=4:3", "--set", "E0_max=4", "--out", str(tmp_path))
    assert p.returncode == 2 and "E0_max = 4 must exceed E0 = 5" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.glob("*.rrd"))


@pytest.mark.slow
def test_d_eps_along_the_branches_follows_the_scaling_law(tmp_path):
    """The domain measured at E0 = 20 on eps = 0.05 is twice the one at E0 = 5 on eps = 0.1."""
    p = eplab("run", "continuation", "--set", "resonances=4:1", "--set", "E0_max=20", "--set", "domain_points=2",
              "--set", "layer_t=100", "--out", str(tmp_path), "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    domain = json.loads(p.stdout)["continuation"]["4:1"]["domain"]
    assert [q["E0"] for q in domain["points"]] == pytest.approx([5.0, 20.0])
    r = Resonance.parse("4:1")
    d = resonance_domain(SectionMap(Model(r, 0.1, 5, full=True), get_method("si"), 0.025, 5.0), r).d_eps
    assert domain["points"][1]["d_eps"] == pytest.approx(2 * d, rel=1e-6)
    assert domain["chaotic_onset"] is None and all(q["layer"] == 0 for q in domain["points"])


def test_a_short_continuation_keeps_each_orbits_kind_and_draws_its_branches(tmp_path):
    """The small case of the 4:3 runs above: 4:1's chain from E0 = 5 to 8, where its elliptic
    and hyperbolic orbits keep their kinds (the first bifurcation is near E0 = 1800); each
    point's multipliers are those of an area-preserving map; the table and figure show them."""
    p = eplab("run", "continuation", "--set", "resonances=4:1", "--set", "model=truncated", "--set", "E0_max=8",
              "--set", "domain_points=0", "--out", str(tmp_path), "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    r = summary["continuation"]["4:1"]
    assert sorted(b["starts"] for b in r["branches"]) == ["elliptic", "hyperbolic"] and r["bifurcations"] == []
    for b in r["branches"]:
        assert b["end"] == "reached E0 = 8" and b["E0"] == [5.0, 8.0]
        assert {q["kind"] for q in b["points"]} == {b["starts"]}
        for q in b["points"]:
            (l1, l2) = (complex(*m) for m in q["multipliers"])
            assert abs(l1 * l2 - 1) < 1e-5 and (l1 + l2).real == pytest.approx(q["trace"], abs=1e-6)
    table = STUDY.summary_table(summary)  # what eplab run prints without --json
    assert table.count("reached E0 = 8") == 2 and "no bifurcation found" in table
    fig = review.figure([review.read(summary["recording"])])
    _, trace, _ = fig.axes
    drawn = [line for line in trace.lines if np.isfinite(line.get_ydata()).any()]
    assert len(drawn) == 2 and trace.get_xscale() == "log"  # a branch each, in its kind's colour
