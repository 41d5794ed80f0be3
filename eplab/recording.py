"""Draw a StudyResult as one Rerun recording (.rrd): series, blueprint, manifest.

The only module that imports rerun. Entity paths are /<study>/<method>/<quantity>; every
series goes out with send_columns in blocks the viewer can stream. The blueprint lays out
the paper's figure: one row per panel, methods whose scales are comparable side by side on
shared axes, a method whose scale would flatten the others (RK4) on its own axis. Every
recording eplab writes goes through `save` (eplab.outputs: whole, under a name of its own, or not
at all); rerun's file writer says why it failed in log lines, which eplab says in one.
"""

from __future__ import annotations

import json
import math
import os
import uuid
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("RUST_LOG", "warn,re_log_encoding=off,re_sdk::recording_stream=off")

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from eplab import outputs
from eplab.errors import EplabError, WriteError
from eplab.provenance import manifest_markdown
from eplab.studies import STUDIES, report_table
from eplab.studies.base import Panel, Series, StudyResult
from eplab.style import colour, orbit_colour

APPLICATION_ID = "eplab"
BLOCK = 65_536  # rows per send_columns call: ~2 MiB chunks stream well into the viewer
POINTS_PER_ROW = 256  # section points per row of their timed copy
SCALE_RATIO = 100.0  # methods more than this apart in scale get their own axis


def root(study: str) -> str:
    return f"/{study.replace('-', '_')}"


def entity(study: str, series) -> str:
    """/<study>/<method>/<quantity> of a Series or a PointSet."""
    return f"{root(study)}/{series.method}/{series.quantity}"


def group_by_scale(scales: dict[str, float]) -> list[list[str]]:
    """Methods in groups that share an axis: by increasing scale, a new group starts where the
    scale exceeds SCALE_RATIO times the group's smallest. Within a group, the given order."""
    groups: list[list[str]] = []
    first = 0.0
    for name in sorted(scales, key=lambda m: scales[m]):
        if groups and scales[name] <= SCALE_RATIO * first:
            groups[-1].append(name)
        else:
            groups.append([name])
            first = max(scales[name], np.finfo(float).tiny)
    order = list(scales)
    return [sorted(g, key=order.index) for g in groups]


# Two timelines carry the paper's t. rerun's viewer draws a duration timeline as days, hours and
# minutes (t = 99990 as "+1d 3h 46m 30s"), so the one it opens on is a sequence timeline of t in
# whole units (ticks read #10 000, #20 000, ...), or in the power of ten below the finest
# spacing of a recording's samples, named "t/0.01" then. A plot's ticks count from its first row,
# so each plot holds a hidden series with one row where its range starts. The duration
# timeline EXACT keeps t to the nanosecond; eplab reads recordings back from it.
EXACT = "t_exact"


def time_unit(times: list[np.ndarray]) -> float:
    """1, or the power of ten at or below the finest typical (median) spacing of the sample times."""
    spacings = [float(np.median(np.diff(t))) for t in times if len(t) > 1] + [1.0]
    finest = min(g for g in spacings if g > 0)
    return min(1.0, 10.0 ** math.floor(math.log10(finest) + 1e-9))


def timeline(unit: float) -> str:
    return "t" if unit == 1.0 else f"t/{unit:g}"


def time_columns(t: np.ndarray, unit: float) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(timeline(unit), sequence=np.round(np.asarray(t) / unit).astype(np.int64)),
            rr.TimeColumn(EXACT, duration=_seconds(t))]  # fmt: skip


def anchor_path(parent: str, t0: float) -> str:
    return f"{parent}/axis/t_{round(t0)}"


def is_anchor(path: str) -> bool:
    return "/axis/t_" in path


def send_anchor(rec, parent: str, t0: float, unit: float) -> None:
    """The hidden one-row series that starts a plot's ticks at t0 (#0, #10 000, ... not #517, ...)."""
    path_ = anchor_path(parent, t0)
    rec.log(path_, rr.SeriesLines(colors=[(128, 128, 128)], names=[f"t from {t0:g}"], visible_series=[False]),
            static=True)  # fmt: skip
    rec.send_columns(path_, indexes=time_columns(np.array([t0]), unit), columns=rr.Scalars.columns(scalars=[0.0]))


