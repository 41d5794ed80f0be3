"""The eplab command line: list, show and run recipes.

Bad input is one line on stderr and exit code 2. A recording that cannot be written (a full
disk, a folder gone) is one line and exit code 3, after the run's numbers; a dask scheduler
unreachable or lost is one line and exit code 4 (after a partial recording, if it was lost). Ctrl-C or SIGTERM
stops the integrators at their next chunk; what they computed is written as a recording marked
partial, and the exit code is 128 + the signal number.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import logging
import shlex
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer
from typer._click.exceptions import ClickException  # typer >= 0.29 vendors click

from eplab import recipes
from eplab.errors import ClusterError, EplabError, WriteError

WRITE_FAILED = 3  # the run's numbers printed, its recording not written
CLUSTER_LOST = 4  # the dask scheduler unreachable or gone; finished tasks kept in the cache

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="A numerical laboratory for the elastic pendulum at higher-order resonance.",
)


@app.command("list")
def list_recipes() -> None:
    """The shipped recipes, one line each."""
    loaded = {name: recipes.load(str(path)) for name, path in recipes.available().items()}
    width = max(map(len, loaded))
    study = max(len(r.study.name) for r in loaded.values())
    for name, r in loaded.items():
        typer.echo(f"{name:<{width}}  {r.study.name:<{study}}  {r.title}")


@app.command()
def show(recipe: Annotated[str, typer.Argument(help="recipe name or path to a .toml file")]) -> None:
    """The recipe's resolved parameters, with what each one means."""
    r = recipes.load(recipe)
    params = recipes.resolve(r)
    typer.echo(f"# {r.name}: {r.title} (study {r.study.name}, {r.path})")
    for name, value in params.items():
        shown = ",".join(map(str, value)) if isinstance(value, list) else value
        typer.echo(f"{name:<10} = {shown!s:<20} # {r.study.parameters[name].help}")


class ProgressReport:
    """Per-method (or per-task) progress on stderr: bars on a terminal, a line per 10%
    elsewhere; with `overall`, also the mean of them all under that label. `started`, if
    given, is called once, at the first report: the integrators are running."""

    def __init__(self, methods: list[str], started: Callable[[], None] | None = None, overall: str | None = None):
        self.lock = threading.Lock()
        self.started = started
        self.tty = sys.stderr.isatty()
        self.fractions = dict.fromkeys(methods, 0.0)
        self.overall = overall
        methods = methods + [overall] if overall else methods
        self.shown = {m: -1 for m in methods}
        if self.tty:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self.bars = Progress(TextColumn(f"{{task.description:<{max(map(len, methods), default=8)}}}"), BarColumn(), TextColumn("{task.percentage:>5.1f}%"),
                                 TimeElapsedColumn(), console=Console(stderr=True))  # fmt: skip
            self.tasks = {m: self.bars.add_task(m, total=1.0) for m in methods}

    def __enter__(self):
        if self.tty:
            self.bars.start()
        return self

    def __exit__(self, *exc):
        if self.tty:
            self.bars.stop()

    def __call__(self, method: str, fraction: float) -> None:
        if self.started:
            with self.lock:
                started, self.started = self.started, None
            if started:
                started()
        if self.overall and method != self.overall:
            self.fractions[method] = fraction
            self(self.overall, sum(self.fractions.values()) / len(self.fractions))
        if self.tty:
            self.bars.update(self.tasks[method], completed=fraction)
            return
        tenth = int(fraction * 10)
        with self.lock:
            if tenth > self.shown[method]:
                self.shown[method] = tenth
                print(f"{method}: {10 * tenth}%", file=sys.stderr, flush=True)


def _load_recording() -> None:
    """Import the recording layer (rerun, slow to import) on a thread, while the integrators,
    which release the GIL, run on the cores; `eplab list` and `show` never load it."""
    threading.Thread(target=importlib.import_module, args=("eplab.recording",), daemon=True).start()


