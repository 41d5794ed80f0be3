"""Reviewing recordings: read one back, open it, snapshot it, compare runs, replay a run.

Everything here works on real .rrd files through rerun's own reader and viewer.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader
from rerun.error_utils import RerunWarning

from eplab.arguments import shown
from eplab.errors import EplabError
from eplab.provenance import provenance
from eplab.recipes import Recipe
from eplab.recorded import Recorded
from eplab.recording import (
    APPLICATION_ID,
    BLOCK,
    EXACT,
    depth_values,
    entity,
    is_anchor,
    root,
    save,
    send_anchor,
    time_columns,
    time_panel,
    time_series_view,
    time_unit,
)
from eplab.studies import STUDIES

RUN_COLOURS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75))
RRD_MAGIC = b"RRF2"  # the first bytes of an .rrd file (rerun >= 0.23)
SNAPSHOT_PACKAGES = "xvfb xauth mesa-vulkan-drivers libgl1-mesa-dri libvulkan1"


def check_recording(path: Path) -> RrdReader:
    """rerun's reader of path if it is an eplab recording rerun can read; else one line
    (EplabError): not a recording, a truncated one (its writer stopped mid-write), or another
    program's."""
    if not path.is_file():
        raise EplabError(f"{path}: a directory, not a recording" if path.is_dir() else f"{path}: no such recording")
    with path.open("rb") as f:
        if f.read(len(RRD_MAGIC)) != RRD_MAGIC:
            raise EplabError(f"{path}: not an .rrd recording")
    truncated = EplabError(f"{path}: a truncated recording (its writer stopped mid-write); "
                           f"`rerun rrd optimize {path} -o recovered.rrd` may recover what it holds")  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RerunWarning)
        try:
            reader = RrdReader(str(path))
        except RuntimeError:
            raise truncated from None
    if any("no footer" in str(w.message) for w in caught):  # eplab's recordings all end in one
        raise truncated
    apps = sorted({r.application_id for r in reader.recordings()})
    if apps != [APPLICATION_ID]:
        raise EplabError(f"{path}: not an eplab recording (application {', '.join(apps) or 'none'})")
    return reader


def read(path: str | Path) -> Recorded:
    path = Path(path)
    chunks = list(check_recording(path).stream().to_chunks())
    summary, pieces, points, manifest, command = None, {}, {}, "", ""
    strips, images = {}, {}
    for ch in chunks:
        batch = ch.to_record_batch()
        if ch.entity_path == "/__properties/manifest":
            summary = json.loads(batch.column(batch.schema.names.index("summary_json")).to_pylist()[0][0])
            if "command" in batch.schema.names:
                command = batch.column(batch.schema.names.index("command")).to_pylist()[0][0]
        elif ch.entity_path == "/manifest" and "TextDocument:text" in batch.schema.names:
            manifest = batch.column(batch.schema.names.index("TextDocument:text")).to_pylist()[0][0]
        elif not ch.is_static and "Scalars:scalars" in batch.schema.names and EXACT in batch.schema.names \
                and not is_anchor(ch.entity_path):
            t = batch.column(batch.schema.names.index(EXACT)).cast("int64").to_numpy()
            v = batch.column(batch.schema.names.index("Scalars:scalars")).flatten().to_numpy()
            pieces.setdefault(ch.entity_path, []).append((t, v))
        elif ch.is_static and "Points2D:positions" in batch.schema.names:
            xy = np.array(batch.column(batch.schema.names.index("Points2D:positions")).to_pylist()[0], dtype=float)
            ids = (batch.column(batch.schema.names.index("Points2D:class_ids")).to_pylist()[0]
                   if "Points2D:class_ids" in batch.schema.names else None)  # fmt: skip
            points[ch.entity_path] = (xy.reshape(-1, 2), np.array(ids if ids is not None else [], dtype=int))
        elif ch.is_static and "LineStrips2D:strips" in batch.schema.names:
            strips[ch.entity_path] = [np.array(s, dtype=float).reshape(-1, 2)
                                      for s in batch.column(batch.schema.names.index("LineStrips2D:strips")).to_pylist()[0]]  # fmt: skip
        elif ch.is_static and "DepthImage:buffer" in batch.schema.names:
            fmt = batch.column(batch.schema.names.index("DepthImage:format")).to_pylist()[0][0]
            raw = bytes(batch.column(batch.schema.names.index("DepthImage:buffer")).to_pylist()[0][0])
            images[ch.entity_path] = np.frombuffer(raw, dtype=np.float32).reshape(fmt["height"], fmt["width"])
    if summary is None:
        raise EplabError(f"{path}: has no eplab manifest (not written by eplab run?)")
    series = {}
    for name, parts in pieces.items():
        t = np.concatenate([p[0] for p in parts])
        v = np.concatenate([p[1] for p in parts])
        order = np.argsort(t, kind="stable")
        series[name] = (t[order], v[order])
    return Recorded(path, summary, series, points, manifest, command, strips, images)