def time_panel(unit: float) -> rrb.TimePanel:
    return rrb.TimePanel(state="collapsed", timeline=timeline(unit), play_state="paused")


def time_series_view(name: str, contents: list[str], t_range: tuple[float, float], values: list[np.ndarray],
                     unit: float, parent: str, overrides: dict | None = None) -> rrb.TimeSeriesView:  # fmt: skip
    """A plot over t_range with a y range fitted to the values (set, since the viewer's own
    fit misdrew plots in multi-view layouts), every point of both timelines queried, its ticks
    from t_range's start (the anchor under parent)."""
    v = np.concatenate(values) if values else np.zeros(1)
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 0.0)
    pad = 0.05 * (hi - lo) or 0.05 * max(abs(hi), 1e-300)
    t0, t1 = (round(t / unit) for t in t_range)
    everything = {"start": rrb.TimeRangeBoundary.infinite(), "end": rrb.TimeRangeBoundary.infinite()}
    return rrb.TimeSeriesView(
        name=name if unit == 1.0 else f"{name} (axis: {timeline(unit)})",
        origin="/",
        contents=[*contents, anchor_path(parent, t_range[0])],
        overrides=overrides,
        axis_x=rrb.TimeAxis(
            view_range=rr.TimeRange(start=rrb.TimeRangeBoundary.absolute(seq=t0), end=rrb.TimeRangeBoundary.absolute(seq=t1))
        ),
        axis_y=rrb.ScalarAxis(range=(lo - pad, hi + pad), zoom_lock=False),
        plot_legend=rrb.PlotLegend(corner="RightTop", visible=True),
        time_ranges=[rrb.VisibleTimeRange(tl, **everything) for tl in (timeline(unit), EXACT)],
    )


def _view(study: str, panel: Panel, methods: list[str], series: list[Series], unit: float) -> rrb.TimeSeriesView:
    mine = [s for s in series if s.quantity.startswith(panel.quantity) and s.method in methods]
    return time_series_view(f"{panel.title}: {', '.join(methods)}", [entity(study, s) for s in mine], panel.t_range,
                            [s.values for s in mine], unit, root(study))  # fmt: skip


def _section_view(study: str, panel: Panel, method: str) -> rrb.Spatial2DView:
    x0, x1, y0, y1 = panel.box
    return rrb.Spatial2DView(
        name=f"{panel.title}: {method}",
        origin=f"{root(study)}/{method}/{panel.quantity}",
        visual_bounds=rrb.VisualBounds2D(x_range=(x0, x1), y_range=(y0, y1)),
    )


def _shape_view(study: str, view: str, box, name: str | None = None) -> rrb.Spatial2DView:
    x0, x1, y0, y1 = box
    return rrb.Spatial2DView(name=name or view, origin=f"{root(study)}/{view}",
                             visual_bounds=rrb.VisualBounds2D(x_range=(x0, x1), y_range=(y0, y1)))  # fmt: skip


def figure_png(summary: dict, drawing) -> bytes | None:
    """drawing([the run, as its recording will hold it]): a figure that a recording shows as an
    image (log-log axes with ticks and a legend, which rerun's views lack), drawn by matplotlib
    from the summary, as a PNG; None with no drawing, or nothing to draw."""
    if drawing is None:
        return None
    import io

    from eplab import figures
    from eplab.recorded import Recorded

    try:
        fig = figures.draw([Recorded(Path(summary["recipe"]), summary, {})], drawing)
    except EplabError:  # no point measured yet
        return None
    buffer = io.BytesIO()
    figures.save_to(fig, buffer, "png", dpi=150)
    return buffer.getvalue()


def result_unit(result: StudyResult) -> float:
    return time_unit([s.t for s in result.series])  # section points in time are shown 256 crossings a row


