"""Independent tasks on dask.distributed, every finished one cached on the client as it arrives.

A task is a frozen dataclass with a `label` (progress), a `key()` (its own data, for the
cache) and a `cost` (the costliest are submitted first, so the last to finish is a cheap one).
function(task, report) runs on a worker, report(fraction) telling its progress; it returns a
value that `keep` (on the client, default: the value itself) turns into a JSON-ready dict,
with "error" set when the task failed. A task's own failure is its result and is cached like
any other; a worker lost in the middle of a task (killed, out of memory) costs only that task,
which the scheduler runs again on another worker.

The cluster: a LocalCluster of `workers` processes, one thread each, on 127.0.0.1, or an
existing scheduler by its address (`--scheduler`, or EPLAB_SCHEDULER). The cache is keyed by
the task and by eplab's own code (provenance.code_digest), so a change of the code never
serves a stale result.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import logging
import multiprocessing
import os
import re
import signal
import sys
import threading
import uuid
from collections.abc import Callable
from contextlib import ExitStack, contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any

from eplab.arguments import shown
from eplab.errors import ClusterError, EplabError
from eplab.provenance import code_digest

# each local worker is a fresh process that imports the main script again (multiprocessing's spawn)
UNGUARDED = 'a script that runs eplab on workers must do so under `if __name__ == "__main__":`'

SCHEDULER_ENV = "EPLAB_SCHEDULER"
CONNECT_S = 10  # how long a scheduler has to answer
log = logging.getLogger(__name__)
ADDRESS = re.compile(r"(?P<scheme>[a-z]+)://(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9.-]+):(?P<port>\d{1,5})")
SCHEMES = ("tcp", "tls")
# what a tls:// client needs from dask's configuration (distributed.comm.tls, or DASK_DISTRIBUTED__COMM__TLS__...)
TLS_SETTINGS = ("ca-file", "client.cert")


def task_id(task) -> str:
    """The task and the code that computes it, in 24 hex digits."""
    return hashlib.sha256(f"{task.key()} {code_digest()}".encode()).hexdigest()[:24]


class TaskCache:
    """Finished tasks as JSON files named by the task's key and the code's digest (written
    whole, then renamed). `valid(value)` may refuse a cached value (its recording deleted)."""

    def __init__(self, directory: str | Path, valid: Callable[[dict], bool] = lambda value: True):
        self.dir = Path(directory) if directory else None
        self.valid = valid
        if self.dir is not None:
            try:
                self.dir.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise EplabError(f"cache {self.dir}: cannot create it ({e.strerror})") from None

    def path(self, task) -> Path | None:
        return None if self.dir is None else self.dir / f"{task_id(task)}.json"

    def get(self, task) -> dict[str, Any] | None:
        path = self.path(task)
        if path is None or not path.is_file():
            return None
        try:
            value = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            return None  # unreadable: run it again
        return value if self.valid(value) else None

    def put(self, task, value: dict[str, Any]) -> None:
        path = self.path(task)
        if path is None:
            return
        tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
        tmp.write_text(json.dumps(value))
        tmp.replace(path)


def scheduler_address(scheduler: str | None) -> str | None:
    """The scheduler to use: the one given, else $EPLAB_SCHEDULER, else None (a local cluster)."""
    scheduler = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if scheduler is None:
        return None
    if scheduler != scheduler.strip():
        raise EplabError(f"scheduler {shown(scheduler)} has stray whitespace")
    found = ADDRESS.fullmatch(scheduler)
    if found is None or found["scheme"] not in SCHEMES:
        raise EplabError(f"scheduler {shown(scheduler)} is not an address like tcp://HOST:PORT or tls://HOST:PORT")
    if not 1 <= int(found["port"]) <= 65535:
        raise EplabError(f"scheduler {scheduler}: port {found['port']} is outside 1..65535")
    if found["scheme"] == "tls":
        import dask.config

        missing = [k for k in TLS_SETTINGS if not dask.config.get(f"distributed.comm.tls.{k}", None)]
        if missing:
            names = ", ".join(f"distributed.comm.tls.{k}" for k in missing)
            raise EplabError(f"scheduler {scheduler}: a tls:// scheduler needs dask's TLS settings, missing: {names} "
                             "(in dask's configuration, or as DASK_DISTRIBUTED__COMM__TLS__... variables)")  # fmt: skip
    return scheduler


class _Setup:
    """Every worker, present or joining later: the client's own methods known by their names,
    and one thread for the compiled core (the parallelism is across tasks)."""

    name = "eplab"

    def __init__(self, methods: list):
        self.methods = methods

    def setup(self, worker) -> None:
        from eplab import engine
        from eplab.methods import register

        for method in self.methods:
            register(method)
        engine.set_threads(1)


@contextmanager
def _sigint_ignored():
    """Worker processes started meanwhile ignore SIGINT: Ctrl-C reaches the whole process
    group, and only this process decides what an interrupt stops."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextmanager
def cluster(workers: int, scheduler: str | None = None):
    """A dask client: of the scheduler at `scheduler`, or of a LocalCluster of `workers` processes."""
    from distributed import Client, LocalCluster
    from distributed.diagnostics.plugin import WorkerPlugin

    from eplab.methods import USER

    # dask's own log lines, CRITICAL ones included, stay out of stderr: its failures become eplab's one line
    quiet = logging.CRITICAL + 1
    for name in [n for n in logging.root.manager.loggerDict if n.split(".")[0] == "distributed"]:
        logging.getLogger(name).setLevel(quiet)
    if getattr(multiprocessing.current_process(), "_inheriting", False):  # multiprocessing's own test for it
        raise SystemExit(f"eplab: a worker process re-ran the script that starts the workers: {UNGUARDED}")
    with ExitStack() as stack:
        if scheduler is None:
            try:
                with _sigint_ignored():
                    local = stack.enter_context(LocalCluster(
                        n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address="127.0.0.1:0", silence_logs=quiet))  # fmt: skip
            except RuntimeError as e:
                script = getattr(sys.modules.get("__main__"), "__file__", None) or ""
                hint = f"; {UNGUARDED}" if script.endswith(".py") else ""
                raise ClusterError(f"the local dask workers did not start ({e}){hint}") from None
            client = stack.enter_context(Client(local))
            if importlib.util.find_spec("bokeh") is not None:  # the dashboard is on where bokeh is installed
                log.info("dask dashboard: %s", client.dashboard_link)
        else:
            try:
                client = stack.enter_context(Client(scheduler, timeout=CONNECT_S))
            except (OSError, TimeoutError) as e:
                raise ClusterError(f"scheduler {scheduler}: no answer within {CONNECT_S} s ({e})") from None
            except TypeError as e:  # distributed's word for TLS settings it cannot use
                if not scheduler.startswith("tls://"):
                    raise
                raise ClusterError(f"scheduler {scheduler}: dask's TLS settings do not work ({shown(str(e))})") from None
        plugin = type("EplabSetup", (_Setup, WorkerPlugin), {})(list(USER.values()))
        client.register_plugin(plugin, name="eplab")
        yield client


class _Called(Exception):
    """Raised in a report once the other of its pair has failed: the task stops there."""


def _run(function, task, topic: str, called: str | None = None, why: str = ""):
    """function(task, report) on a worker. A task of a pair (a task and its check) has the name
    of an event that the client sets when the other one fails: it then does not start, or stops
    at its next report (at most one look a second), and returns a failure that says why."""
    import time

    from distributed import get_worker
    from distributed.utils import sync

    worker = get_worker()
    # the scheduler's event extension asked over the worker's own connection: a distributed.Event
    # here would open a client on the worker, which a worker shut down mid-run leaves to die noisily
    off = (lambda: sync(worker.loop, worker.scheduler.event_is_set, name=called)) if called else None
    looked = [time.monotonic()]

    def report(fraction):
        worker.log_event(topic, (task.label, fraction))
        if off is not None and time.monotonic() - looked[0] > 1.0:
            looked[0] = time.monotonic()
            if off():
                raise _Called

    if off is not None and off():
        return _skipped(task, why)
    try:
        return function(task, report)
    except _Called:
        return _skipped(task, why)


