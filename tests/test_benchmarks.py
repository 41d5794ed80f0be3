"""Every benchmark runs, in its short mode, so that a change cannot break one unseen. The
numbers they print are measurements (docs/performance.md), not checked here; what is checked
is that each runs to its end and prints the rows it promises."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).parent.parent / "benchmarks"
# each benchmark in its short mode, and a line its output must hold
SHORT = {
    "bench_core.py": (["--short", "--repeat", "1"], "section-4-1, si, 200 orbits"),
    "bench_compile.py": (["--short"], "taylor at order 20"),
    "bench_flow_table.py": (["--short", "--repeat", "1"], "block of 100, ns per orbit-step"),
    "bench_peers.py": (["--short"], "a batch of 64 orbits at tolerance 1e-12"),
    "bench_deps_fit.py": (["--short"], "default deps-fit"),
    "bench_long_energy.py": (["--short"], "aba864"),
}


def test_every_benchmark_is_listed_here():
    assert sorted(p.name for p in BENCHMARKS.glob("bench_*.py")) == sorted(SHORT)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SHORT))
def test_the_benchmark_runs_in_its_short_mode(name, tmp_path):
    args, promised = SHORT[name]
    done = subprocess.run([sys.executable, str(BENCHMARKS / name), *args], capture_output=True, text=True, timeout=900,
                          check=False, cwd=tmp_path, env={**os.environ, "MPLBACKEND": "Agg"})  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert promised in done.stdout, done.stdout[-2000:]