@contextlib.contextmanager
def _stopped_by_signals():
    """While the block runs, Ctrl-C and SIGTERM set an event (the work stops at its next chunk
    or task) instead of raising; yields the event and the signals caught."""
    stop, caught = threading.Event(), []

    def on_signal(signum, frame):
        caught.append(signum)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop, caught
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@app.command()
def run(
    recipe: Annotated[str, typer.Argument(help="recipe name (see `eplab list`) or path to a .toml file")],
    dt: Annotated[float | None, typer.Option(help="step of the fixed-step methods")] = None,
    t_end: Annotated[float | None, typer.Option("--t-end", help="integration time")] = None,
    eps: Annotated[float | None, typer.Option(help="the small parameter, in (0, 1)")] = None,
    methods: Annotated[str | None, typer.Option(help="comma-separated, e.g. si,rk4,rk78")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="key=value for any other parameter")] = None,
    out: Annotated[Path, typer.Option(help="directory for the recording")] = Path("recordings"),
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as one JSON object")] = False,
    scheduler: Annotated[str | None, typer.Option(help="dask scheduler tcp://HOST:PORT for deps-fit's tasks "
                                                       "(default $EPLAB_SCHEDULER, else a local cluster)")] = None,
    figure: Annotated[Path | None, typer.Option(help="also draw the study's figure from the recording: "
                                                     ".pdf, .svg or .png")] = None,
) -> None:
    """Run a recipe and write its recording."""
    from eplab import api, outputs

    r = recipes.load(recipe)
    overrides = {k: v for k, v in (("dt", dt), ("t_end", t_end), ("eps", eps), ("methods", methods)) if v is not None}
    overrides.update(recipes.parse_assignments(set_ or []))
    params = recipes.resolve(r, overrides)
    outputs.check_writable(out)
    if figure is not None:
        _check_figure(figure)
    with _stopped_by_signals() as (stop, caught):
        overall = "all tasks" if r.study.cluster else None
        with ProgressReport(r.study.labels(params), started=_load_recording, overall=overall) as progress:
            result = api.run(recipe, progress=progress, stop=stop, scheduler=scheduler, **overrides)
        summary = result.summary
        try:
            path = result.write(out, shlex.join(["eplab", *sys.argv[1:]]))
        except WriteError as e:  # the numbers are printed all the same
            path, not_written = None, e
        summary["recording"] = None if path is None else str(path)
    for m, row in summary["methods"].items():
        if row["status"] in ("nonfinite", "step_underflow"):
            what = "state became non-finite" if row["status"] == "nonfinite" else "step size fell below its minimum"
            typer.echo(f"eplab: {m}: {what} at t = {row['failed_at']:.6g}; kept what it computed", err=True)
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        typer.echo(r.study.summary_table(summary))
        if path is not None:
            typer.echo(f"recording: {path}  ({summary['status']}, {summary['wall_s']:.1f} s wall)")
    if path is None:
        typer.echo(f"eplab: error: {not_written}", err=True)
        raise typer.Exit(WRITE_FAILED)
    if figure is not None:
        _figure([path], figure, err=as_json)
    if caught:
        typer.echo(f"eplab: interrupted by {signal.Signals(caught[0]).name}; recording is partial", err=True)
        raise typer.Exit(128 + caught[0])
    if summary.get("cluster_lost"):
        typer.echo(f"eplab: error: {summary['cluster_lost']}; recording is partial", err=True)
        raise typer.Exit(CLUSTER_LOST)


@app.command()
def sweep(
    recipe: Annotated[str, typer.Argument(help="recipe name (see `eplab list`) or path to a .toml file")],
    grid: Annotated[list[str] | None, typer.Option(help="key=v1,v2,... swept (repeat for a product of grids); "
                                                        "default: the recipe's sweep table")] = None,
    methods: Annotated[str | None, typer.Option(help="comma-separated, e.g. si,rk4,rk78")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="key=value at every point")] = None,
    out: Annotated[Path, typer.Option(help="directory for the recordings")] = Path("recordings"),
    workers: Annotated[int, typer.Option(help="worker processes of the local cluster (0: one per core)")] = 0,
    scheduler: Annotated[str | None, typer.Option(help="dask scheduler tcp://HOST:PORT "
                                                       "(default $EPLAB_SCHEDULER, else a local cluster)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as one JSON object")] = False,
    max_points: Annotated[int, typer.Option("--max-points",
                                            help="refuse a grid of more points than this")] = recipes.MAX_POINTS,
) -> None:
    """Run a recipe at every point of a grid, one recording each, and a summary of their metrics."""
    from eplab import outputs
    from eplab import sweep as sweeps
    from eplab.tasks import scheduler_address

    overrides = {"methods": methods} if methods is not None else {}
    overrides.update(recipes.parse_assignments(set_ or []))
    grids = recipes.parse_grid(grid or [])
    if workers < 0:
        raise EplabError(f"--workers {workers} must be 0 (one per core) or more")
    if max_points < 1:
        raise EplabError(f"--max-points {max_points} must be 1 or more")
    planned = sweeps.plan(recipe, grids, overrides, max_points)
    r, grids, points = planned
    address = scheduler_address(scheduler)
    outputs.check_writable(out)
    with _stopped_by_signals() as (stop, caught):
        with ProgressReport([p.label for p in points], started=_load_recording, overall="sweep") as progress:
            result = sweeps.run(planned, overrides, out, workers=workers, scheduler=address, progress=progress,
                                stop=stop)  # fmt: skip
        from eplab import recording

        command = shlex.join(["eplab", *sys.argv[1:]])
        path = recording.write_sweep(result, out / f"{sweeps.stem(r, grids, overrides)}.rrd", command)
    summary = {**result.summary(), "recording": str(path)}
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        typer.echo(sweeps.table(summary))
        typer.echo(f"recording: {path}  ({summary['status']})")
    if caught:
        typer.echo(f"eplab: interrupted by {signal.Signals(caught[0]).name}; the sweep is partial", err=True)
        raise typer.Exit(128 + caught[0])
    if result.lost:
        typer.echo(f"eplab: error: {result.lost}; the sweep is partial", err=True)
        raise typer.Exit(CLUSTER_LOST)


