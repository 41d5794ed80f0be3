"""eplab against its peers on one problem, at matched accuracy, measured in one run.

    python benchmarks/bench_peers.py [--t-end 1000] [--repeat 3] [--skip-cold] [--short]

The problem: the 4:1 resonance (eps = 0.05, H2 = 5), truncated at degree 5, to t_end, from the
energy-drift start (phi(0) = 1.55) and from the normal mode. Every run is measured against the
reference of the work-precision study: on the energy-drift orbit Taylor's method in mpmath at
--reference-digits (34: good to 1e-20 and more, where long double's is good to 6e-15 on this
orbit, which amplifies its rounding near t = 600), the exact solution on the normal mode; their
own errors are printed. Peers:

- scipy's solve_ivp(DOP853): the work-precision study's baseline, given eplab's compiled
  vector field (what a Python user would reach for, at its fastest);
- heyoka (Taylor's method, LLVM-compiled; the strongest integrator for smooth polynomial
  systems), on the same polynomial vector field built from eplab's sympy Hamiltonian, at
  tolerances 1e-6 to 1e-16, and in its batch mode;
- pyhamsys (splitting integrators in Python) with its BM4 and ABA864, given eplab's own
  compiled exact flows as its chi and chi* maps: the same methods as eplab's bm4 and aba864
  (their errors agree, a check of both), stepped by pyhamsys's Python loop.

Then a batch: 64 orbits near the energy-drift start to t_end at tolerance 1e-12, eplab's Taylor
method in its SIMD lanes against heyoka's batch mode, per orbit and on one core. And, unless
--skip-cold, the first Taylor run in a fresh process with empty caches (its compile) and again
with the caches full.

A peer that is not installed is said so and skipped (pip install heyoka pyhamsys). Wall
times are medians of --repeat runs of the integration alone (compiling, building and
observing the energy are outside the clock). At matched accuracy means: each method's cost
interpolated log-log between its two measured runs that bracket the accuracy.
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import sympy as sp

sys.path.insert(0, str(Path(__file__).parent))
from bench_core import machine

from eplab import codegen, orbits, recipes
from eplab import hamiltonian as symbolic
from eplab.methods import get_method
from eplab.studies.base import model_of

ENERGY_TARGETS = (1e-6, 1e-8, 1e-10, 1e-12, 1e-13, 1e-14)
FINAL_TARGETS = (1e-4, 1e-6, 1e-8, 1e-10, 1e-11, 1e-12, 1e-13, 1e-14)
METHODS = ["si", "yoshida8", "bm4", "sabac4", "sabac8", "aba864", "aba1064", "bm6", "plf764", "extrap8", "extrap12", "rk78",
           "dop853", "taylor"]  # fmt: skip
DTS = [0.4, 0.2, 0.1, 0.05, 0.025, 0.0125]
TOLERANCES = [1e-6, 1e-8, 1e-10, 1e-12, 1e-14, 1e-15, 1e-16]


def wall_at(runs: list[dict], measure: str, target: float) -> float | None:
    """The wall time at which a method reaches `target`: the cheapest of its measured runs that
    reach it and of the log-log interpolations between runs on either side of it (None if no
    run reaches it). A curve that flattens at round-off is not monotone, hence the cheapest."""
    pts = sorted((r[measure], r["wall_s"]) for r in runs if r.get(measure, 0) > 0)
    found = [w for e, w in pts if e <= target]
    for (e0, w0), (e1, w1) in itertools.pairwise(pts):
        if e0 <= target <= e1 and e0 < e1:
            f = (math.log(target) - math.log(e1)) / (math.log(e0) - math.log(e1))
            found.append(math.exp(math.log(w1) + f * (math.log(w0) - math.log(w1))))
    return min(found, default=None)


def timed(run, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def heyoka_system(model):
    """The model's polynomial vector field as heyoka's (variables, expression) pairs."""
    import heyoka as hy

    wz, wp = model.frequencies
    H = symbolic.truncated_hamiltonian(model.degree).subs({symbolic.w_z: wz, symbolic.w_phi: wp, symbolic.eps: model.eps})
    variables = hy.make_vars("Z", "Phi", "P_z", "P_phi")

    def polynomial(f):  # monomials as products: heyoka's pow(x, 2.0) has a Taylor series singular at x = 0
        out = hy.expression(0.0)
        for powers, c in sp.Poly(f, *symbolic.STATE).terms():
            term = hy.expression(float(c))
            for v, k in zip(variables, powers):
                for _ in range(k):
                    term = term * v
            out = out + term
        return out

    S = symbolic.STATE
    field = [sp.diff(H, S[2]), sp.diff(H, S[3]), -sp.diff(H, S[0]), -sp.diff(H, S[1])]
    return list(zip(variables, map(polynomial, field)))


def heyoka_runs(model, x0, t_end, ref, repeat) -> list[dict] | str:
    try:
        import heyoka as hy
    except ImportError:
        return "not installed (pip install heyoka)"
    system = heyoka_system(model)
    h0 = float(model.energy(x0)[0])
    runs = []
    for tol in TOLERANCES:
        ta = hy.taylor_adaptive(system, [float(v) for v in x0], tol=tol)

        def again(ta=ta):
            ta.time = 0.0
            ta.state[:] = x0
            return ta.propagate_until(t_end)

        wall = timed(again, repeat)
        steps = again()[3]
        final = float(np.abs(ta.state - ref).max())
        ta.time, ta.state[:] = 0.0, x0
        worst = 0.0
        while ta.time < t_end:  # observed: the energy after every step
            ta.step(max_delta_t=t_end - ta.time)
            worst = max(worst, abs(float(model.energy(ta.state)[0]) - h0))
        runs.append({"method": "heyoka", "value": tol, "steps": steps, "wall_s": wall, "final_error": final,
                     "energy_error": worst})  # fmt: skip
    return runs


def pyhamsys_runs(model, x0, t_end, ref, dts, repeat) -> list[dict] | str:
    try:
        from pyhamsys import Parameters, solve_ivp_symp
    except ImportError:
        return "not installed (pip install pyhamsys)"
    system = model.system
    library = codegen.library(system, get_method("si"), "orbits")  # the compositions' library: its exact flows
    c = library.coefficients(system.values)
    tables = {}

    def flowed(order, h, y):
        """y through the flows of the parts in `order`, each for time h: one step of the compositions' library."""
        if (order, h) not in tables:
            rows = np.array([(library.parts[p], 1.0) for p in order], dtype=orbits.FLOW)
            tables[order, h] = np.zeros(len(rows), dtype=orbits.table_row(2))
            library.call("flow_table", tables[order, h], rows, len(rows), h, c)
        s = np.array(y, dtype=float)
        library.call("step", s, h, tables[order, h], len(tables[order, h]), c)
        return s

    # chi(h) = exp(h X_n) ... exp(h X_1) with X_1, X_2, X_3 the flows of H^3, H^2, H^1: eplab's
    # chi (eplab.methods.base), so that both step the same method; chi* the reverse
    chi = lambda h, t, y: flowed(("H3", "H2", "H1"), h, y)
    chi_star = lambda h, t, y: flowed(("H1", "H2", "H3"), h, y)
    h0 = float(model.energy(x0)[0])
    runs = []
    for solver in ("BM4", "ABA864"):
        for dt in dts:
            params = Parameters(step=dt, solver=solver, display=False)
            solve = lambda p=params: solve_ivp_symp(chi, chi_star, (0.0, t_end), np.array(x0), t_eval=[0.0, t_end], params=p)
            wall = timed(solve, repeat)
            worst = [0.0]
            observe = lambda t, y, worst=worst: worst.__setitem__(0, max(worst[0], abs(float(model.energy(y)[0]) - h0)))
            sol = solve_ivp_symp(chi, chi_star, (0.0, t_end), np.array(x0), t_eval=[0.0, t_end], params=params,
                                 command=observe)  # fmt: skip
            runs.append({"method": f"pyhamsys {solver}", "value": dt, "steps": round(t_end / dt), "wall_s": wall,
                         "final_error": float(np.abs(sol.y[:, -1] - ref).max()), "energy_error": worst[0]})  # fmt: skip
    return runs


