"""Reviewing runs with the real viewer and real recordings: view, snapshot, compare, replay."""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from helpers import eplab
from PIL import Image

from eplab import recording, review
from eplab.style import COLOURS

SHORT = ["--t-end", "200", "--dt", "0.05", "--set", "bins=200"]
needs_display = pytest.mark.skipif(
    shutil.which("xvfb-run") is None and not os.environ.get("CI"),
    reason=f"needs xvfb-run and Mesa ({review.SNAPSHOT_PACKAGES}); CI installs them",
)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    paths = []
    for dt in ("0.05", "0.025"):
        r = eplab("run", "energy-drift", *SHORT, "--dt", dt, "--out", str(out), "--json")
        assert r.returncode == 0, r.stderr
        paths.append(json.loads(r.stdout)["recording"])
    return out, paths


def test_read_returns_the_manifest_and_every_series(runs):
    _, paths = runs
    rec = review.read(paths[0])
    assert rec.summary["parameters"]["dt"] == 0.05 and rec.summary["status"] == "complete"
    assert len(rec.series) == 9 and all(t.size == v.size > 0 for t, v in rec.series.values())


def test_replay_of_a_short_run_is_identical(runs):
    _, paths = runs
    r = eplab("replay", paths[0])
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "replay: identical"


def test_replay_notices_a_changed_recording(runs, tmp_path):
    # a recording whose numbers were altered after the fact must not replay as identical
    _, paths = runs
    rec = review.read(paths[0])
    from eplab import recipes

    recipe = recipes.load("energy-drift")
    params = {k: float(v) if recipe.study.parameters[k].kind is float else v for k, v in rec.summary["parameters"].items()}
    result = recipe.study.run(params)
    tampered = result.series[0] = dataclasses.replace(result.series[0], values=result.series[0].values + 1e-12)
    path = recording.write(result, tmp_path / "tampered.rrd", rec.summary, "test")
    report = review.replay(path)
    assert not report.identical and report.differences[0][0] == recording.entity(result.study, tampered)
    assert report.differences[0][1] == pytest.approx(1e-12, rel=1e-3)


def test_compare_reports_the_dt_difference(runs, tmp_path):
    _, paths = runs
    out = tmp_path / "cmp.rrd"
    r = eplab("compare", *paths, "-o", str(out), "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert set(report["differing_parameters"]) == {"dt"}
    by_series = {d["series"]: d for d in report["differences"]}
    assert by_series["/energy_drift/rk78/energy/tail"]["max_abs"] == 0.0  # rk78 does not use dt
    assert by_series["/energy_drift/rk4/energy/tail"]["max_abs"] > 1e-6
    combined = review.RrdReader(str(out))
    names = {ch.entity_path for ch in combined.stream().to_chunks()}
    assert "/run_dt_0_05/energy_drift/si/energy/tail" in names and "/run_dt_0_025/energy_drift/si/energy/tail" in names
    assert len(combined.blueprints()) == 1


def test_compare_refuses_runs_of_different_recipes(runs, tmp_path):
    out, paths = runs
    r = eplab("run", "error-vs-time", "--t-end", "100", "--methods", "si", "--out", str(out), "--json")
    other = json.loads(r.stdout)["recording"]
    r = eplab("compare", paths[0], other, "-o", str(tmp_path / "x.rrd"))
    assert r.returncode == 2 and "different recipes" in r.stderr
    assert not (tmp_path / "x.rrd").exists()


@pytest.mark.slow
@needs_display
def test_snapshot_shows_the_series_in_their_colours(runs, tmp_path):
    _, paths = runs
    png = tmp_path / "shot.png"
    r = eplab("snapshot", paths[0], "-o", str(png), "--size", "800x450")
    assert r.returncode == 0, r.stderr
    image = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert image.shape == (900, 1600, 3)  # twice the window
    assert image.std() > 10  # not blank
    for method in ("si", "rk4", "rk78"):
        colour = np.array(COLOURS[method])
        close = (np.abs(image - colour).sum(axis=2) < 40).sum()
        assert close > 500, f"{method}: only {close} pixels in its colour"


@pytest.mark.slow
def test_a_snapshot_size_that_is_not_one_is_refused(runs, tmp_path):
    _, paths = runs
    for size in ("1600", "0x900"):
        r = eplab("snapshot", paths[0], "-o", str(tmp_path / "x.png"), "--size", size)
        assert r.returncode == 2 and "expected WIDTHxHEIGHT" in r.stderr and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
@needs_display
def test_view_listens_on_localhost_only(runs):
    _, paths = runs
    env = {**os.environ, "CI": "true", "RUST_LOG": "info"}
    cmd = ["xvfb-run", "-a", sys.executable, "-m", "eplab", "view", "--port", "auto", paths[0]]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True)
    try:
        deadline, seen = time.monotonic() + 60, []
        while time.monotonic() < deadline:
            line = p.stdout.readline()
            seen.append(line)
            if "Listening for gRPC connections on" in line:
                break
        address = line.split("Listening for gRPC connections on", 1)[1].strip()
        assert address.startswith("127.0.0.1:"), "".join(seen)
    finally:
        os.killpg(p.pid, signal.SIGTERM)
        p.wait(timeout=30)