def _check_figure(target: Path) -> None:
    from eplab import figures, outputs

    figures.check_format(target)
    outputs.check_writable(target.parent)


def _figure(files: list[Path], target: Path, err: bool = False) -> Path:
    from eplab import figures, review

    path = figures.save(review.figure([review.read(f) for f in files]), target)
    typer.echo(f"figure: {path}", err=err)
    return path


@app.command("figure")
def figure_(
    files: Annotated[list[Path], typer.Argument(help="recordings of one study (energy-drift, error-vs-time: "
                                                     "several, side by side)")],
    output: Annotated[Path, typer.Option("-o", "--output", help="the figure: .pdf, .svg or .png")],
) -> None:
    """Draw the study's figure from its recording alone, with labelled axes, for a paper."""
    _check_figure(output)
    _figure(files, output)


@app.command()
def report(
    files: Annotated[list[Path], typer.Argument(help=".rrd recordings")],
    output: Annotated[Path, typer.Option("-o", "--output", help="the bundle's folder (new, or empty)")],
    replay_: Annotated[bool, typer.Option("--replay", help="replay each run and say whether it is identical")] = False,
    snapshot_size: Annotated[str, typer.Option(help="the viewer's window for the snapshots, WIDTHxHEIGHT")] = "1600x900",
) -> None:
    """Write a review bundle: README.md, figures, recordings, snapshots, comparison.

    README.md holds each run's command, table, figure, versions and (with --replay) the
    verdict of a replay; the figures are PNG and PDF; a snapshot from the real viewer where
    the machine can render one."""
    from eplab import report as reports

    path = reports.make(files, output, replay=replay_, snapshot_size=snapshot_size,
                        progress=lambda line: typer.echo(f"eplab: {line}", err=True))  # fmt: skip
    typer.echo(f"bundle: {path}/README.md")


@app.command()
def view(
    files: Annotated[list[Path], typer.Argument(help=".rrd recordings")],
    port: Annotated[str, typer.Option(help="the viewer's gRPC port, or auto")] = "9876",
) -> None:
    """Open recordings in the rerun viewer, listening on 127.0.0.1 only."""
    from eplab import review

    raise typer.Exit(review.view(files, port))


@app.command()
def snapshot(
    file: Annotated[Path, typer.Argument(help="an .rrd recording")],
    output: Annotated[Path, typer.Option("-o", "--output", help="the PNG to write")],
    size: Annotated[str, typer.Option(help="the viewer's window, WIDTHxHEIGHT; the PNG is twice that")] = "1600x900",
) -> None:
    """Render the recording's blueprint in the real viewer, headless, to a PNG."""
    from eplab import review

    typer.echo(f"snapshot: {review.snapshot(file, output, size)}")


@app.command()
def compare(
    files: Annotated[list[Path], typer.Argument(help="two or more .rrd recordings of one recipe")],
    output: Annotated[Path, typer.Option("-o", "--output", help="the combined .rrd to write")],
    as_json: Annotated[bool, typer.Option("--json", help="print the differences as one JSON object")] = False,
) -> None:
    """Overlay runs of one recipe in one recording; print how their series differ."""
    from eplab import review

    path, differences, differ = review.compare(files, output)
    if as_json:
        typer.echo(json.dumps({"recording": str(path), "differing_parameters": differ,
                               "differences": [d.__dict__ for d in differences]}))  # fmt: skip
        return
    for k, v in differ.items():
        typer.echo(f"{k}: " + " vs ".join(map(str, v)))
    width = max((len(d.series) for d in differences), default=0)
    for d in differences:
        where = f"at t = {d.at_t:.6g}" + (" (interpolated)" if d.interpolated else "")
        typer.echo(f"{d.series:<{width}}  {d.run}: max |difference| = {d.max_abs:.3e} {where}")
    typer.echo(f"recording: {path}")