def figure(recordings: list[Recorded]):
    """The figure of recordings read back (`read`): their study's drawing, or a sweep's."""
    from eplab import figures, sweep

    name = recordings[0].study if recordings else None
    study = STUDIES.get(name)
    if name == "sweep":
        drawing, several = sweep.draw, False
    elif study is not None and study.figure is not None:
        drawing, several = study.figure, study.figure_of_several
    else:
        raise EplabError(f"{recordings[0].path}: a {name} recording has no figure" if recordings else "no recording given")
    return figures.draw(recordings, drawing, several)


def rerun_executable() -> str:
    beside = Path(sys.executable).parent / "rerun"
    found = str(beside) if beside.is_file() else shutil.which("rerun")
    if found is None:
        raise EplabError("the rerun viewer is not installed (it ships with rerun-sdk)")
    return found


def _check_files(files: list[Path]) -> None:
    for f in files:
        check_recording(f)


def view(files: list[Path], port: str = "9876") -> int:
    """Open recordings in the viewer, listening on 127.0.0.1 only (its default is every interface)."""
    _check_files(files)
    return subprocess.call([rerun_executable(), "--bind", "127.0.0.1", "--port", port, *map(str, files)])


SNAPSHOT_SIZE = "1600x900"


def window_size(size: str) -> tuple[int, int]:
    """WIDTHxHEIGHT of the viewer's window, in pixels."""
    match = re.fullmatch(r"([1-9][0-9]{1,4})x([1-9][0-9]{1,4})", size)
    if match is None:
        raise EplabError(f"size {shown(size)}: expected WIDTHxHEIGHT in pixels, e.g. {SNAPSHOT_SIZE}")
    return int(match[1]), int(match[2])


def snapshot(file: Path, out: Path, size: str = SNAPSHOT_SIZE, timeout: float = 180.0) -> Path:
    """Render the recording's blueprint in the real viewer under a virtual X server, to a PNG
    of twice the window's size (software rendering: its time grows with the pixels)."""
    w, h = window_size(size)
    _check_files([file])
    if shutil.which("xvfb-run") is None:
        raise EplabError(f"snapshot needs a virtual X server and Mesa: apt-get install {SNAPSHOT_PACKAGES}")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.png")
    # X puts the pointer at the screen's centre; the viewer draws at twice the window's size
    # (3200x1800 for 1600x900), from the top left corner: a screen 5 times the window's size
    # has its centre off the window, so no hover tooltip lands in the picture
    cmd = ["xvfb-run", "-a", "-s", f"-screen 0 {5 * w}x{5 * h}x24", rerun_executable(), "--bind", "127.0.0.1",
           "--port", "auto",
           "--screenshot-to", str(tmp), "--window-size", size, str(file)]  # fmt: skip
    env = {**os.environ, "CI": "true", "RUST_LOG": "error"}  # CI: no analytics, no first-run banner
    # a process group of its own, so that a timeout ends the viewer and the X server, not only xvfb-run
    viewer = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                              start_new_session=True)  # fmt: skip
    try:
        _, stderr = viewer.communicate(timeout=timeout)
    except BaseException as e:  # a timeout, or an interrupt: the viewer and its X server end with us
        os.killpg(viewer.pid, signal.SIGKILL)
        viewer.communicate()
        tmp.unlink(missing_ok=True)
        if isinstance(e, subprocess.TimeoutExpired):
            raise EplabError(f"the viewer did not finish the snapshot within {timeout:g} s") from None
        raise
    if viewer.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
        tmp.unlink(missing_ok=True)
        last = (stderr.strip().splitlines() or ["no output"])[-1]
        raise EplabError(f"the viewer failed to take the snapshot (exit {viewer.returncode}): {last}")
    tmp.replace(out)
    return out


# ---------------------------------------------------------------- comparing runs


def differing_parameters(runs: list[Recorded]) -> dict[str, list]:
    keys = list(runs[0].summary["parameters"])
    return {k: [r.summary["parameters"].get(k) for r in runs] for k in keys
            if len({json.dumps(r.summary["parameters"].get(k)) for r in runs}) > 1}  # fmt: skip


