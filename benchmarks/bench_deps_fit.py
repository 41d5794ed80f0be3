"""deps-fit and sweeps on the dask cluster, measured in one run:

    python benchmarks/bench_deps_fit.py [--quick] [--only overhead|sweep|fit] [--workers 2 1] [--short]

- the scheduler's overhead per task: 200 tasks that do nothing, through eplab.tasks on a
  LocalCluster of 2 workers (the cluster's start timed apart);
- a sweep of 16 energy-drift points at t = 1e4 (si, rk4, rk78): wall with 1 and 2 workers;
- the whole default deps-fit from an empty task cache with 1 and 2 workers: wall, the task
  sum, the costliest task (each (resonance, eps) is two tasks, dt and dt/2; before the split
  the pair was one task), and what N machines would give: max(task sum / N, costliest task).
  --quick fits 4:1 and 3:1 only; --short runs every part at a small size (10 empty tasks, 2
  sweep points to t = 100, 4:1 at one eps on 2 workers), to show it still runs.

Kernels are compiled beforehand, so the times are the work's. The machine, and how many
cores' worth two busy processes get on it now, are printed first.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_core import machine, parallel_capacity

from eplab.tasks import TaskCache, run_tasks

SWEEP_DT = "0.1,0.08,0.05,0.04,0.025,0.02,0.016,0.0125,0.01,0.008,0.00625,0.005,0.004,0.003125,0.0025,0.002"


@dataclass(frozen=True)
class Nothing:
    index: int
    cost: float = 1.0

    @property
    def label(self) -> str:
        return f"nothing {self.index}"

    def key(self) -> str:
        return str(self.index)


def nothing(task: Nothing, report) -> dict:
    return {"index": task.index}


def eplab(*args: str) -> tuple[dict, float]:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "eplab", *args, "--json"], check=False, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        sys.exit(f"eplab {' '.join(args)} failed: {p.stderr.strip()}")
    return json.loads(p.stdout), wall


def overhead(n: int) -> None:
    t0 = time.perf_counter()
    run_tasks(nothing, [Nothing(0)], TaskCache(""), workers=2)
    start = time.perf_counter() - t0
    t0 = time.perf_counter()
    results, _ = run_tasks(nothing, [Nothing(i) for i in range(n)], TaskCache(""), workers=2)
    wall = time.perf_counter() - t0
    assert len(results) == n
    print(f"scheduler: a LocalCluster of 2 workers starts, runs one task and stops in {start:.2f} s; "
          f"{n} empty tasks take {wall:.2f} s: {1e3 * (wall - start) / n:.1f} ms per task beyond the start")


def sweep(short: bool) -> None:
    eplab("run", "energy-drift", "--set", "t_end=10.0", "--out", tempfile.mkdtemp())  # compile its methods
    grid, t_end = ("0.1,0.05", "100") if short else (SWEEP_DT, "1e4")
    walls = {}
    for workers in (1, 2):
        out = tempfile.mkdtemp()
        _, walls[workers] = eplab("sweep", "energy-drift", "--grid", f"dt={grid}", "--set", f"t_end={t_end}",
                                  "--workers", str(workers), "--out", out)  # fmt: skip
    print(f"sweep of {len(grid.split(','))} energy-drift points (si, rk4, rk78) to t = {t_end}: 1 worker "
          f"{walls[1]:.1f} s, 2 workers {walls[2]:.1f} s wall: speedup {walls[1] / walls[2]:.2f}")


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def fit(quick: bool, workers_list: tuple[int, ...], short: bool = False) -> None:
    sets = ["--set", "resonances=4:1,3:1"] if quick else []
    if short:
        sets = ["--set", "resonances=4:1", "--set", "eps=[0.3]"]
    eplab("run", "deps-fit", *sets, "--set", "eps=[0.3]", "--set", "cache=", "--out", tempfile.mkdtemp())  # compile
    for workers in workers_list:
        out = tempfile.mkdtemp()
        before = load()
        summary, wall = eplab("run", "deps-fit", *sets, "--set", f"workers={workers}", "--set", f"cache={out}/cache",
                              "--out", out)  # fmt: skip
        tasks = summary["task_wall_s"]
        total = sum(tasks.values())
        label, top = max(tasks.items(), key=lambda kv: kv[1])
        pairs: dict[str, float] = {}
        for name, s in tasks.items():
            point = name.rsplit(" dt=", 1)[0]
            pairs[point] = pairs.get(point, 0.0) + s
        pair, pair_s = max(pairs.items(), key=lambda kv: kv[1])
        print(f"\ndefault deps-fit ({'4:1, 3:1' if quick else 'every resonance'}), {workers} worker(s), empty cache: "
              f"{wall:.0f} s wall; {len(tasks)} tasks summing to {total:.0f} s; load average (1/5/15 min) "
              f"{before} before, {load()} after")  # fmt: skip
        print(f"  costliest task {label}: {top:.0f} s (as one task with its dt/2 check, before the split: {pair} "
              f"{pair_s:.0f} s)")
        print("  N machines of this kind would take about: " + ", ".join(
            f"N={n}: {max(total / n, top):.0f} s" for n in (1, 2, 4, 8, 16)))  # fmt: skip
        for name, r in summary["resonances"].items():
            exp = "-" if r["exponent"] is None else f"{r['exponent']:.4f} +- {r['stderr']:.4f}"
            print(f"  {name}: {len(r['points'])} points, {len(r['failures'])} failed; exponent {exp}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="deps-fit of 4:1 and 3:1 only")
    ap.add_argument("--only", choices=["overhead", "sweep", "fit"], help="one part")
    ap.add_argument("--workers", type=int, nargs="+", default=[2, 1], help="the fit's worker counts (default 2 1)")
    ap.add_argument("--short", action="store_true", help="every part at a small size: does it still run?")
    args = ap.parse_args()
    print(f"# cluster benchmark on {machine()}; two busy processes get {parallel_capacity(3):.2f} cores' worth; "
          f"load average (1/5/15 min) {load()}")
    if args.only in (None, "overhead"):
        overhead(10 if args.short else 200)
    if args.only in (None, "sweep"):
        sweep(args.short)
    if args.only in (None, "fit"):
        fit(args.quick, (2,) if args.short else tuple(args.workers), args.short)


if __name__ == "__main__":
    main()
