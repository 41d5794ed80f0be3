"""eplab sweep on a real local dask cluster: one recording per point, the summary, resuming."""

import json
import signal
import time

import numpy as np
import pytest
from helpers import eplab, pixels_of, recorded_figure, start
from rerun.chunk import RrdReader

from eplab import review
from eplab.style import colour

SHORT = ["--methods", "si,strang", "--set", "t_end=100.0", "--set", "tail=1.0", "--set", "bins=100"]


def scalars(path: str, entity: str) -> np.ndarray:
    store = RrdReader(path).store().stream().collect()
    table = store.reader(index="point", contents=entity).to_arrow_table()
    return np.array([v[0] for v in table[f"{entity}:Scalars:scalars"].to_pylist()])


@pytest.fixture(scope="module")
def dt_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    p = eplab("sweep", "energy-drift", "--grid", "dt=0.1,0.05,0.025", *SHORT, "--workers", "2", "--json", "--out",
              str(out))  # fmt: skip
    assert p.returncode == 0, p.stderr
    return out, json.loads(p.stdout)


def test_every_point_is_a_recording_of_its_own_run(dt_sweep):
    out, summary = dt_sweep
    assert summary["status"] == "complete" and [p["parameters"] for p in summary["points"]] == [
        {"dt": 0.1}, {"dt": 0.05}, {"dt": 0.025}]
    for point in summary["points"]:
        recorded = review.read(point["recording"]).summary  # its manifest, read back with rerun's reader
        assert recorded["parameters"]["dt"] == point["parameters"]["dt"]
        assert recorded["methods"]["si"]["max_abs_energy_error"] == point["methods"]["si"]["max_abs_energy_error"]
    assert len(list(out.glob("energy-drift_*.rrd"))) == 3


def test_the_summary_fits_each_methods_order(dt_sweep):
    # max |H - H(0)| of an order-p splitting scales as dt^p: SI 4, Strang 2 (three points, each
    # local slope within 0.01 of the order at these dt, measured: 4.00, 2.00)
    _, summary = dt_sweep
    si, strang = (summary["powers"][m]["max_abs_energy_error"] for m in ("si", "strang"))
    assert abs(si["power"] - 4) < 0.05 and abs(strang["power"] - 2) < 0.05
    assert si["range"] == [0.025, 0.1] and len(si["local_slopes"]) == 2


def test_the_summary_recording_plots_log10_of_every_points_metric(dt_sweep):
    _, summary = dt_sweep
    logged = scalars(summary["recording"], "/sweep/max_abs_energy_error/si")
    expected = [np.log10(p["methods"]["si"]["max_abs_energy_error"]) for p in summary["points"]]
    np.testing.assert_allclose(logged, expected, rtol=1e-12)


def test_the_summary_recording_shows_the_log_log_figure(dt_sweep):
    # the figure drawn from the recording: per method its metric at every dt, on log-log axes;
    # the image the recording shows is that figure and draws each method in its own colour
    _, summary = dt_sweep
    fig = review.figure([review.read(summary["recording"])])
    assert len(fig.axes) == len(summary["metrics"]) >= 1
    for ax, metric in zip(fig.axes, summary["metrics"]):  # a panel per headline metric
        assert ax.get_xscale() == ax.get_yscale() == "log"
        for line, method in zip(ax.get_lines(), ("si", "strang"), strict=True):
            np.testing.assert_array_equal(line.get_xdata(), [p["parameters"]["dt"] for p in summary["points"]])
            np.testing.assert_array_equal(line.get_ydata(), [abs(p["methods"][method][metric])
                                                             for p in summary["points"]])  # fmt: skip
    power = summary["powers"]["si"]["max_abs_energy_error"]["power"]
    assert f"si: $p = {power:.2f}$" in [line.get_label() for line in fig.axes[0].get_lines()]  # its fitted power
    image = recorded_figure(summary["recording"], "/sweep/figure")
    width, height = fig.get_size_inches() * 150
    assert abs(image.shape[1] - width) <= 1 and abs(image.shape[0] - height) <= 1
    assert all(pixels_of(image, colour(m, k)) > 50 for k, m in enumerate(("si", "strang")))


@pytest.mark.slow
def test_a_second_sweep_computes_nothing_it_has(dt_sweep):
    out, summary = dt_sweep
    p = eplab("sweep", "energy-drift", "--grid", "dt=0.1,0.05,0.025,0.0125", *SHORT, "--json", "--out", str(out))
    assert p.returncode == 0, p.stderr
    again = json.loads(p.stdout)
    assert [q.get("cached") for q in again["points"]] == [True, True, True, False]
    assert [q["recording"] for q in again["points"][:3]] == [q["recording"] for q in summary["points"]]
    assert len(list(out.glob("energy-drift_*.rrd"))) == 4


