"""eplab figure: each study's figure drawn from a real short recording, checked on the
matplotlib Figure itself (labels, what is plotted, its range), and the file it writes."""

import json

import numpy as np
import pytest
from helpers import eplab

from eplab import __version__ as eplab_version
from eplab import figures, recording, review
from eplab.errors import EplabError


def run(tmp_path, *args) -> dict:
    p = eplab("run", *args, "--json", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def lines(ax) -> dict:
    return {line.get_label(): line.get_xydata() for line in ax.get_lines()}


@pytest.mark.slow
def test_energy_drift_gives_fig_3_with_both_panels(tmp_path):
    a = run(tmp_path, "energy-drift", "--set", "t_end=100.0", "--methods", "si,rk4")
    b = run(tmp_path, "energy-drift", "--dt", "0.05", "--set", "t_end=100.0", "--methods", "si,rk4")
    recs = [review.read(a["recording"]), review.read(b["recording"])]
    fig = review.figure(recs)
    axes = np.array(fig.axes).reshape(3, 2)  # si, rk4, the envelope; a column per recording
    assert [ax.get_title() for ax in axes[0]] == ["energy-drift: dt = 0.01", "energy-drift: dt = 0.05"]
    for j, rec in enumerate(recs):
        t, dH = rec.series["/energy_drift/si/energy/tail"]
        drawn = lines(axes[0, j])["si"]
        np.testing.assert_array_equal(drawn[:, 0], t / 1e9)  # the recorded t, in the paper's units
        np.testing.assert_array_equal(drawn[:, 1], dH)
        assert drawn[0, 0] == pytest.approx(90.0, abs=0.05) and drawn[-1, 0] == 100.0
        assert axes[0, j].get_ylabel() == "$H - H(0)$" and axes[1, j].get_xlabel() == "$t$"
        env = lines(axes[2, j])
        assert axes[2, j].get_yscale() == "log" and set(env) == {"si", "rk4"}
        assert env["rk4"][:, 1].max() == pytest.approx(b["methods"]["rk4"]["max_abs_energy_error"] if j else
                                                       a["methods"]["rk4"]["max_abs_energy_error"])  # fmt: skip
    path = figures.save(fig, tmp_path / "fig3.pdf")
    assert path.read_bytes()[:5] == b"%PDF-"


def test_error_vs_time_gives_fig_2(tmp_path):
    s = run(tmp_path, "error-vs-time", "--set", "t_end=100.0", "--methods", "si,rk78")
    fig = review.figure([review.read(s["recording"])])
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == [r"$\bar z - z$", r"$\bar z - z$", r"max $|\bar z - z|$"]
    drawn = lines(axes[0])["si"]
    assert drawn[0, 0] == pytest.approx(90.0) and drawn[-1, 0] == pytest.approx(100.0)
    assert np.abs(drawn[:, 1]).max() == pytest.approx(s["methods"]["si"]["max_abs_error"])


def _rows(xy):
    return xy[np.lexsort(xy.T[::-1])]


@pytest.mark.slow
def test_a_section_gives_fig_4_with_its_zoom(tmp_path):
    s = run(tmp_path, "section-4-1", "--set", "t_end=200.0", "--methods", "si,rk4")
    rec = review.read(s["recording"])
    assert "reason" in s["unrolled"]  # 200 s: no orbit has visited every angle, so no mid-line
    fig = review.figure([rec])
    axes = np.array(fig.axes).reshape(2, 2)
    for j, m in enumerate(("si", "rk4")):
        xy, _ = rec.points[f"/poincare_section/{m}/section"]
        assert len(xy) == s["methods"][m]["crossings"]
        np.testing.assert_array_equal(_rows(np.concatenate(list(lines(axes[0, j]).values()))), _rows(xy))
        assert (axes[0, j].get_xlabel(), axes[0, j].get_ylabel()) == (r"$\phi$", r"$p_\phi$")
        assert axes[1, j].get_xlim() == (1.25, 1.95) and axes[1, j].get_ylim() == (-0.5, 0.5)


@pytest.mark.slow
def test_a_thin_chain_is_drawn_unrolled(tmp_path):
    """3:1: the zoom unrolled about the mid-line fitted to SI's regular orbits, in h itself."""
    s = run(tmp_path, "section-3-1", "--set", "t_end=4e4", "--methods", "si,rk4")
    rec = review.read(s["recording"])
    u = s["unrolled"]
    assert u["reference"] == "si" and len(u["regular"]) >= 2
    axes = np.array(review.figure([rec]).axes).reshape(3, 2)
    for j, m in enumerate(("si", "rk4")):
        ax = axes[2, j]
        assert (ax.get_xlabel(), ax.get_ylabel()) == (r"$\theta = \arg(\phi + i p_\phi)$", "$h$ (about the mid-line)")
        assert ax.get_ylim() == pytest.approx((u["centre"] - u["half"], u["centre"] + u["half"]))
        drawn = np.concatenate(list(lines(ax).values()))
        xy, _ = rec.points[f"/poincare_section/{m}/unrolled"]
        inside = np.abs(xy[:, 1]) <= 1.0
        np.testing.assert_allclose(_rows(drawn), _rows(np.column_stack([xy[inside, 0], u["centre"] + u["half"] * xy[inside, 1]])))


@pytest.mark.slow
def test_deps_fit_gives_fig_6(tmp_path):
    s = run(tmp_path, "deps-fit", "--set", "resonances=4:1", "--set", "eps=[0.05,0.082085,0.1224564]",
            "--set", "fit_points=3", "--dt", "0.05", "--set", "layer_t=100", "--set", "cache=")  # fmt: skip
    fig = review.figure([review.read(s["recording"])])
    ax, slopes = [a for a in fig.axes if a.get_visible()]
    assert (ax.get_xlabel(), ax.get_ylabel()) == (r"$\ln \varepsilon$", r"$\ln d_\varepsilon$")
    drawn = lines(ax)
    r = s["resonances"]["4:1"]
    points = np.vstack([v for k, v in drawn.items() if k in ("measured", "flagged")])
    np.testing.assert_allclose(np.sort(points[:, 1]), np.sort(np.log([p["d_eps"] for p in r["points"]])))
    fit = next(v for k, v in drawn.items() if k.startswith("fit"))
    assert fit[0, 0] == pytest.approx(np.log(0.05)) and f"{r['exponent']:.3f}" in next(k for k in drawn if k.startswith("fit"))
    analytic = drawn["analytic 0.5"]
    assert (analytic[1, 1] - analytic[0, 1]) / (analytic[1, 0] - analytic[0, 0]) == pytest.approx(0.5)
    # the local slopes at their midpoints in ln eps, beside (N - 4)/2
    local = lines(slopes)["4:1"]
    np.testing.assert_allclose(local[:, 1], [q["slope"] for q in r["local_slopes"]])
    np.testing.assert_allclose(local[:, 0], [np.mean(q["log_eps"]) for q in r["local_slopes"]])
    assert any(np.allclose(line.get_ydata(), 0.5) for line in slopes.get_lines())


def test_work_precision_has_a_legend_beside_its_panels(tmp_path):
    s = run(tmp_path, "work-precision", "--set", "t_end=100.0", "--methods", "si,strang,rk78",
            "--set", "orbits=energy-drift", "--set", "repeats=1")  # fmt: skip
    fig = review.figure([review.read(s["recording"])])
    fig.canvas.draw()
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == ["si", "strang", "rk78"]
    box = legend.get_window_extent()
    for ax in fig.axes:  # the legend covers no panel
        assert ax.get_xscale() == ax.get_yscale() == "log"
        assert not box.overlaps(ax.get_window_extent())
    runs = [r for r in s["orbits"]["energy-drift"]["runs"] if r["method"] == "si"]
    np.testing.assert_allclose(lines(fig.axes[0])["si"][:, 1], [r["final_error"] for r in runs])


@pytest.mark.slow
def test_a_sweep_gives_its_metric_against_the_swept_parameter(tmp_path):
    p = eplab("sweep", "energy-drift", "--grid", "dt=0.1,0.05,0.025", "--methods", "si", "--set", "t_end=100.0",
              "--json", "--out", str(tmp_path))  # fmt: skip
    s = json.loads(p.stdout)
    out = tmp_path / "sweep.svg"
    q = eplab("figure", s["recording"], "-o", str(out))
    assert q.returncode == 0 and out.read_text().startswith("<?xml"), q.stderr
    fig = review.figure([review.read(s["recording"])])
    ax = fig.axes[0]
    assert ax.get_xscale() == ax.get_yscale() == "log" and ax.get_xlabel() == r"$\Delta t$"
    (label,) = lines(ax)
    assert label.startswith("si: $p = 4.0")


def test_run_figure_writes_the_figure_after_the_recording(tmp_path):
    out = tmp_path / "ed.png"
    p = eplab("run", "energy-drift", "--set", "t_end=10.0", "--out", str(tmp_path), "--figure", str(out))
    assert p.returncode == 0 and f"figure: {out}" in p.stdout, p.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_figures_refuse_what_they_cannot_draw(tmp_path):
    p = eplab("run", "energy-drift", "--set", "t_end=10.0", "--out", str(tmp_path), "--figure", str(tmp_path / "x.jpg"))
    assert p.returncode == 2 and p.stderr.strip() == f"eplab: error: {tmp_path / 'x.jpg'}: a figure is .pdf, .svg or .png, not .jpg"
    assert list(tmp_path.glob("*.rrd")) == []  # refused before anything ran
    text = tmp_path / "notes.rrd"
    text.write_text("not a recording")
    p = eplab("figure", str(text), "-o", str(tmp_path / "f.png"))
    assert p.returncode == 2 and "not an .rrd recording" in p.stderr
    # an eplab recording of another version of eplab
    summary = {"recipe": "energy-drift", "study": "energy-drift", "status": "complete", "parameters": {}, "methods": {},
               "versions": {"eplab": "0.0.1"}}  # fmt: skip
    old = recording.save(tmp_path / "old.rrd", "old", None, lambda rec: rec.send_property(
        "manifest", recording.rr.AnyValues(summary_json=json.dumps(summary))))  # fmt: skip
    p = eplab("figure", str(old), "-o", str(tmp_path / "f.png"))
    assert p.returncode == 2 and "written by eplab 0.0.1, this is" in p.stderr and len(p.stderr.splitlines()) == 1
    current = {**summary, "versions": {"eplab": eplab_version}}
    with pytest.raises(EplabError, match="one study per figure, got recordings of deps-fit, energy-drift"):
        review.figure([review.Recorded(old, current, {}), review.Recorded(old, {**current, "study": "deps-fit"}, {})])