def by_method(runs: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in runs:
        out.setdefault(r["method"], []).append(r)
    return out


def comparison(title, curves, measure, targets, ours, theirs) -> None:
    """At each target: the best of `ours` against each of `theirs`, as wall-time ratios."""
    print(f"\n## {title}")
    print(f"{'target':>8}  {'eplab best':<24} {'wall ms':>9}  " + "  ".join(f"{p:>22}" for p in theirs))
    for target in targets:
        mine = {m: wall_at(curves[m], measure, target) for m in ours if m in curves}
        mine = {m: v for m, v in mine.items() if v is not None}
        if not mine:
            print(f"{target:8.0e}  no eplab method reached it")
            continue
        best = min(mine, key=mine.get)
        cells = []
        for peer in theirs:
            v = wall_at(curves.get(peer, []), measure, target)
            cells.append(f"{'-':>22}" if v is None else f"{v * 1e3:9.3g} ms = {v / mine[best]:6.3g}x")
        print(f"{target:8.0e}  {best:<24} {mine[best] * 1e3:9.3g}  " + "  ".join(cells))


def batch(model, t_end: float, repeat: int) -> None:
    """64 orbits to t_end at tolerance 1e-12: eplab's Taylor lanes against heyoka's batch mode."""
    from eplab import engine as core
    from eplab.engine import Engine

    print("\n## a batch of 64 orbits at tolerance 1e-12 (ms an orbit, one core)")
    X = np.array([model.on_surface(5.0, 0.0, phi, 0.0, "H2") for phi in np.linspace(1.53, 1.57, 64)])
    engine = Engine(model.system, get_method("taylor"))
    threads = core.threads()
    core.set_threads(1)
    engine.integrate(X[:2], 1.0, rtol=1e-12, atol=1e-12, watch="none")  # compiled outside the clock
    lanes = timed(lambda: engine.integrate(X, t_end, rtol=1e-12, atol=1e-12, watch="none"), repeat) / 64
    alone = timed(lambda: [engine.integrate(X[i : i + 1], t_end, rtol=1e-12, atol=1e-12, watch="none") for i in range(8)],
                  repeat) / 8  # fmt: skip
    core.set_threads(threads)
    both = timed(lambda: engine.integrate(X, t_end, rtol=1e-12, atol=1e-12, watch="none"), repeat) / 64
    print(f"  eplab taylor, one orbit at a time: {alone * 1e3:.3g}; in lanes of {orbits.LANES}: {lanes * 1e3:.3g} "
          f"({alone / lanes:.2f}x); in lanes on {threads} cores: {both * 1e3:.3g} wall")  # fmt: skip
    try:
        import heyoka as hy
    except ImportError:
        print("  heyoka: not installed (pip install heyoka)")
        return
    system = heyoka_system(model)
    ta = hy.taylor_adaptive(system, [float(v) for v in X[0]], tol=1e-12)

    def scalar():
        for x in X[:8]:
            ta.time, ta.state[:] = 0.0, x
            ta.propagate_until(t_end)

    print(f"  heyoka one orbit at a time: {timed(scalar, repeat) / 8 * 1e3:.3g}")
    for size in (4, 8):
        tb = hy.taylor_adaptive_batch(system, np.ascontiguousarray(X[:size].T), tol=1e-12)

        def batched(tb=tb, size=size):
            for b in range(0, 64, size):
                tb.set_time(np.zeros(size))
                tb.state[:] = X[b : b + size].T
                tb.propagate_until(t_end)

        wall = timed(batched, repeat) / 64
        print(f"  heyoka batch of {size}: {wall * 1e3:.3g} (eplab's lanes {wall / lanes:.2f}x as fast)")


COLD = """
import time, numpy as np
from eplab import recipes
from eplab.studies.base import model_of
from eplab.engine import Engine
from eplab.methods import get_method
model = model_of(recipes.resolve(recipes.load("work-precision"), {}))
x0 = model.on_surface(5.0, 0.0, 1.55, 0.0, "H2")
t0 = time.perf_counter()
Engine(model.system, get_method("taylor")).integrate(x0[None], 10.0, rtol=1e-12, atol=1e-12)
print(time.perf_counter() - t0)
"""


def first_run() -> None:
    """The first Taylor run (tolerance 1e-12, t = 10) in a fresh process: with empty caches,
    then with the caches it filled."""
    import os
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "EPLAB_CACHE_DIR": f"{cache}/eplab"}
        walls = [float(subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True,
                                      check=True).stdout) for _ in range(2)]  # fmt: skip
    print(f"\n## the first Taylor run in a fresh process: {walls[0]:.1f} s with empty caches (its compile), "
          f"{walls[1]:.2f} s with them full")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-end", type=float, default=1000.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-cold", action="store_true", help="leave out the first run with empty caches")
    ap.add_argument("--short", action="store_true", help="t_end 10, one repeat, the reference in long double, no "
                    "first run: does it still run?")  # fmt: skip
    ap.add_argument("--reference-digits", type=int, default=34,
                    help="the energy-drift reference in mpmath at these digits (minutes); 0: in long double (seconds)")  # fmt: skip
    args = ap.parse_args()
    if args.short:
        args.t_end, args.repeat, args.reference_digits, args.skip_cold = 10.0, 1, 0, True
    print(f"# eplab against its peers: {machine()}")
    recipe = recipes.load("work-precision")
    params = recipes.resolve(recipe, {"t_end": args.t_end, "repeats": args.repeat, "methods": METHODS, "dts": DTS,
                                      "tolerances": TOLERANCES[:-1], "scipy_tolerances": [1e-6, 1e-8, 1e-10, 1e-12],
                                      "reference_digits": args.reference_digits,
                                      "reference_tol": 10.0 ** -(args.reference_digits - 4) if args.reference_digits else 1e-20})  # fmt: skip
    result = recipe.study.run(params)
    model = model_of(params)
    for name, orbit in result.report["orbits"].items():
        compare(name, orbit, model, params, args)
    batch(model, args.t_end, args.repeat)
    if not args.skip_cold:
        first_run()


