"""eplab report: a review bundle from real recordings, its links resolving inside the bundle."""

import json
import re
import shutil
from pathlib import Path

import pytest
from helpers import eplab

from eplab import report, review

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    paths = []
    for dt in ("0.01", "0.05"):
        p = eplab("run", "energy-drift", "--dt", dt, "--set", "t_end=100.0", "--methods", "si,rk4", "--json",
                  "--out", str(out))  # fmt: skip
        assert p.returncode == 0, p.stderr
        paths.append(Path(json.loads(p.stdout)["recording"]))
    return paths


@pytest.fixture(scope="module")
def bundle(runs, tmp_path_factory):
    folder = tmp_path_factory.mktemp("b") / "bundle"
    p = eplab("report", *map(str, runs), "-o", str(folder), "--replay", "--snapshot-size", "640x360")
    assert p.returncode == 0, p.stderr
    return folder, (folder / "README.md").read_text()


def test_every_link_of_the_bundle_resolves_inside_it(bundle):
    folder, text = bundle
    links = re.findall(r"\]\(([^)]+)\)", text)
    assert {"figures/energy-drift_side_by_side.png", "figures/energy-drift_side_by_side.pdf"} <= set(links)
    for link in links:
        assert (folder / link).is_file() and (folder / link).resolve().is_relative_to(folder.resolve()), link
    for run in ("energy-drift_dt=0.01_methods=si-rk4_t_end=100.0", "energy-drift_dt=0.05_methods=si-rk4_t_end=100.0"):
        assert f"recordings/{run}.rrd" in links and (folder / "recordings" / f"{run}.rrd").is_file()
        assert f"snapshots/{run}.png" in links or "No snapshot from the viewer on this machine:" in text


def test_the_bundle_says_the_command_the_numbers_versions_and_the_replay(bundle, runs):
    folder, text = bundle
    for run in runs:
        rec = review.read(run)
        assert f"    {rec.command}" in text
        assert "| si | complete |" in text and "| compiler |" in text
    assert text.count("Replayed: identical.") == 2
    assert "## Comparison of the energy-drift runs" in text and "dt = 0.01 vs 0.05" in text
    compared = review.check_recording(folder / "recordings" / "compare_energy-drift.rrd")
    assert [r.application_id for r in compared.recordings()] == ["eplab"]
    assert (folder / "figures" / "energy-drift_side_by_side.pdf").read_bytes()[:5] == b"%PDF-"


def test_a_bundle_is_never_written_over_or_left_half_made(runs, tmp_path):
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "notes.txt").write_text("mine")
    p = eplab("report", str(runs[0]), "-o", str(taken))
    assert p.returncode == 2 and "exists and is not an empty folder" in p.stderr
    assert [f.name for f in taken.iterdir()] == ["notes.txt"]
    broken = tmp_path / "broken.rrd"
    broken.write_bytes(runs[0].read_bytes()[:2000])
    p = eplab("report", str(runs[0]), str(broken), "-o", str(tmp_path / "new"))
    assert p.returncode == 2 and "truncated recording" in p.stderr and not (tmp_path / "new").exists()
    p = eplab("report", str(runs[0]), "-o", str(tmp_path / "new"), "--snapshot-size", "1600")
    assert p.returncode == 2 and "expected WIDTHxHEIGHT" in p.stderr and not (tmp_path / "new").exists()
    assert [f.name for f in tmp_path.iterdir() if f.name.startswith(".")] == []

    def fail(*args):
        raise KeyboardInterrupt  # stopped midway: no bundle, no temporary

    original, report.review.figure = report.review.figure, fail
    try:
        with pytest.raises(KeyboardInterrupt):
            report.make([runs[0]], tmp_path / "stopped", snapshot_size=None)
    finally:
        report.review.figure = original
    assert not (tmp_path / "stopped").exists() and not any(f.name.startswith(".stopped") for f in tmp_path.iterdir())
    shutil.rmtree(taken)