@pytest.mark.slow
def test_a_product_of_grids_and_the_recipes_own_sweep(tmp_path):
    p = eplab("sweep", "energy-drift", "--grid", "dt=0.1,0.05", "--grid", "eps=0.05,0.1", *SHORT, "--json",
              "--out", str(tmp_path))  # fmt: skip
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert [q["parameters"] for q in summary["points"]] == [
        {"dt": 0.1, "eps": 0.05}, {"dt": 0.1, "eps": 0.1}, {"dt": 0.05, "eps": 0.05}, {"dt": 0.05, "eps": 0.1}]
    assert summary["powers"] == {}  # no power against two parameters at once
    # order-check declares dt = 0.1 .. 0.00625 for si, strang, rk4, aba864
    p = eplab("sweep", "order-check", "--set", "t_end=200.0", "--json", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert [q["parameters"]["dt"] for q in summary["points"]] == [0.1, 0.05, 0.025, 0.0125, 0.00625]
    powers = {m: f["max_abs_energy_error"] for m, f in summary["powers"].items()}
    assert set(powers) == {"si", "strang", "rk4", "aba864"}
    assert abs(powers["si"]["power"] - 4) < 0.05 and abs(powers["strang"]["power"] - 2) < 0.05


@pytest.mark.slow
def test_an_interrupted_sweep_keeps_its_points_and_resumes(tmp_path):
    # costliest first on two workers: dt = 1e-4 (3e7 steps, seconds), 2e-4, then 0.1
    args = ["sweep", "energy-drift", "--grid", "dt=0.1,0.0002,0.0001", "--methods", "si", "--set", "t_end=3e3",
            "--set", "tail=0.01", "--workers", "2", "--json", "--out", str(tmp_path)]  # fmt: skip
    p = start(*args)
    deadline = time.monotonic() + 180
    while not list((tmp_path / ".cache" / "sweep").glob("*.json")) and time.monotonic() < deadline:
        time.sleep(0.05)  # until a point is finished, recorded and cached
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "Traceback" not in err, err
    summary = json.loads(out)
    done = [q for q in summary["points"] if q["status"] == "complete"]
    assert summary["status"] == "partial" and 1 <= len(done) < 3
    assert {q["status"] for q in summary["points"]} - {"complete"} == {"not run"}
    resumed = json.loads(eplab(*args).stdout)
    assert resumed["status"] == "complete"
    assert sum(bool(q.get("cached")) for q in resumed["points"]) == len(done)


@pytest.mark.parametrize("args, message", [
    (["--grid", "dt"], "--grid takes key=v1,v2,..."),
    (["--grid", "nonsense=1,2"], "unknown parameter 'nonsense'"),
    (["--grid", "dt=0.1,-1"], "dt = -1.0 must be positive"),
    (["--grid", "dt=0.1", "--set", "dt=0.2"], "dt is both swept (--grid) and set"),
    (["--grid", "dt=0.1", "--workers", "-1"], "--workers -1 must be 0"),
    (["--grid", "dt=0.1", "--scheduler", "banana"], "is not an address like tcp://HOST:PORT"),
    ([], "no --grid given and the recipe declares no [sweep]"),
    # grids: an empty one, or a key twice, is refused (its values are given once, together)
    (["--grid", "dt=[]"], "--grid dt=[] has no values"),
    (["--grid", "dt=0.1", "--grid", "dt=0.05"], "--grid dt is given twice"),
    # a grid's size is checked before its points are planned: 10^6 of them fail at once
    (["--grid", f"dt={list(range(1, 1001))}", "--grid", f"eps={[0.001 * k for k in range(1, 1001)]}"],
     "the grid has 1000000 points, more than 1000: raise --max-points"),
    (["--grid", "dt=0.1,0.05", "--max-points", "1"], "the grid has 2 points, more than 1"),
    # addresses are checked whole before any wait: scheme, port range, stray whitespace
    (["--grid", "dt=0.1", "--scheduler", "tcp://127.0.0.1:99999"], "port 99999 is outside 1..65535"),
    (["--grid", "dt=0.1", "--scheduler", "tcp://127.0.0.1:8786\n"], "has stray whitespace"),
    (["--grid", "dt=0.1", "--scheduler", "udp://127.0.0.1:8786"], "is not an address like tcp://HOST:PORT"),
    (["--grid", "dt=0.1", "--scheduler", "tls://127.0.0.1:8786"], "TLS settings, missing: distributed.comm.tls.ca-file"),
])  # fmt: skip
def test_bad_sweeps_are_one_line_and_exit_2(tmp_path, args, message, monkeypatch):
    monkeypatch.delenv("DASK_DISTRIBUTED__COMM__TLS__CA_FILE", raising=False)
    start = time.monotonic()
    p = eplab("sweep", "energy-drift", *args, "--out", str(tmp_path))
    assert time.monotonic() - start < 5  # refused before anything waits or plans
    assert p.returncode == 2 and message in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert list(tmp_path.glob("*.rrd")) == []


def test_a_study_of_tasks_is_not_swept(tmp_path):
    p = eplab("sweep", "deps-fit", "--grid", "E0=4,5", "--out", str(tmp_path))
    assert p.returncode == 2 and "runs tasks of its own" in p.stderr