def blueprint(result: StudyResult, figure: bool = False) -> rrb.Blueprint:
    unit = result_unit(result)
    rows = []
    if figure:
        rows.append(rrb.Spatial2DView(name=f"{result.study}: the figure (eplab figure draws it as a file)",
                                      origin=f"{root(result.study)}/figure"))  # fmt: skip
    for panel in result.figure:
        if panel.views:  # drawings of the study: one view each, side by side
            boxes = panel.boxes or [panel.box] * len(panel.views)
            names = panel.names or panel.views
            rows.append(rrb.Horizontal(*(_shape_view(result.study, v, b, n)
                                         for v, b, n in zip(panel.views, boxes, names))))  # fmt: skip
            continue
        if panel.box is not None:  # section points: the methods side by side, identical bounds
            rows.append(rrb.Horizontal(*(_section_view(result.study, panel, m) for m in result.trajectories)))
            continue
        mine = [s for s in result.series if s.quantity.startswith(panel.quantity)]
        scales = {m: max((float(np.max(np.abs(s.values))) for s in mine if s.method == m and s.values.size),
                         default=0.0) for m in result.trajectories}  # fmt: skip
        groups = sorted(group_by_scale(scales), key=lambda g: list(scales).index(g[0]))  # in the methods' order
        rows.append(rrb.Horizontal(*(_view(result.study, panel, g, mine, unit) for g in groups)))
    rows.append(rrb.TextDocumentView(name="Manifest", origin="/manifest"))
    return rrb.Blueprint(
        rrb.Vertical(*rows, row_shares=[8] * figure + [p.share for p in result.figure] + [2]),
        time_panel(unit),
        collapse_panels=True,
    )


def _seconds(t: np.ndarray) -> np.ndarray:
    # round, never truncate, to integer nanoseconds (rerun's TimeColumn truncates floats)
    return np.round(np.asarray(t) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def save(target: Path, name: str, blueprint, send: Callable[[rr.RecordingStream], None], unique: bool = True) -> Path:
    """A recording written by send(rec), landed at target (or target-2, ... if unique and
    taken; see eplab.outputs). Returns where it landed."""
    with outputs.Output(target, unique) as out:
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"eplab:{name}:{uuid.uuid4().hex[:12]}")
        try:
            rec.save(str(out.tmp), default_blueprint=blueprint)
            rec.set_log_time_enabled(False)
            send(rec)
            rec.flush()
        except (RuntimeError, OSError):  # rerun's file writer stopped: a full disk, a folder gone
            raise WriteError(f"{target}: cannot write the recording: {outputs.cause(target.parent)}") from None
        finally:
            rec.disconnect()
    return out.path


def write(result: StudyResult, target: Path, summary: dict, command: str) -> Path:
    """The run's recording at target, or target-2, ... (see save). summary: the run's
    summary, with its versions."""
    study = STUDIES[result.study]
    png = figure_png(summary, study.figure if study.figure_in_recording else None)
    return save(target, target.stem, blueprint(result, png is not None),
                lambda rec: _send(rec, result, summary, command, png))  # fmt: skip