def run_labels(runs: list[Recorded]) -> list[str]:
    """A name per run from what differs between them, else from the file names; unique."""
    differ = differing_parameters(runs)
    labels = []
    for i, r in enumerate(runs):
        label = ",".join(f"{k}={_short(v[i])}" for k, v in differ.items()) or r.path.stem
        labels.append(label if label not in labels else f"{label}#{i + 1}")
    return labels


def _short(v) -> str:
    return "+".join(v) if isinstance(v, list) else f"{v:g}" if isinstance(v, float) else str(v)


def _slug(label: str) -> str:
    return "run_" + re.sub(r"[^A-Za-z0-9_]", "_", label)


@dataclass(frozen=True)
class Difference:
    series: str
    run: str
    max_abs: float
    at_t: float
    interpolated: bool


def series_difference(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> tuple[float, float, bool]:
    """max |b - a| over a's times and where; b is interpolated where the time grids differ."""
    (ta, va), (tb, vb) = a, b
    if ta.size == 0 or tb.size == 0:
        return float("nan"), float("nan"), False
    if np.array_equal(ta, tb):
        d, t, interpolated = np.abs(vb - va), ta, False
    else:
        inside = (ta >= tb[0]) & (ta <= tb[-1])
        if not inside.any():
            return float("nan"), float("nan"), True
        t = ta[inside]
        d, interpolated = np.abs(np.interp(t, tb, vb) - va[inside]), True
    i = int(np.argmax(d))
    return float(d[i]), float(t[i]) / 1e9, interpolated


def compare(files: list[Path], out: Path) -> tuple[Path, list[Difference], dict[str, list]]:
    """One recording overlaying the runs, with a blueprint per common series; their differences."""
    _check_files(files)
    if len(files) < 2:
        raise EplabError("compare needs at least two recordings")
    runs = [read(f) for f in files]
    recipes_ = {r.summary["recipe"] for r in runs}
    if len(recipes_) > 1 or len({r.study for r in runs}) > 1:
        raise EplabError(f"runs of different recipes cannot be compared: {', '.join(sorted(recipes_))}")
    labels = run_labels(runs)
    common = [name for name in runs[0].series if all(name in r.series for r in runs[1:])]
    differences = [
        Difference(name, labels[i], *series_difference(runs[0].series[name], r.series[name]))
        for name in common
        for i, r in enumerate(runs[1:], start=1)
    ]
    differ = differing_parameters(runs)

    unit = time_unit([t / 1e9 for r in runs for t, _ in r.series.values()])
    views, starts = _compare_views(common, labels, runs, unit)

    def send(rec):
        rec.send_recording_name(f"compare {runs[0].summary['recipe']}: {' vs '.join(labels)}")
        for t0 in starts:
            send_anchor(rec, "", t0, unit)
        for label, r in zip(labels, runs):
            for name, (t, v) in r.series.items():
                path = f"/{_slug(label)}{name}"
                for a in range(0, len(t), BLOCK):
                    rec.send_columns(path, indexes=time_columns(t[a : a + BLOCK] / 1e9, unit),
                                     columns=rr.Scalars.columns(scalars=v[a : a + BLOCK]))  # fmt: skip
        rec.log("/manifest", rr.TextDocument(_compare_markdown(runs, labels, differ, differences),
                                             media_type=rr.MediaType.MARKDOWN), static=True)  # fmt: skip
        rec.send_property("compare", rr.AnyValues(runs=[str(f) for f in files], labels=labels,
                                                  differing_json=json.dumps(differ)))  # fmt: skip

    out = save(out, f"compare:{out.stem}", _compare_blueprint(views, unit), send, unique=False)
    return out, differences, differ


def _compare_views(common: list[str], labels: list[str], runs: list[Recorded], unit: float):
    """One overlay view per series family (a method's quantity; envelope edges together), and
    the times the views start at: 0 for a series over the run, its first time for a window."""
    families: dict[str, list[str]] = {}
    for name in common:
        families.setdefault(name.rsplit("/", 1)[0] if name.endswith(("/min", "/max")) else name, []).append(name)
    views, starts = [], set()
    for family, names in families.items():
        contents, overrides = [], {}
        for i, label in enumerate(labels):
            for name in names:
                path = f"/{_slug(label)}{name}"
                contents.append(path)
                overrides[path] = rr.SeriesLines(colors=[RUN_COLOURS[i % len(RUN_COLOURS)]],
                                                 names=[f"{label} {name.rsplit('/', 1)[-1]}"], widths=[1.5])  # fmt: skip
        times = np.concatenate([r.series[n][0] for r in runs for n in names]) / 1e9
        t0, t1 = float(times.min()), float(times.max())
        t0 = 0.0 if t0 <= 0.5 * t1 else t0
        starts.add(t0)
        views.append(time_series_view(family.strip("/").replace("/", " "), contents, (t0, t1),
                                      [r.series[n][1] for r in runs for n in names], unit, "", overrides))  # fmt: skip
    return views, starts


def _compare_blueprint(views: list, unit: float) -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Vertical(rrb.Grid(*views, grid_columns=2), rrb.TextDocumentView(name="Runs", origin="/manifest"),
                     row_shares=[4, 1]),
        time_panel(unit),
        collapse_panels=True,
    )


