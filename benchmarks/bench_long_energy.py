"""Long-time energy behaviour: a splitting's energy error stays bounded; Taylor's method's and an
extrapolated splitting's grow. Measured in one run, side by side.

    python benchmarks/bench_long_energy.py [--t-end 100000] [--bins 5] [--short]

The energy-drift orbit of the 4:1 resonance (eps = 0.05, truncated at degree 5), to t_end, by
methods of about the same accuracy at t = 1000: Taylor's method at 1e-13 and 1e-15, extrap8 at
dt = 0.1, and the splittings aba864 at dt = 0.05 and bm6 at dt = 0.05. The energy is watched at
every step and its largest |H - H(0)| printed per time bin (bins of equal length), with the wall
time of the observed run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_core import machine

from eplab import recipes
from eplab.engine import Engine
from eplab.methods import get_method
from eplab.studies.base import model_of

RUNS = (("taylor", {"rtol": 1e-13, "atol": 1e-13}), ("taylor", {"rtol": 1e-15, "atol": 1e-15}), ("extrap8", {"dt": 0.1}),
        ("aba864", {"dt": 0.05}), ("bm6", {"dt": 0.05}))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-end", type=float, default=1e5)
    ap.add_argument("--bins", type=int, default=5)
    ap.add_argument("--short", action="store_true", help="t_end 100 in 2 bins: does it still run?")
    args = ap.parse_args()
    if args.short:
        args.t_end, args.bins = 100.0, 2
    print(f"# long-time energy: {machine()}")
    model = model_of(recipes.resolve(recipes.load("work-precision"), {}))
    x0 = model.on_surface(5.0, 0.0, 1.55, 0.0, "H2")
    edges = np.linspace(0, args.t_end, args.bins + 1)
    print(f"energy-drift orbit, 4:1, eps = 0.05, to t = {args.t_end:g}; max |H - H(0)| in each bin up to t =")
    print(f"{'method':<10} {'setting':<12} " + " ".join(f"{e:>9.3g}" for e in edges[1:]) + f" {'wall s':>8}")
    for name, options in RUNS:
        engine = Engine(model.system, get_method(name))
        engine.integrate(x0[None], 1.0, bins=1, **options)  # compiled outside the clock
        t0 = time.perf_counter()
        run = engine.integrate(x0[None], args.t_end, bins=args.bins, **options)
        wall = time.perf_counter() - t0
        worst = np.nanmax(np.abs(run.envelope[0]), axis=1)
        setting = f"dt={options['dt']:g}" if "dt" in options else f"tol={options['rtol']:g}"
        print(f"{name:<10} {setting:<12} " + " ".join(f"{w:9.2e}" for w in worst) + f" {wall:8.2f}")


if __name__ == "__main__":
    main()