def _failure(task, message: str) -> dict[str, Any]:
    return {"task": asdict(task), "error": message, "crashed": True}


def _skipped(task, why: str) -> dict[str, Any]:
    return {**_failure(task, f"not run: {why} failed"), "skipped": True}


def run_tasks(function, tasks: list, cache: TaskCache, *, workers: int, scheduler: str | None = None,
              progress=None, stop=None, keep=None, checks: dict | None = None) -> tuple[dict, str | None]:  # fmt: skip
    """Every task's result, from the cache or computed on the cluster, and why the run ended
    early if the cluster was lost (None otherwise). On stop, the running tasks are abandoned
    and the finished ones returned. checks: {task: the task that checks it}. Both run side by
    side; once one of the two has failed (a value with "error" set), the other does not start,
    or stops at its next report, and says so (not cached): a pair's point needs both. A failure
    from the cache calls the other off before it is submitted."""
    from concurrent.futures import CancelledError

    from distributed import Event, KilledWorker, wait

    progress = progress or (lambda label, fraction: None)
    keep = keep or (lambda task, value: value)
    done: dict = {}
    todo = []
    checks = checks or {}
    partner = {**checks, **{c: t for t, c in checks.items()}}  # each of a pair -> the other
    why = {**{t: "its check" for t in checks}, **{c: "the task it checks" for c in checks.values()}}
    for t in tasks:
        cached = cache.get(t)
        if cached is not None:
            done[t] = {**cached, "cached": True}
            progress(t.label, 1.0)
        else:
            todo.append(t)
    for t in [t for t in todo if t in partner and partner[t] in done and done[partner[t]].get("error") is not None]:
        todo.remove(t)
        done[t] = _skipped(t, why[t])
        progress(t.label, 1.0)
    if not todo:
        return done, None
    lost = None
    topic = f"eplab-progress-{uuid.uuid4().hex}"
    with cluster(min(workers, len(todo)), scheduler) as client:
        client.subscribe_topic(topic, lambda event: progress(*event[1]))
        order = sorted(todo, key=lambda t: -t.cost)
        # the event that calls a task of a pair off, named for this run and the task
        called = {t: f"{topic}-called-off-{task_id(t)}" for t in order if t in partner}
        futures = {client.submit(_run, function, t, topic, called.get(t), why.get(t, ""),
                                 key=f"{t.label} {task_id(t)}", priority=len(order) - i): t
                   for i, t in enumerate(order)}  # fmt: skip
        pending = set(futures)
        try:
            while pending and not (stop is not None and stop.is_set()):
                try:
                    finished, pending = wait(pending, timeout=0.5, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    continue
                for f in finished:
                    t = futures[f]
                    try:
                        value = f.result()
                    except KilledWorker:
                        value = _failure(t, "every worker that ran it died (killed, or out of memory)")
                    except Exception as e:  # a bug in one task fails that task, not the run
                        if f.status != "error":  # raised on its way back (the scheduler gone mid-gather), not by the task
                            raise
                        value = _failure(t, f"{type(e).__name__}: {e}")
                    else:
                        value = keep(t, value)
                    if not value.get("crashed"):
                        cache.put(t, value)
                    done[t] = value
                    progress(t.label, 1.0)
                    if value.get("error") is not None and partner.get(t) in called:
                        Event(called[partner[t]], client=client).set()
        except (CancelledError, OSError) as e:
            lost = f"lost the scheduler ({type(e).__name__}); {len(done)} of {len(tasks)} tasks finished and kept"
        if pending and lost is None:
            client.cancel(list(pending))  # a shared cluster stops running them
        if lost is None:  # no more progress events for this client, which is about to close
            client.unsubscribe_topic(topic)
    return done, lost
