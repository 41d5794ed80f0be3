"""Wall time of the whole default `deps-fit` (target: 15 minutes on 2 cores), measured in one run.

    python benchmarks/bench_deps_fit.py [--speedup]

Runs `eplab run deps-fit --json` with an empty task cache (kernels compiled beforehand, so the
time is the measurement's), prints the total, the per-task wall seconds by resonance (each
task is the measurement at dt and at dt/2), and the time of a resumed run that finds every
task in its cache. With --speedup it also times a smaller fit (4:1 and 3:1) with one worker
and with two and prints their ratio. The machine is named at the top.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_core import machine

TARGET_S = 15 * 60


def fit(out: Path, *sets: str) -> tuple[dict, float]:
    args = [sys.executable, "-m", "eplab", "run", "deps-fit", "--json", "--out", str(out), "--set",
            f"cache={out / 'cache'}", *[a for s in sets for a in ("--set", s)]]  # fmt: skip
    t0 = time.perf_counter()
    p = subprocess.run(args, check=False, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        sys.exit(f"deps-fit failed: {p.stderr.strip()}")
    return json.loads(p.stdout), wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speedup", action="store_true", help="also time 1 worker against 2 on 4:1 and 3:1")
    args = ap.parse_args()
    print(f"# deps-fit benchmark on {machine()}")
    # every degree's kernels compiled (or loaded) outside the timing: one point per resonance
    first = fit(Path(tempfile.mkdtemp()), "eps=[0.3]")[1]
    print(f"one point per resonance first (compiles every model on an empty kernel cache): {first:.1f} s wall")
    out = Path(tempfile.mkdtemp())
    summary, wall = fit(out)
    print(f"\ndefault deps-fit, empty cache: {wall:.0f} s wall ({wall / TARGET_S:.2f} of the 15 min target)")
    for name, r in summary["resonances"].items():
        times = [p["wall_s"] for p in r["points"]]
        exp = "-" if r["exponent"] is None else f"{r['exponent']:.4f} +- {r['stderr']:.4f}"
        print(f"  {name}: {len(times)} points ({len(r['failures'])} failed), task s: "
              f"{' '.join(f'{t:.0f}' for t in times)}, sum {sum(times):.0f}; exponent {exp} (analytic {r['analytic']:g})")
    _, resumed = fit(out)
    print(f"resumed from the cache: {resumed:.1f} s wall ({wall / resumed:.0f}x faster)")
    if args.speedup:
        small = ("resonances=4:1,3:1",)
        one = fit(Path(tempfile.mkdtemp()), *small, "workers=1")[1]
        two = fit(Path(tempfile.mkdtemp()), *small, "workers=2")[1]
        print(f"4:1 and 3:1: 1 worker {one:.0f} s, 2 workers {two:.0f} s: speedup {one / two:.2f}")


if __name__ == "__main__":
    main()