def compare(name: str, orbit: dict, model, params, args) -> None:
    """Every run on one orbit, then the comparisons at matched accuracy."""
    ref = orbit["reference"]
    print(f"\n# {name}: 4:1, eps = 0.05, degree 5, t_end = {args.t_end:g}; reference {ref['how']}, its error "
          f"{ref['error']:.1e}" + (f" ({ref['error_how']}), rk78 at 1e-15 {ref['rk78_difference']:.1e} off it"
                                   if "error_how" in ref else ""))  # fmt: skip
    x0, ref_state = np.array(orbit["x0"]), np.array(ref["state"])
    runs = [r for r in orbit["runs"] if "failed" not in r]
    peers = {"heyoka": heyoka_runs(model, x0, args.t_end, ref_state, args.repeat),
             "pyhamsys": pyhamsys_runs(model, x0, args.t_end, ref_state, [0.1, 0.05, 0.025], args.repeat)}  # fmt: skip
    for peer, got in peers.items():
        if isinstance(got, str):
            print(f"{peer}: {got}; its rows are skipped")
        else:
            runs += got
    curves = by_method(runs)
    print("\n## every run (wall: median of the integration alone)")
    print(f"{'method':<16} {'setting':>8} {'steps':>8} {'wall ms':>9} {'final error':>12} {'max |dH|':>10}")
    for r in runs:
        print(f"{r['method']:<16} {r['value']:>8.3g} {r['steps']:>8} {r['wall_s'] * 1e3:>9.3g} "
              f"{r['final_error']:>12.2e} {r['energy_error']:>10.2e}")  # fmt: skip
    ours = [m for m in params["methods"] if m != "dop853"]
    print("\n## rk78 against scipy DOP853 at the same final-state error")
    for target in FINAL_TARGETS:
        a, b = wall_at(curves["rk78"], "final_error", target), wall_at(curves["dop853"], "final_error", target)
        if a is not None and b is not None:
            print(f"  {target:8.0e}: rk78 {a * 1e3:.3g} ms, dop853 {b * 1e3:.3g} ms: {b / a:.0f}x")
    theirs = ["heyoka", "dop853", "pyhamsys BM4", "pyhamsys ABA864"]
    comparison("max |H - H(0)|: eplab's best against the peers (x: the peer's wall over eplab's best)", curves,
               "energy_error", ENERGY_TARGETS, ours, theirs)  # fmt: skip
    comparison("final-state error: the same", curves, "final_error", FINAL_TARGETS, ours, theirs)
    print("\n## the same methods, eplab's loop against pyhamsys's (BM4, ABA864; final-state error)")
    for mine, peer in (("bm4", "pyhamsys BM4"), ("aba864", "pyhamsys ABA864")):
        for r in curves.get(peer, []):
            ours_ = next((x for x in curves.get(mine, []) if x["value"] == r["value"]), None)
            if ours_ is not None:
                print(f"  {mine} dt = {r['value']:g}: final error eplab {ours_['final_error']:.3e}, pyhamsys "
                      f"{r['final_error']:.3e}; wall {r['wall_s'] / ours_['wall_s']:.0f}x eplab's")  # fmt: skip


if __name__ == "__main__":
    main()
