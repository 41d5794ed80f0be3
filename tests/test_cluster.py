"""Tasks on real dask clusters: a LocalCluster of worker processes over TCP on 127.0.0.1, and
a `dask scheduler` with two `dask worker` processes; faults made by killing real processes."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from distributed import Client
from helpers import eplab, eplab_process, start
from rerun.chunk import RrdReader

from eplab.tasks import TaskCache, run_tasks

pytestmark = pytest.mark.slow

DASK = str(Path(sys.executable).parent / "dask")
# tasks of 2-4 s each: the paper's dt (dt/2 = 0.025 for the check), a short layer
FIT = ["run", "deps-fit", "--set", "resonances=4:1", "--set", "fit_points=3", "--dt", "0.05", "--set", "layer_t=100",
       "--json"]  # fmt: skip


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def scheduler(tmp_path):
    """A `dask scheduler` and two `dask worker` processes (one thread each) on 127.0.0.1."""
    address = f"tcp://127.0.0.1:{free_port()}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                               "--no-dashboard"], **quiet)]  # fmt: skip
    procs += [subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
                               **quiet) for _ in range(2)]  # fmt: skip
    with Client(address, timeout=60) as client:
        client.wait_for_workers(2, timeout=60)
    yield address, procs[0]
    for p in procs:
        p.kill()
        p.wait()


def numbers(summary: dict) -> dict:
    """The fit's measured numbers, without its clocks."""
    untimed = lambda v: {k: untimed(x) for k, x in v.items() if k != "wall_s"} if isinstance(v, dict) else (
        [untimed(x) for x in v] if isinstance(v, list) else v)  # fmt: skip
    return untimed(summary["resonances"])


