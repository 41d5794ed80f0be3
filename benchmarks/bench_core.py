"""Speed of the compiled integrators and of the paper's studies, measured in one run.

    python benchmarks/bench_core.py [--repeat 5] [--only tangents ...] [--short]

Prints ns/step per method on the 4:1 degree-5 model
(pure stepping, and with the energy probe a study uses), each study's CPU seconds per method
next to the paper's, orbit-steps per second of section ensembles and the 4:1 section
figure's wall time, section-4-1's ensemble on one core, the section map's returns, SI with its tangent vector against the plain ensemble and the default
chaos map's wall time, and the wall time of `eplab run` end to end with a cold and a warm
kernel cache (energy-drift, section-4-1, section-3-1).
Medians over --repeat runs; the machine is named at the top, since absolute numbers mean
little elsewhere (ratios travel better).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from eplab import engine, recipes
from eplab.integration import Probe, integrate, integrate_ensemble
from eplab.methods import METHODS
from eplab.pendulum import Model, Resonance
from eplab.studies import energy_drift, error_vs_time

TARGET_NS = {"si": 75, "rk4": 30, "rk78": 160}
SHORT = False  # --short: every part at a small size, to show it still runs (CI's slow tier)


def scaled(n, short):
    """n, or in the short mode the smaller size given beside it."""
    return short if SHORT else n


def machine() -> str:
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as info:
            cpu = next((line.split(":", 1)[1].strip() for line in info if line.startswith("model name")), cpu)
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}, Python {platform.python_version()}"


def _spin(n: int) -> None:
    while n:
        n -= 1


def parallel_capacity(repeat: int) -> float:
    """How many cores' worth two busy processes get now: 2 on an idle 2-core machine, less
    where the host shares its cores (per-core figures on two cores read against this)."""
    ratios = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        _spin(5_000_000)
        one = time.perf_counter() - t0
        pool = [multiprocessing.Process(target=_spin, args=(5_000_000,)) for _ in range(2)]
        t0 = time.perf_counter()
        for p in pool:
            p.start()
        for p in pool:
            p.join()
        ratios.append(2 * one / (time.perf_counter() - t0))
    return statistics.median(ratios)


def ns_per_step(repeat: int) -> None:
    model = Model(Resonance.parse("4:1"), 0.05, 5)
    x0 = model.on_h2_surface(5.0, 0.0, 1.55, 0.0)
    print(f"\n## ns per step, 4:1, degree 5, eps = 0.05 (median of {repeat})")
    print(f"{'method':<8} {'steps':>9} {'stepping':>9} {'+energy':>9} {'target':>7}")
    for name, kw in (("si", {"dt": 0.05}), ("strang", {"dt": 0.05}), ("rk4", {"dt": 0.05}),
                     ("rk78", {"rtol": 1e-14, "atol": 1e-14})):  # fmt: skip
        method = METHODS[name]
        t_end = scaled(1e5 if name != "rk78" else 4e4, 100.0)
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
        params = recipes.resolve(recipe, {**overrides, **({"t_end": 1e3} if SHORT else {})})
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
        # long enough (about 0.2 s) that the calls' own cost does not count
        for name, t_end, kw in (("si", scaled(5e4, 100.0), {"dt": 0.05}),
                                ("rk78", scaled(5e3, 10.0), {"rtol": 1e-14, "atol": 1e-14})):  # fmt: skip
            integrate_ensemble(model, METHODS[name], X0[:2], 10.0, probe=probe, **kw)  # compile outside the timing
            walls = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                orbits = integrate_ensemble(model, METHODS[name], X0, t_end, probe=probe, **kw)
                walls.append(time.perf_counter() - t0)
            steps = sum(tr.steps for tr in orbits)
            wall = statistics.median(walls)
            print(f"  {name:<5} {what:<16}: 20 orbits to t = {t_end:.0e} in "
                  f"{wall:.2f} s wall, {steps / wall:.3g} orbit-steps/s, {2 * wall / steps * 1e9:.1f} ns per "
                  f"orbit-step per core (target for si: 12)")
    for section in (False, True):
        probe = Probe("none", bins=1, tail=0.0, section=section)
        cores = engine.threads()
        engine.set_threads(1)  # the whole ensemble as one block on one core
        try:
            integrate_ensemble(model, METHODS["si"], X0, 10.0, dt=0.05, probe=probe)
            walls = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                orbits = integrate_ensemble(model, METHODS["si"], X0, scaled(5e4, 100.0), dt=0.05, probe=probe)
                walls.append(time.perf_counter() - t0)
        finally:
            engine.set_threads(cores)
        steps = sum(tr.steps for tr in orbits)
        print(f"  si    {'section' if section else 'stepping':<16}: on one core, 20 orbits in one block: "
              f"{statistics.median(walls) / steps * 1e9:.1f} ns per orbit-step (target {25 if section else 10})")
    recipe = recipes.load("section-4-1")
    params = recipes.resolve(recipe, {"methods": "si,rk78", **({"t_end": 100.0} if SHORT else {})})
    recipe.study.run(params)
    t0 = time.perf_counter()
    recipe.study.run(params)
    print(f"  the 4:1 section figure (section-4-1, si and rk78): {time.perf_counter() - t0:.2f} s wall (target 3; "
          f"the paper: {energy_drift_paper_section()} s CPU)")
    section_ensemble(repeat)


def section_ensemble(repeat: int) -> None:
    """`eplab run section-4-1 --methods si --set orbits=200 --t-end 20000` on one core: SI with
    the crossing search and the energy watch, the study's own orbit_steps_per_s (target 1.64e7,
    as before the engine of 1ee5155 slowed it 3.5-4.6 times)."""
    recipe = recipes.load("section-4-1")
    params = recipes.resolve(recipe, {"methods": "si", "orbits": 200, "t_end": scaled(20000.0, 200.0)})
    cores = engine.threads()
    engine.set_threads(1)
    try:
        recipe.study.run(params)  # loaded outside the timing
        rates = [recipe.study.run(params).metrics["si"]["orbit_steps_per_s"] for _ in range(repeat)]
    finally:
        engine.set_threads(cores)
    print(f"  section-4-1, si, 200 orbits to t = {params['t_end']:g} on one core: {statistics.median(rates):.3g} "
          "orbit-steps/s (target 1.64e7)")


def section_map(repeat: int) -> None:
    print("\n## The section map P: returns of n orbits, on every core")
    from eplab.analysis.section_map import SectionMap

    for resonance, eps, dt in (("4:1", 0.05, 0.05), ("6:1", 0.082085, 0.025)):
        model = Model(Resonance.parse(resonance), eps, Resonance.parse(resonance).degree)
        P = SectionMap(model, METHODS["si"], dt, 5.0)
        P.compile()
        returns = round(scaled(2e5, 2e3) * dt * model.frequencies[0] / (2 * np.pi))  # 2e5 steps an orbit
        steps = returns * 2 * np.pi / model.frequencies[0] / dt
        for n in (2, 10, 40):
            xy = np.column_stack([np.linspace(0.9, 1.1, n), np.zeros(n)])
            P.advance(P.lift(xy), 10)  # what this ensemble calls, loaded outside the timing
            walls = []
            for _ in range(repeat):
                X = P.lift(xy)
                t0 = time.perf_counter()
                P.advance(X, returns)
                walls.append(time.perf_counter() - t0)
            ns = statistics.median(walls) / (steps * n) * 1e9
            print(f"  si {resonance} (degree {model.degree}), {n:2d} orbits: {ns:5.1f} ns per orbit-step (wall)")


def tangents(repeat: int) -> None:
    print("\n## Tangent vectors: SI with its tangent map and MEGNO/FLI, beside the plain block ensemble")
    from eplab.analysis.chaos import TangentRun
    from eplab.recipes import load, resolve
    from eplab.studies.base import model_of
    from eplab.studies.chaos_map import grid_points

    model = Model(Resonance.parse("4:1"), 0.05, 5)
    for n, steps in ((20, scaled(50_000, 200)), (scaled(2048, 64), scaled(5_000, 50))):  # per-run costs do not count
        X0 = np.array([model.in_section(5.0, phi, 0.0, "H") for phi in np.linspace(0.3, 2.9, n)])
        cores = engine.threads()
        for threads in (1, cores):
            engine.set_threads(threads)
            try:
                TangentRun(model, METHODS["si"], X0[:2], 0.05).advance(0.1)  # compile outside the timing
                integrate_ensemble(model, METHODS["si"], X0[:2], 0.1, dt=0.05, probe=Probe("none", bins=1, tail=0.0))
                walls, plain = [], []
                for _ in range(repeat):
                    run = TangentRun(model, METHODS["si"], X0, 0.05)
                    t0 = time.perf_counter()
                    run.advance(steps * 0.05)
                    walls.append(time.perf_counter() - t0)
                    t0 = time.perf_counter()
                    integrate_ensemble(model, METHODS["si"], X0, steps * 0.05, dt=0.05, probe=Probe("none", bins=1, tail=0.0))
                    plain.append(time.perf_counter() - t0)
            finally:
                engine.set_threads(cores)
            tangent, bare = (statistics.median(w) * threads / (n * steps) * 1e9 for w in (walls, plain))
            print(f"  si  {n:>5} orbits on {threads} core(s): with tangent {tangent:5.1f}, plain {bare:5.1f} "
                  f"ns per orbit-step and core (ratio {tangent / bare:.2f}; target with tangent: 30)")
    params = resolve(load("chaos-map"), {"grid": [4, 4], "t_end": 20.0} if SHORT else {})
    xy, _ = grid_points(model_of(params), params)
    t0 = time.perf_counter()
    load("chaos-map").study.run(params)
    print(f"  the default chaos map ({len(xy)} points, t = {params['t_end']:g}, with its chain): "
          f"{time.perf_counter() - t0:.1f} s wall (target 40)")


def energy_drift_paper_section() -> str:
    from eplab.studies.poincare_section import PAPER_CPU_S

    return " + ".join(f"{m} {v}" for m, v in PAPER_CPU_S.items())


def timed(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    return time.perf_counter() - t0


def end_to_end(repeat: int) -> None:
    print("\n## `eplab run`, wall seconds end to end: an empty kernel cache, then warm (median)")
    print(f"{'command':<32} {'cold':>6} {'warm':>6} {'cold - warm':>12}  targets: cold, warm")
    targets = {"energy-drift --dt 0.05": "5, 1.5", "section-4-1": "8", "section-3-1": ""}
    for args in (["energy-drift", "--dt", "0.05"], ["section-4-1"], ["section-3-1"]):
        with tempfile.TemporaryDirectory() as out, tempfile.TemporaryDirectory() as cold:
            cmd = [sys.executable, "-m", "eplab", "run", *args, "--out", out, "--json", *(["--t-end", "100"] * SHORT)]
            env = dict(os.environ)

            first = timed(cmd, {**env, "EPLAB_CACHE_DIR": cold})
            warm = statistics.median(timed(cmd, {**env, "EPLAB_CACHE_DIR": cold})
                                     for _ in range(repeat if args[0] == "energy-drift" else 1))  # fmt: skip
        label = " ".join(args)
        print(f"{label:<32} {first:>6.1f} {warm:>6.1f} {first - warm:>12.1f}  {targets[label]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parts = {"steps": ns_per_step, "studies": studies, "sections": sections, "section-map": section_map,
             "tangents": tangents, "end-to-end": end_to_end}  # fmt: skip
    parser.add_argument("--only", choices=list(parts), action="append", help="these parts only (repeatable)")
    parser.add_argument("--short", action="store_true", help="every part at a small size: does it still run?")
    args = parser.parse_args()
    global SHORT
    SHORT = args.short
    print(f"# eplab core benchmark on {machine()}")
    print(f"two busy processes get {parallel_capacity(args.repeat):.2f} cores' worth now (2.00: two free cores)")
    for name in args.only or parts:
        parts[name](args.repeat if name == "steps" else max(1, args.repeat // 2))


if __name__ == "__main__":
    main()
