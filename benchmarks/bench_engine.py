"""The engine of systems given by their Hamiltonian against the elastic pendulum's own kernels,
on the same Hamiltonian (4:1, degree 5, eps = 0.05), measured side by side in one run.

    python benchmarks/bench_engine.py [--repeat 5]

Prints, for SI and RK4, ns per step of one orbit (no probe, and with the energy watched every
step), ns per orbit-step of an ensemble of 2048 orbits on one core and on every core, and the
cold first-call time of each (a fresh process with empty kernel caches), with the ratio of the
generic engine to the pendulum's kernels beside each. Medians over --repeat runs; the machine
is named at the top.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numba
import numpy as np
from bench_core import machine

import eplab
from eplab import hamiltonian as ham
from eplab.engine import Engine
from eplab.integration import Probe, integrate_ensemble
from eplab.methods import METHODS
from eplab.pendulum import Model, Resonance

MODEL = Model(Resonance(4, 1), 0.05, 5)
SYSTEM = eplab.model(ham.truncated_hamiltonian(5), list(ham.STATE[:2]), list(ham.STATE[2:]), name="elastic-pendulum",
                     parameters={"omega_z": 4.0, "omega_phi": 1.0, "epsilon": 0.05})  # fmt: skip
X0 = MODEL.on_h2_surface(5.0, 0.0, 1.55, 0.0)
COLD = """
import sys, time
t0 = time.perf_counter()
import eplab
from eplab import hamiltonian as ham
from eplab.pendulum import Model, Resonance
which, method = sys.argv[1:]
model = Model(Resonance(4, 1), 0.05, 5)
if which == "system":
    model = eplab.model(ham.truncated_hamiltonian(5), list(ham.STATE[:2]), list(ham.STATE[2:]),
                        parameters={"omega_z": 4.0, "omega_phi": 1.0, "epsilon": 0.05})
x0 = Model(Resonance(4, 1), 0.05, 5).on_h2_surface(5.0, 0.0, 1.55, 0.0)
eplab.integrate(method, x0, 1.0, dt=0.05, model=model)
print(time.perf_counter() - t0)
"""


def median(f, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def one_orbit(method, steps: int, watch: bool, repeat: int) -> tuple[float, float]:
    """ns per step of one orbit: the pendulum's kernels, the engine."""
    m = METHODS[method]
    t_end = steps * 0.01
    probe = Probe("energy" if watch else "none", bins=1, tail=0.0)
    own = lambda: integrate_ensemble(MODEL, m, X0[None, :], t_end, dt=0.01, probe=probe)
    engine = Engine(SYSTEM, m)
    generic = lambda: engine.integrate(X0[None, :], t_end, dt=0.01, watch=watch)
    own(), generic()  # compiled outside the clock
    return tuple(1e9 * median(f, repeat) / steps for f in (own, generic))


def ensemble(method, orbits: int, steps: int, threads: int, repeat: int) -> tuple[float, float]:
    """ns per orbit-step of an ensemble on `threads` cores."""
    m = METHODS[method]
    rng = np.random.default_rng(1)
    X = np.array([MODEL.on_h2_surface(5.0, 0.0, phi, 0.0) for phi in rng.uniform(0.5, 2.5, orbits)])
    t_end = steps * 0.01
    own = lambda: integrate_ensemble(MODEL, m, X, t_end, dt=0.01, probe=Probe("none", bins=1, tail=0.0))
    engine = Engine(SYSTEM, m)
    generic = lambda: engine.integrate(X, t_end, dt=0.01, watch=False)
    before = numba.get_num_threads()
    numba.set_num_threads(threads)  # the pendulum's parallel loops and the engine's threads alike
    try:
        own(), generic()
        return tuple(1e9 * median(f, repeat) / (orbits * steps) for f in (own, generic))
    finally:
        numba.set_num_threads(before)


def cold(which: str, method: str) -> float:
    """Seconds from a fresh process's start to the end of its first integration, empty caches."""
    with tempfile.TemporaryDirectory() as folder:
        env = {**os.environ, "EPLAB_CACHE_DIR": folder, "NUMBA_CACHE_DIR": folder}
        out = subprocess.run([sys.executable, "-c", COLD, which, method], capture_output=True, text=True, env=env,
                             check=True)  # fmt: skip
        return float(out.stdout.split()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print(f"machine: {machine()}; numba threads: {numba.config.NUMBA_NUM_THREADS}")
    print(f"{'':<36} {'pendulum':>10} {'engine':>10} {'ratio':>7}")
    rows = []
    for method in ("si", "rk4"):
        for watch in (False, True):
            rows.append((f"{method} one orbit, {'energy watched' if watch else 'no probe'} (ns/step)",
                         *one_orbit(method, 200_000, watch, args.repeat)))  # fmt: skip
        for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
            rows.append((f"{method} 2048 orbits, {threads} core(s) (ns/orbit-step)",
                         *ensemble(method, 2048, 500, threads, args.repeat)))  # fmt: skip
        rows.append((f"{method} cold first run (s)", cold("pendulum", method), cold("system", method)))
    for label, own, generic in rows:
        print(f"{label:<36} {own:>10.4g} {generic:>10.4g} {generic / own:>7.2f}")


if __name__ == "__main__":
    main()