def _send(rec, result: StudyResult, summary: dict, command: str, png: bytes | None = None) -> None:
    info = summary["versions"]
    rec.send_recording_name(f"{summary['recipe']} ({summary['status']})")
    if png is not None:
        rec.log(f"{root(result.study)}/figure", rr.EncodedImage(contents=png, media_type="image/png"), static=True)
    methods = list(result.trajectories)
    unit = result_unit(result)
    for t0 in {p.t_range[0] for p in result.figure if p.box is None and not p.views}:
        send_anchor(rec, root(result.study), t0, unit)
    for s in result.series:
        path_ = entity(result.study, s)
        rgb = colour(s.method, methods.index(s.method)) if s.orbit is None else orbit_colour(s.orbit)
        rec.log(path_, rr.SeriesLines(colors=[rgb], names=[s.label], widths=[1.5]), static=True)
        for a in range(0, len(s.t), BLOCK):
            rec.send_columns(path_, indexes=time_columns(s.t[a : a + BLOCK], unit),
                             columns=rr.Scalars.columns(scalars=s.values[a : a + BLOCK]))  # fmt: skip
    if result.points:
        orbits = 1 + max((int(p.orbit.max()) for p in result.points if p.orbit.size), default=-1)
        rec.log(root(result.study), rr.AnnotationContext(
            [rr.AnnotationInfo(id=k, label=f"orbit {k}", color=orbit_colour(k)) for k in range(orbits)]), static=True)
    for p in result.points:
        # static for the blueprint's views: the viewer (0.41) takes tens of seconds a frame to
        # draw temporal points of three methods with visible time ranges on a duration timeline
        rec.log(entity(result.study, p), rr.Points2D(p.xy, class_ids=p.orbit, radii=rr.Radius.ui_points(1.5)),
                static=True)  # fmt: skip
        # and the same points in time, POINTS_PER_ROW crossings a row, to scrub through
        timed = f"{entity(result.study, p)}_in_time"
        first = np.arange(0, len(p.t), POINTS_PER_ROW)
        rec.log(timed, rr.Points2D.from_fields(radii=[rr.Radius.ui_points(1.5)]), static=True)
        rec.send_columns(timed, indexes=[rr.TimeColumn("crossing", sequence=first), *time_columns(p.t[first], unit)],
                         columns=rr.Points2D.columns(positions=p.xy, class_ids=p.orbit).partition(
                             np.diff(np.append(first, len(p.t)))))  # fmt: skip
    for raster in result.rasters:
        # pixels in the box's coordinates, so that points and strips of the same view fall on them
        x0, x1, y0, y1 = raster.box
        rows, columns = raster.values.shape
        rec.log(f"{root(result.study)}/{raster.path}",
                rr.Transform3D(translation=[x0, y0, 0.0], scale=[(x1 - x0) / columns, (y1 - y0) / rows, 1.0]),
                rr.DepthImage(depth_values(raster), colormap="viridis", depth_range=raster.value_range, meter=1.0,
                              draw_order=-1.0), static=True)  # fmt: skip
    for shape in result.shapes:
        path_ = f"{root(result.study)}/{shape.path}"
        radius = rr.Radius.ui_points(shape.radius)
        if shape.kind == "points":
            rec.log(path_, rr.Points2D(shape.xy[0], colors=[shape.colour], radii=radius, labels=shape.labels,
                                       show_labels=bool(shape.show_labels)), static=True)  # fmt: skip
        else:
            rec.log(path_, rr.LineStrips2D(shape.xy, colors=[shape.colour], radii=radius, labels=shape.labels,
                                           show_labels=shape.show_labels), static=True)  # fmt: skip
    rec.log("/manifest", rr.TextDocument(manifest_markdown(summary, info, command, report_table(summary)), media_type=rr.MediaType.MARKDOWN),
            static=True)  # fmt: skip
    rec.send_property("manifest", rr.AnyValues(
        recipe=summary["recipe"], study=result.study, status=summary["status"], command=command,
        summary_json=json.dumps(summary), **{k: str(v) for k, v in info.items()},
    ))  # fmt: skip
    rec.send_property("parameters", rr.AnyValues(**{k: _property(v) for k, v in result.parameters.items()}))
    cpu = {m: summary["methods"][m]["cpu_s"] for m in methods if summary["methods"][m].get("cpu_s") is not None}
    if cpu:
        rec.send_property("cpu_s", rr.AnyValues(**cpu))


def depth_values(raster) -> np.ndarray:
    """A raster as its depth image holds it: float32 within its value range, and 0 (a depth
    image's no value) where it has none, values just above."""
    lo, hi = raster.value_range
    return np.nan_to_num(np.clip(raster.values, lo + 1e-6 * (hi - lo), hi).astype(np.float32), nan=0.0)


def _property(value) -> str:
    """A parameter as text. rerun keeps one arrow type per property name for the whole process,
    and a name's type differs between studies (eps: a number in energy-drift, a list in
    deps-fit); as text, every run of a process keeps every property."""
    if isinstance(value, list):
        return ",".join(value) if all(isinstance(v, str) for v in value) else json.dumps(value)
    return str(value)


