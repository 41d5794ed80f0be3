"""Speed of the compiled integrators and of the paper's studies, measured in one run.

    python benchmarks/bench_core.py [--repeat 5]

Prints ns/step per method on the 4:1 degree-5 model (pure stepping, and with the energy
probe a study uses), each study's CPU seconds per method next to the paper's, orbit-steps
per second of section ensembles and the 4:1 section figure's wall time, and the wall time
of `eplab run energy-drift --dt 0.05` end to end with a warm and a cold kernel cache.
Medians over --repeat runs; the machine is named at the top, since absolute numbers mean
little elsewhere (ratios travel better).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numba
import numpy as np

from eplab import recipes
from eplab.integrate import Probe, integrate, integrate_ensemble
from eplab.methods import METHODS
from eplab.model import Model, Resonance
from eplab.studies import energy_drift, error_vs_time

TARGET_NS = {"si": 65, "rk4": 30, "rk78": 200}


def machine() -> str:
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as info:
            cpu = next((line.split(":", 1)[1].strip() for line in info if line.startswith("model name")), cpu)
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}, Python {platform.python_version()}"


def ns_per_step(repeat: int) -> None:
    model = Model(Resonance.parse("4:1"), 0.05, 5)
    x0 = model.on_h2_surface(5.0, 0.0, 1.55, 0.0)
    print(f"\n## ns per step, 4:1, degree 5, eps = 0.05 (median of {repeat})")
    print(f"{'method':<8} {'steps':>9} {'stepping':>9} {'+energy':>9} {'target':>7}")
    for name, kw in (("si", {"dt": 0.05}), ("strang", {"dt": 0.05}), ("rk4", {"dt": 0.05}),
                     ("rk78", {"rtol": 1e-14, "atol": 1e-14})):  # fmt: skip
        method = METHODS[name]
        t_end = 1e5 if name != "rk78" else 4e4
        row = []
        for observable in ("none", "energy"):
            integrate(model, method, x0, 10.0, probe=Probe(observable), **kw)  # compile outside the timing
            times = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                tr = integrate(model, method, x0, t_end, probe=Probe(observable), **kw)
                times.append(time.perf_counter() - t0)
            row.append(statistics.median(times) / tr.steps * 1e9)
        target = TARGET_NS.get(name, "")
        print(f"{name:<8} {tr.steps:>9} {row[0]:>9.1f} {row[1]:>9.1f} {target!s:>7}")


def studies(repeat: int) -> None:
    print("\n## The paper's studies at full length (t = 1e5): CPU seconds per method, eplab vs the paper")
    cases = (("error-vs-time", {}, error_vs_time.PAPER_CPU_S[0.025]),
             ("energy-drift", {"dt": 0.01}, energy_drift.PAPER_CPU_S[0.01]),
             ("energy-drift", {"dt": 0.05}, energy_drift.PAPER_CPU_S[0.05]))  # fmt: skip
    for name, overrides, paper in cases:
        recipe = recipes.load(name)
        params = recipes.resolve(recipe, overrides)
        runs, walls = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            runs.append(recipe.study.run(params))
            walls.append(time.perf_counter() - t0)
        print(f"{name} {overrides or ''}: wall {statistics.median(walls):.2f} s (2 threads)")
        for m in params["methods"]:
            cpu = statistics.median(r.trajectories[m][0].cpu_s for r in runs)
            ref = paper.get(m)
            ratio = f"{ref / cpu:8.0f}x faster than the paper's {ref} s" if ref else ""
            print(f"  {m:<6} {cpu:7.3f} s CPU  {ratio}")


def sections(repeat: int) -> None:
    print("\n## Poincare sections: ensembles of orbits, parallel over orbits (2 threads)")
    model = Model(Resonance.parse("4:1"), 0.05, 5)
    X0 = np.array([model.in_section(5.0, phi, 0.0) for phi in np.linspace(0.3, 2.9, 20)])
    for observable, section, what in (("none", False, "stepping"), ("none", True, "section"),
                                      ("energy", True, "section + energy")):  # fmt: skip
        probe = Probe(observable, bins=100, tail=0.0, section=section)
        for name, kw in (("si", {"dt": 0.05}), ("rk78", {"rtol": 1e-14, "atol": 1e-14})):
            integrate_ensemble(model, METHODS[name], X0[:2], 10.0, probe=probe, **kw)  # compile outside the timing
            walls = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                orbits = integrate_ensemble(model, METHODS[name], X0, 5e3, probe=probe, **kw)
                walls.append(time.perf_counter() - t0)
            steps = sum(tr.steps for tr in orbits)
            wall = statistics.median(walls)
            print(f"  {name:<5} {what:<16}: 20 orbits to t = 5e3 in "
                  f"{wall:.2f} s wall, {steps / wall:.3g} orbit-steps/s, {2 * wall / steps * 1e9:.1f} ns per "
                  f"orbit-step per core (target for si: 15)")
    for section in (False, True):
        probe = Probe("none", bins=1, tail=0.0, section=section)
        numba.set_num_threads(1)  # the whole ensemble as one block on one core
        try:
            integrate_ensemble(model, METHODS["si"], X0, 10.0, dt=0.05, probe=probe)
            walls = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                orbits = integrate_ensemble(model, METHODS["si"], X0, 5e3, dt=0.05, probe=probe)
                walls.append(time.perf_counter() - t0)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        steps = sum(tr.steps for tr in orbits)
        print(f"  si    {'section' if section else 'stepping':<16}: on one core, 20 orbits in one block: "
              f"{statistics.median(walls) / steps * 1e9:.1f} ns per orbit-step (target 15)")
    recipe = recipes.load("section-4-1")
    params = recipes.resolve(recipe, {"methods": "si,rk78"})
    recipe.study.run(params)
    t0 = time.perf_counter()
    recipe.study.run(params)
    print(f"  the 4:1 section figure (section-4-1, si and rk78): {time.perf_counter() - t0:.2f} s wall (target 3; "
          f"the paper: {energy_drift_paper_section()} s CPU)")


def energy_drift_paper_section() -> str:
    from eplab.studies.poincare_section import PAPER_CPU_S

    return " + ".join(f"{m} {v}" for m, v in PAPER_CPU_S.items())


def end_to_end(repeat: int) -> None:
    print("\n## `eplab run energy-drift --dt 0.05`, wall seconds end to end (target <= 15)")
    with tempfile.TemporaryDirectory() as out, tempfile.TemporaryDirectory() as cold:
        cmd = [sys.executable, "-m", "eplab", "run", "energy-drift", "--dt", "0.05", "--out", out, "--json"]

        def timed(env):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, env=env)
            return time.perf_counter() - t0

        first = timed({**os.environ, "EPLAB_CACHE_DIR": cold})
        warm = statistics.median(timed(os.environ) for _ in range(repeat))
        print(f"first run, empty kernel cache (compiles): {first:.1f} s")
        print(f"warm cache, median of {repeat}:            {warm:.1f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print(f"# eplab core benchmark on {machine()}")
    ns_per_step(args.repeat)
    studies(max(1, args.repeat // 2))
    sections(max(1, args.repeat // 2))
    end_to_end(max(1, args.repeat // 2))


if __name__ == "__main__":
    main()
