"""Recordings read back with rerun's own reader: what was logged is what was computed."""

import errno
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from eplab import outputs, recipes, recording
from eplab.provenance import provenance
from eplab.studies.base import summary

RERUN = str(Path(sys.executable).parent / "rerun")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    recipe = recipes.load("energy-drift")
    params = recipes.resolve(recipe, {"t_end": 100.0, "dt": 0.05, "bins": 50})
    result = recipe.study.run(params)
    info = {"recipe": "energy-drift", **summary(result), "versions": provenance()}
    path = recording.write(result, tmp_path_factory.mktemp("rec") / "short.rrd", info, "eplab run energy-drift")
    return result, path


def read_series(store, path, timeline=recording.EXACT):
    tb = store.reader(index=timeline, contents=path).select(timeline, f"{path}:Scalars:scalars").to_arrow_table()
    t = tb[timeline].combine_chunks().cast(pa.int64()).to_numpy()
    return t, tb[f"{path}:Scalars:scalars"].combine_chunks().flatten().to_numpy()


def test_every_series_reads_back_bit_exact(short_run):
    result, path = short_run
    store = RrdReader(path).store().stream().collect()
    assert len(result.series) == 9  # three methods: tail, envelope min and max
    for s in result.series:
        t, v = read_series(store, recording.entity(result.study, s))
        np.testing.assert_array_equal(v, s.values)
        np.testing.assert_array_equal(t, np.round(s.t * 1e9).astype(np.int64))


def test_the_viewer_opens_on_a_sequence_timeline_of_t(short_run):
    """Not a duration ("+1d 3h 46m 30s" for t = 99990): t in the power of ten that resolves
    the samples, here the tail's steps of dt = 0.05, so t/0.01; each plot's ticks from its start."""
    result, path = short_run
    store = RrdReader(path).store().stream().collect()
    assert recording.result_unit(result) == 0.01
    for s in result.series:
        n, v = read_series(store, recording.entity(result.study, s), "t/0.01")
        np.testing.assert_array_equal(n, np.round(s.t / 0.01).astype(np.int64))
        np.testing.assert_array_equal(v, s.values)
    starts = {p.t_range[0] for p in result.figure}
    for t0 in starts:
        n, _ = read_series(store, recording.anchor_path(recording.root(result.study), t0), "t/0.01")
        assert n.tolist() == [round(t0 / 0.01)]
    assert len(starts) == 2  # the run's (0) and the tail's


def test_the_display_unit_resolves_the_samples():
    assert recording.time_unit([np.arange(0.0, 5e3, 1.57)]) == 1.0  # section crossings
    assert recording.time_unit([np.arange(0.0, 10.0, 0.05), np.arange(0.0, 1e5, 500.0)]) == 0.01
    assert recording.time_unit([np.arange(0.0, 1.0, 0.01)]) == 0.01  # 0.01 in floating point is not below it
    assert recording.time_unit([np.array([3.0])]) == 1.0


def test_recording_has_the_app_id_a_blueprint_and_a_manifest(short_run):
    _result, path = short_run
    reader = RrdReader(path)
    assert [r.application_id for r in reader.recordings()] == ["eplab"]
    assert len(reader.blueprints()) == 1
    store = reader.store().stream().collect()
    text = store.reader(index=None, contents="/manifest").to_arrow_table()["/manifest:TextDocument:text"][0][0].as_py()
    assert "| dt | 0.05 |" in text and "energy-drift: complete" in text
    props = store.reader(index=None, contents="/__properties/**").to_arrow_table()
    assert props["property:manifest:status"][0].as_py() == ["complete"]
    assert props["property:parameters:dt"][0].as_py() == ["0.05"]
    logged = json.loads(props["property:manifest:summary_json"][0].as_py()[0])
    assert logged["methods"]["si"]["steps"] == 2000
    assert subprocess.run([RERUN, "rrd", "verify", str(path)], check=False, capture_output=True, env={"CI": "true"}).returncode == 0


def test_runs_in_one_process_keep_every_parameter_whatever_its_type(short_run, tmp_path):
    # rerun keeps one arrow type per property name in a process: eps a number in one run and a
    # list in the next (energy-drift, then deps-fit, in one notebook) must not drop the second
    import dataclasses

    result, _ = short_run
    listed = dataclasses.replace(result, parameters={**result.parameters, "eps": [0.03, 0.05]})
    info = {"recipe": "energy-drift", **summary(listed), "versions": provenance()}
    path = recording.write(listed, tmp_path / "listed.rrd", info, "eplab run energy-drift")
    store = RrdReader(path).store().stream().collect()
    props = store.reader(index=None, contents="/__properties/**").to_arrow_table()
    assert props["property:parameters:eps"][0].as_py() == ["[0.03, 0.05]"]
    assert props["property:parameters:dt"][0].as_py() == ["0.05"]


def test_blueprint_puts_a_swamping_method_on_its_own_axis():
    assert recording.group_by_scale({"si": 2e-9, "rk4": 1e-3, "rk78": 3e-8}) == [["si", "rk78"], ["rk4"]]
    assert recording.group_by_scale({"rk4": 0.5, "rk78": 5e-8, "si": 4e-10}) == [["si"], ["rk78"], ["rk4"]]
    assert recording.group_by_scale({"si": 0.0, "rk78": 0.0}) == [["si", "rk78"]]


def test_output_names_never_overwrite(tmp_path):
    stem = outputs.recording_stem("energy-drift", {"dt": 0.05, "methods": ["si", "rk4"]})
    assert stem == "energy-drift_dt=0.05_methods=si+rk4"
    target = tmp_path / f"{stem}.rrd"
    paths = []
    for content in (b"one", b"two"):
        with outputs.Output(target) as out:
            out.tmp.write_bytes(content)
        paths.append(out.path)
    assert [p.name for p in paths] == [target.name, f"{stem}-2.rrd"]
    assert [p.read_bytes() for p in paths] == [b"one", b"two"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)  # no temporary left


def test_output_names_never_overwrite_without_hard_links(tmp_path, monkeypatch):
    """On a file system with no hard links (FAT, some network ones) a name is reserved by
    creating it exclusively, then the finished temporary renamed over the reservation."""

    def no_links(src, dst):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(outputs.os, "link", no_links)
    (tmp_path / "x.rrd").write_bytes(b"older")
    for content in (b"one", b"two"):
        with outputs.Output(tmp_path / "x.rrd") as out:
            out.tmp.write_bytes(content)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == {"x.rrd": b"older", "x-2.rrd": b"one", "x-3.rrd": b"two"}


def test_a_failed_output_leaves_nothing(tmp_path):
    with pytest.raises(OSError, match="the writer stopped"), outputs.Output(tmp_path / "x.rrd") as out:
        out.tmp.write_bytes(b"half")
        raise OSError("the writer stopped")
    assert list(tmp_path.iterdir()) == []




def test_a_recordings_name_holds_parameters_not_paths():
    from eplab.studies import STUDIES

    paths = frozenset(k for k, p in STUDIES["deps-fit"].parameters.items() if p.path)
    assert paths == {"cache"}
    stem = outputs.recording_stem("deps-fit", {"cache": "/tmp/tasks", "resonances": ["4:1"]}, paths)
    assert stem == "deps-fit_resonances=4-1"