def _compare_markdown(runs, labels, differ, differences) -> str:
    lines = [f"# compare {runs[0].summary['recipe']}", "", "| run | recording |", "|---|---|"]
    lines += [f"| {label} | {r.path.name} |" for label, r in zip(labels, runs)]
    lines += ["", "| parameter | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
    lines += [f"| {k} | " + " | ".join(_short(x) for x in v) + " |" for k, v in differ.items()]
    lines += ["", f"| series | run | max abs difference from {labels[0]} | at t |", "|---|---|---|---|"]
    lines += [f"| {d.series} | {d.run} | {d.max_abs:.3e}{' (interpolated)' if d.interpolated else ''} | {d.at_t:.6g} |"
              for d in differences]  # fmt: skip
    return "\n".join(lines)


# ---------------------------------------------------------------- replaying a run


@dataclass(frozen=True)
class ReplayReport:
    identical: bool
    versions_differ: dict[str, tuple[str, str]]
    differences: list[tuple[str, float, float]]  # (series, max abs difference, at t) where not identical
    compared: int


def _untimed(value):
    if isinstance(value, dict):
        return {k: _untimed(v) for k, v in value.items() if "wall_s" not in k and k != "cached"}
    if isinstance(value, list):
        return [_untimed(v) for v in value]
    return value


def recorded_run(file: Path, summary: dict) -> Recipe:
    """The recorded run as a recipe: its study and every parameter, typed again (JSON has no
    inf), with any task cache off, so that a replay computes everything again."""
    study = STUDIES.get(summary["study"])
    if study is None:
        raise EplabError(f"{file}: unknown study {shown(summary['study'])}")
    params = {k: float(v) if study.parameters[k].kind is float else v for k, v in summary["parameters"].items()}
    if "cache" in params:
        params["cache"] = ""
    return Recipe(summary["recipe"], file, study, f"replay of {file.name}", params)


def replay(file: Path, progress=None) -> ReplayReport:
    """Re-run the recorded study with the recorded parameters; compare every series bit for bit."""
    recorded = read(file)
    summary = recorded.summary
    if summary["status"] != "complete":
        raise EplabError(f"{file}: the run was interrupted (status {summary['status']}); only complete runs replay")
    from eplab import api

    result = api.run(recorded_run(file, summary), progress=progress).computed
    fresh = {entity(result.study, s): (np.round(s.t * 1e9).astype(np.int64), s.values) for s in result.series}
    differences = []
    for name, old in recorded.series.items():
        new = fresh.get(name)
        if new is None or not (np.array_equal(old[0], new[0]) and np.array_equal(old[1], new[1])):
            d, at, _ = series_difference(old, new) if new is not None else (float("nan"), float("nan"), False)
            differences.append((name, d, at))
    missing = set(fresh) - set(recorded.series)
    differences += [(name, float("nan"), float("nan")) for name in sorted(missing)]
    for raster in result.rasters:  # a map's pixels, as its recording holds them
        name = f"{root(result.study)}/{raster.path}"
        old, new = recorded.images.get(name), depth_values(raster)
        if old is None or not np.array_equal(old, new):
            d = float(np.max(np.abs(old - new))) if old is not None and old.shape == new.shape else float("nan")
            differences.append((name, d, float("nan")))
    # a study's own results (deps-fit's table) must agree too, all but the clocks
    fresh_report, recorded_report = _untimed(json.loads(json.dumps(result.report))), _untimed(summary)
    for key, value in fresh_report.items():
        if value != recorded_report.get(key):
            differences.append((key, float("nan"), float("nan")))
    then, now = summary.get("versions", {}), provenance()
    versions = {k: (then[k], now[k]) for k in then if k in now and then[k] != now[k] and k != "git_commit"}
    compared = len(recorded.series) + len(result.report) + len(result.rasters)
    return ReplayReport(not differences, versions, differences, compared)