@pytest.fixture(scope="module")
def local_fit(tmp_path_factory):
    """deps-fit of 4:1 at two eps on the default local cluster (two worker processes)."""
    out = tmp_path_factory.mktemp("local")
    p = eplab(*FIT, "--set", "eps=[0.05,0.04]", "--set", "cache=", "--set", "workers=2", "--out", str(out))
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_a_scheduler_elsewhere_gives_the_local_numbers_bit_for_bit(local_fit, scheduler, tmp_path):
    address, _ = scheduler
    p = eplab(*FIT, "--set", "eps=[0.05,0.04]", "--set", "cache=", "--scheduler", address, "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    remote = json.loads(p.stdout)
    assert remote["finished"] == remote["tasks"] == 4
    assert numbers(remote) == numbers(local_fit)
    assert len(remote["resonances"]["4:1"]["points"]) == 2


def test_a_worker_killed_mid_task_costs_only_that_task(local_fit, scheduler, tmp_path):
    address, _ = scheduler
    cache = tmp_path / "cache"
    p = start(*FIT, "--set", "eps=[0.05,0.04]", "--set", f"cache={cache}", "--scheduler", address,
              "--out", str(tmp_path))  # fmt: skip
    with Client(address, timeout=30) as client:
        deadline = time.monotonic() + 120
        busy = {}
        while not busy and time.monotonic() < deadline:
            busy = {w: keys for w, keys in client.processing().items() if keys}
            time.sleep(0.05)
        assert busy, "no task ever ran"
        worker = next(iter(busy))
        pid = client.run(os.getpid, workers=[worker])[worker]
        time.sleep(0.5)  # well inside the task (each takes seconds)
        os.kill(pid, signal.SIGKILL)
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0 and "Traceback" not in err, err
    summary = json.loads(out)
    assert summary["finished"] == summary["tasks"] == 4 and len(list(cache.glob("*.json"))) == 4
    assert numbers(summary) == numbers(local_fit)  # run again elsewhere, counted once


def test_a_scheduler_gone_mid_run_keeps_the_finished_tasks(scheduler, tmp_path):
    address, scheduler_process = scheduler
    cache = tmp_path / "cache"
    p = start(*FIT, "--set", "eps=[0.05,0.04,0.03]", "--set", f"cache={cache}", "--scheduler", address,
              "--out", str(tmp_path))  # fmt: skip
    deadline = time.monotonic() + 120
    while not list(cache.glob("*.json")) and time.monotonic() < deadline:
        time.sleep(0.05)
    scheduler_process.kill()
    out, err = p.communicate(timeout=120)
    assert p.returncode == 4, err
    assert "Traceback" not in err and "lost the scheduler" in err.strip().splitlines()[-1], err
    summary = json.loads(out)
    kept = len(list(cache.glob("*.json")))
    failures = [f for r in summary["resonances"].values() for f in r["failures"]]
    assert summary["status"] == "partial" and 1 <= summary["finished"] == kept < 6, failures
    assert [r.application_id for r in RrdReader(summary["recording"]).recordings()] == ["eplab"]


def test_scheduler_addresses_that_are_not_one_or_answer_nothing(tmp_path):
    p = eplab(*FIT, "--scheduler", "banana", "--out", str(tmp_path))
    assert p.returncode == 2 and p.stderr.strip() == ("eplab: error: scheduler 'banana' is not an address like "
                                                      "tcp://HOST:PORT or tls://HOST:PORT")
    p = eplab(*FIT, "--set", "eps=[0.05]", "--set", "cache=", "--scheduler", f"tcp://127.0.0.1:{free_port()}",
              "--out", str(tmp_path))  # fmt: skip
    assert p.returncode == 4 and "no answer within" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert list(tmp_path.glob("*.rrd")) == []
    p = eplab("run", "energy-drift", "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path))
    assert p.returncode == 2 and "a scheduler is for deps-fit and sweeps" in p.stderr


def test_a_sweep_on_a_scheduler_elsewhere_gives_the_local_numbers(scheduler, tmp_path):
    address, _ = scheduler
    args = ["sweep", "energy-drift", "--grid", "dt=0.1,0.05", "--methods", "si,rk4", "--set", "t_end=100.0", "--json"]
    local = eplab(*args, "--out", str(tmp_path / "local"))
    remote = eplab(*args, "--scheduler", address, "--out", str(tmp_path / "remote"))
    assert local.returncode == remote.returncode == 0, local.stderr + remote.stderr
    here, there = (json.loads(p.stdout)["points"] for p in (local, remote))
    assert [p["methods"] for p in here] == [p["methods"] for p in there]
    assert all(Path(p["recording"]).parent == tmp_path / "remote" for p in there)  # written by the client


def test_a_script_that_starts_workers_unguarded_is_told_why_they_fail(tmp_path):
    """Each local worker imports the main script again: a script that calls eplab at its top
    level gets, in place of dask's traceback from every worker, one line from each worker and
    an error in the script that says where the call must go."""
    script = tmp_path / "fit.py"
    script.write_text(f'import eplab\neplab.run("deps-fit", resonances=["4:1"], eps=[0.6], cache={str(tmp_path)!r})\n')
    p = subprocess.run([sys.executable, str(script)], check=False, capture_output=True, text=True, timeout=300,
                       cwd=tmp_path)
    assert p.returncode == 1
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith("eplab.errors.ClusterError: the local dask workers did not start"), last
    assert last.endswith('must do so under `if __name__ == "__main__":`'), last
    told = [line for line in p.stderr.splitlines() if line.startswith("eplab: a worker process re-ran the script")]
    assert 1 <= len(told) <= 2 and p.stderr.count("Traceback") == 1, p.stderr


def test_a_result_lost_with_the_scheduler_is_not_counted_as_a_failed_task(scheduler):
    """The scheduler killed as the first result arrives: the next ones, finished on their workers
    but not yet gathered, end the run as lost, none of them as a task that failed."""
    address, scheduler_process = scheduler

    @dataclass(frozen=True)
    class Sleep:
        until: float
        label: str
        cost: float = 1.0

        def key(self) -> str:
            return self.label

    def sleep_until(task, report) -> dict:
        time.sleep(max(0.0, task.until - time.time()))
        return {"pad": "x" * 10**7}  # 10 MB: a gather that takes a while

    def kill_at_first(task, value):
        scheduler_process.kill()
        return value

    until = time.time() + 5
    tasks = [Sleep(until, f"task {i}") for i in range(4)]
    done, lost = run_tasks(sleep_until, tasks, TaskCache(""), workers=2, scheduler=address, keep=kill_at_first)
    assert lost is not None and "lost the scheduler" in lost
    assert 1 <= len(done) < 4 and not any(v.get("crashed") for v in done.values()), done


@pytest.fixture
def tls_scheduler(tmp_path):
    """A `dask scheduler` and a `dask worker` speaking TLS on 127.0.0.1, with certificates of a
    test CA (trustme), and the client's settings as dask reads them from the environment."""
    trustme = pytest.importorskip("trustme")
    ca = trustme.CA()
    ca.cert_pem.write_to_path(tmp_path / "ca.pem")
    ca.issue_cert("127.0.0.1").private_key_and_cert_chain_pem.write_to_path(tmp_path / "server.pem")
    ca.issue_cert("eplab").private_key_and_cert_chain_pem.write_to_path(tmp_path / "client.pem")
    tls = ["--tls-ca-file", str(tmp_path / "ca.pem"), "--tls-cert", str(tmp_path / "server.pem"),
           "--tls-key", str(tmp_path / "server.pem")]  # fmt: skip
    port = free_port()
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [subprocess.Popen([DASK, "scheduler", "--protocol", "tls", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard", *tls], **quiet)]  # fmt: skip
    procs.append(subprocess.Popen([DASK, "worker", f"tls://127.0.0.1:{port}", "--nthreads", "1", "--no-dashboard",
                                   "--host", "127.0.0.1", *tls], **quiet))  # fmt: skip
    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TLS__CA_FILE": str(tmp_path / "ca.pem"),
           "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT": str(tmp_path / "client.pem")}  # fmt: skip
    yield f"tls://127.0.0.1:{port}", env
    for p in procs:
        p.kill()
        p.wait()


def test_a_tls_scheduler_runs_the_sweep_with_dasks_own_tls_settings(tls_scheduler, tmp_path):
    address, env = tls_scheduler
    args = ["sweep", "energy-drift", "--grid", "dt=0.1,0.05", "--methods", "si", "--set", "t_end=100.0", "--json"]
    local = eplab(*args, "--out", str(tmp_path / "local"))
    remote = eplab_process(*args, "--scheduler", address, "--out", str(tmp_path / "remote"), env=env)
    assert local.returncode == remote.returncode == 0, remote.stderr
    here, there = (json.loads(p.stdout)["points"] for p in (local, remote))
    assert [p["methods"]["si"]["max_abs_energy_error"] for p in here] == [
        p["methods"]["si"]["max_abs_energy_error"] for p in there]
    # without the settings: one line naming what is missing, before any wait
    bare = {k: v for k, v in env.items() if not k.startswith("DASK_DISTRIBUTED__COMM__TLS")}
    p = eplab_process(*args, "--scheduler", address, "--out", str(tmp_path / "bare"), env=bare)
    assert p.returncode == 2 and "missing: distributed.comm.tls.ca-file" in p.stderr and len(p.stderr.splitlines()) == 1


def test_the_check_of_a_failed_task_is_called_off_and_the_other_way_round(scheduler, tmp_path):
    # A fails after 2 s, while its check (costliest, so first in line) has started: a minute of
    # work reported every 0.1 s, which stops at the next look after A's failure. B's check runs.
    # (The task and its function are defined here, so that dask sends them by value.)
    address, _ = scheduler

    @dataclass(frozen=True)
    class Pair:
        label: str
        fails: bool
        sleep: float
        cost: float = 1.0

        def key(self) -> str:
            return self.label

    def pair_task(task, report) -> dict:
        if task.fails:
            time.sleep(2.0)
            return {"task": task.label, "error": "it failed"}
        for k in range(round(task.sleep * 10)):
            time.sleep(0.1)
            report(k / (task.sleep * 10))
        return {"task": task.label, "error": None}

    a, a_check = Pair("a", True, 0.0), Pair("a at dt/2", False, 60.0, cost=3.0)
    b, b_check = Pair("b", False, 0.5), Pair("b at dt/2", False, 0.5, cost=2.0)
    checks = {a: a_check, b: b_check}
    for cached in (False, True):  # computed, then with a's failure from the cache
        t0 = time.perf_counter()
        done, lost = run_tasks(pair_task, [a, a_check, b, b_check], TaskCache(str(tmp_path)), workers=2,
                               scheduler=address, checks=checks)  # fmt: skip
        assert time.perf_counter() - t0 < 20 and lost is None
        assert done[a]["error"] == "it failed" and bool(done[a].get("cached")) == cached
        assert done[a_check]["error"] == "not run: the task it checks failed" and done[a_check]["skipped"]
        assert done[b_check]["error"] is None and done[b]["error"] is None
    # and the other way round: a check that fails calls its task off, whose point is lost with it
    c, c_check = Pair("c", False, 60.0, cost=3.0), Pair("c at dt/2", True, 0.0)
    for cached in (False, True):
        t0 = time.perf_counter()
        done, lost = run_tasks(pair_task, [c, c_check], TaskCache(str(tmp_path)), workers=2, scheduler=address,
                               checks={c: c_check})  # fmt: skip
        assert time.perf_counter() - t0 < 20 and lost is None
        assert done[c_check]["error"] == "it failed" and bool(done[c_check].get("cached")) == cached
        assert done[c]["error"] == "not run: its check failed" and done[c]["skipped"]
