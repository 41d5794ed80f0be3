"""Independent tasks run in worker processes, each finished one cached on disk.

A task is a frozen dataclass with a `label` (for progress), a `key()` (for the cache) and a
`cost` (the costliest run first, so the last to finish is a cheap one). The function is
called in a worker as function(task, report) with report(fraction) for progress; it returns
a JSON-ready dict, with "error" set when the task failed (cached like any result; a worker
that crashed is not, and its task runs again next time). Workers
are spawned processes with one numba thread each: the parallelism is across tasks, and a
cluster executor could run the same tasks.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict
from pathlib import Path
from typing import Any

from eplab.errors import EplabError

_QUEUE = None  # a worker's progress queue, set by _worker_init


def _worker_init(queue, user_methods) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what an interrupt stops
    import numba

    from eplab.methods import register

    for method in user_methods:  # the parent's own methods, known here by the same names
        register(method)

    numba.set_num_threads(1)
    global _QUEUE
    _QUEUE = queue


def _run(function, task) -> dict[str, Any]:
    return function(task, lambda fraction: _QUEUE.put((task.label, fraction)))


class TaskCache:
    """Finished tasks as JSON files named by the task's key (written whole, then renamed)."""

    def __init__(self, directory: str):
        self.dir = Path(directory) if directory else None
        if self.dir is not None:
            try:
                self.dir.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise EplabError(f"cache {self.dir}: cannot create it ({e.strerror})") from None

    def get(self, task) -> dict[str, Any] | None:
        path = self.dir / f"{task.key()}.json" if self.dir is not None else None
        if path is None or not path.is_file():
            return None
        try:
            return json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            return None  # unreadable: run it again

    def put(self, task, value: dict[str, Any]) -> None:
        if self.dir is None:
            return
        path = self.dir / f"{task.key()}.json"
        tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
        tmp.write_text(json.dumps(value))
        tmp.replace(path)


def run_tasks(function, tasks: list, workers: int, cache: TaskCache, progress=None, stop=None) -> dict:
    """Every task's result: from the cache, or computed in worker processes. On stop, the
    running tasks are abandoned and the finished ones returned."""
    progress = progress or (lambda label, fraction: None)
    done: dict = {}
    todo = []
    for t in tasks:
        cached = cache.get(t)
        if cached is not None:
            done[t] = {**cached, "cached": True}
            progress(t.label, 1.0)
        else:
            todo.append(t)
    if not todo:
        return done
    todo.sort(key=lambda t: -t.cost)
    context = multiprocessing.get_context("spawn")
    manager = context.Manager()
    queue = manager.Queue()
    from eplab.methods import USER

    pool = ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=context, initializer=_worker_init,
                               initargs=(queue, list(USER.values())))  # fmt: skip
    try:
        futures: dict[Future, Any] = {pool.submit(_run, function, t): t for t in todo}
        pending = set(futures)
        while pending and not (stop is not None and stop.is_set()):
            finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            while not queue.empty():
                progress(*queue.get_nowait())
            for f in finished:
                t = futures[f]
                try:
                    value = f.result()
                except Exception as e:  # noqa: BLE001  a crashed worker fails its task, not the run
                    value = {"task": asdict(t), "error": f"worker failed: {type(e).__name__}: {e}", "crashed": True}
                if not value.get("crashed"):  # a task's own failure is its result; a crash is tried again
                    cache.put(t, value)
                done[t] = value
                progress(t.label, 1.0)
    finally:
        if stop is not None and stop.is_set():
            for p in list((getattr(pool, "_processes", None) or {}).values()):
                p.terminate()  # abandon the running tasks at once
        pool.shutdown(wait=True, cancel_futures=True)
        manager.shutdown()
    return done