def notebook_viewer(path: Path, width: int | str = "auto", height: int = 720):
    """rerun's viewer as a Jupyter widget, showing the recording at path (eplab[notebook])."""
    try:
        from rerun_notebook import Viewer
    except ImportError:
        raise EplabError("the notebook viewer needs rerun's notebook package: pip install 'eplab[notebook]'") from None
    viewer = Viewer(width=width, height=height)
    viewer.send_rrd(Path(path).read_bytes())  # queued until the front end says it is ready
    return viewer



def write_sweep(result, target: Path, command: str) -> Path:
    """A sweep's summary (eplab.sweep.SweepResult): its figure (the metrics against the swept
    parameter, log-log, with the fitted powers), per headline metric a plot of log10 |metric| of
    every method against the sweep's points in grid order, and the table in the manifest."""

    summary = result.summary()
    methods = list(dict.fromkeys(m for p in result.points for m in p["methods"]))
    grid = "; ".join(f"{k} = {', '.join(map(str, v))}" for k, v in result.grid.items())
    views = []
    for metric, meaning in result.metrics.items():
        views.append(rrb.TimeSeriesView(
            name=f"log10 {meaning}, per point of {grid}", origin=f"/sweep/{metric}",
            plot_legend=rrb.PlotLegend(corner="RightTop", visible=True),
            time_ranges=[rrb.VisibleTimeRange("point", start=rrb.TimeRangeBoundary.infinite(),
                                              end=rrb.TimeRangeBoundary.infinite())]))  # fmt: skip
    png = figure_png(summary, result.figure)  # the metrics against the swept parameter on log-log axes
    if png is not None:
        views.insert(0, rrb.Spatial2DView(name="the sweep's figure (eplab figure draws it as a file)",
                                          origin="/sweep/figure"))  # fmt: skip
    blueprint_ = rrb.Blueprint(rrb.Vertical(*views, rrb.TextDocumentView(name="Manifest", origin="/manifest")),
                               rrb.TimePanel(state="collapsed", timeline="point"), collapse_panels=True)  # fmt: skip

    def send(rec) -> None:
        rec.send_recording_name(f"sweep of {result.recipe} ({summary['status']})")
        if png is not None:
            rec.log("/sweep/figure", rr.EncodedImage(contents=png, media_type="image/png"), static=True)
        for i, m in enumerate(methods):
            for metric in result.metrics:
                values = [(k, p["methods"][m].get(metric)) for k, p in enumerate(result.points) if m in p["methods"]]
                values = [(k, np.log10(abs(v))) for k, v in values if isinstance(v, (int, float)) and v and np.isfinite(v)]
                if not values:
                    continue
                path_ = f"/sweep/{metric}/{m}"
                rec.log(path_, rr.SeriesLines(colors=[colour(m, i)], names=[m], widths=[1.5]), static=True)
                rec.log(path_, rr.SeriesPoints(colors=[colour(m, i)], names=[m], marker_sizes=[4.0]), static=True)
                k, v = np.array(values).T
                rec.send_columns(path_, indexes=[rr.TimeColumn("point", sequence=k.astype(np.int64))],
                                 columns=rr.Scalars.columns(scalars=v))  # fmt: skip
        text = "\n".join([f"# sweep of {result.recipe}: {summary['status']}", "", f"`{command}`", "", "```",
                          result.table(), "```", "", "| point | recording |", "|---|---|",
                          *(f"| {k} | {p['recording'] or p['status']} |" for k, p in enumerate(result.points))])  # fmt: skip
        rec.log("/manifest", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
        rec.send_property("manifest", rr.AnyValues(recipe=result.recipe, study="sweep", status=summary["status"],
                                                   command=command, summary_json=json.dumps(summary),
                                                   **{k: str(v) for k, v in summary["versions"].items()}))  # fmt: skip

    return save(target, target.stem, blueprint_, send)