@app.command()
def replay(file: Annotated[Path, typer.Argument(help="an .rrd recording written by eplab run")]) -> None:
    """Re-run a recording's recipe with its parameters; say whether the results are identical."""
    from eplab import review

    recorded = review.recorded_run(file, review.read(file).summary)
    with ProgressReport(recorded.study.labels(recorded.parameters)) as progress:
        report = review.replay(file, progress=progress)
    for name, (then, now) in report.versions_differ.items():
        typer.echo(f"version of {name}: recorded {then}, now {now}")
    for name, d, at in report.differences:
        typer.echo(f"{name}: max |difference| = {d:.3e} at t = {at:.6g}")
    verdict = "identical" if report.identical else f"{len(report.differences)} of {report.compared} series differ"
    typer.echo(f"replay: {verdict}")
    raise typer.Exit(0 if report.identical else 1)


kernels_app = typer.Typer(no_args_is_help=True, help="The compiled kernels, as the code they are written as.")
app.add_typer(kernels_app, name="kernels")
PENDULUM = "elastic-pendulum"


@app.command("models")
def list_models() -> None:
    """The shipped systems, one line each: the elastic pendulum and those of eplab.models."""
    from eplab import models

    typer.echo(f"{PENDULUM:<24} the paper's model (eplab.pendulum): 2 degrees of freedom")
    for name in models.MODELS:
        system = models.get(name)
        parts = " + ".join(p.name for p in system.splitting.parts)
        typer.echo(f"{name:<24} {system.degrees} degrees of freedom, H = {parts}")


@kernels_app.command("show")
def kernels_show(
    model: Annotated[str, typer.Argument(help=f"{PENDULUM}, or a system of `eplab models`")],
    method: Annotated[str, typer.Argument(help="a method's name, e.g. si, rk4, rk78, gauss4")],
    degree: Annotated[int, typer.Option(help=f"{PENDULUM}: the truncation degree")] = 5,
    full: Annotated[bool, typer.Option(help=f"{PENDULUM}: the untruncated H")] = False,
) -> None:
    """Print the module a method runs on a model, as eplab wrote it into the kernel cache."""
    from eplab import codegen, models
    from eplab.methods import get_method

    chosen = get_method(method)
    if model == PENDULUM:
        from eplab.pendulum import Model, Resonance

        if not 3 <= degree <= 24:
            raise EplabError(f"degree = {degree} must be between 3 and 24")
        system = Model(Resonance(4, 1), 0.05, degree, full=full).system  # the module is the same at every resonance and eps
    else:
        system = models.get(model)
    path = codegen.library(system, chosen, "orbits").source_path
    typer.echo(f"# {path}")
    typer.echo(path.read_text(), nl=False)


class _Stderr(logging.Handler):
    """eplab's notes (what it compiles) as lines on stderr, resolved at each line so that the
    progress bars, which take stderr over while they run, print them above themselves."""

    def emit(self, record: logging.LogRecord) -> None:
        print(f"eplab: {record.getMessage()}", file=sys.stderr, flush=True)


def main() -> None:
    log = logging.getLogger("eplab")
    if not any(isinstance(h, _Stderr) for h in log.handlers):  # once, however often main runs in a process
        log.addHandler(_Stderr())
    log.setLevel(logging.INFO)
    try:
        code = app(standalone_mode=False)
    except WriteError as e:
        print(f"eplab: error: {e}", file=sys.stderr)
        sys.exit(WRITE_FAILED)
    except ClusterError as e:
        print(f"eplab: error: {e}", file=sys.stderr)
        sys.exit(CLUSTER_LOST)
    except EplabError as e:
        print(f"eplab: error: {e}", file=sys.stderr)
        sys.exit(2)
    except ClickException as e:  # usage errors, in one line like the rest
        if e.format_message():  # empty when bare `eplab` has just printed its help
            print(f"eplab: error: {e.format_message()}", file=sys.stderr)
        sys.exit(2)
    sys.exit(code if isinstance(code, int) else 0)
