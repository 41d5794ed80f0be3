"""A composition as written-out code against the same composition as a flow table, measured in one run.

    python benchmarks/bench_flow_table.py [--repeat 7]

eplab writes each composition out as straight-line code (eplab.kernels). The alternative is
one compiled loop that reads the method's flows from a table (part, fraction) at run time:
nothing to compile per method, at the price of one branch per flow. This prints SI's cost
per step both ways, for one orbit and for a block of orbits, and the ratio. Medians over
--repeat runs on this machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).parent))
from bench_core import machine

from eplab import flows, kernels
from eplab.methods import METHODS
from eplab.model import Model, Resonance

PARTS = {"H1": 0, "H2": 1, "H3": 2}


def table(method) -> tuple[np.ndarray, np.ndarray]:
    """(part, fraction) of every flow; for a rotation, its row of the shear table in place of its fraction."""
    parts = np.array([PARTS[p] for p, _ in method.flows], dtype=np.int64)
    row = np.cumsum(parts == 2) - 1
    fractions = np.array([row[i] if parts[i] == 2 else a for i, (_, a) in enumerate(method.flows)], dtype=float)
    return parts, fractions


def interpreters(kick, coupling):
    @njit(nogil=True, fastmath={"contract"})
    def orbit(s, n, h, parts, fractions, trig, c):
        for _ in range(n):
            for k in range(parts.size):
                if parts[k] == 0:
                    s = flows.kick_flow(kick, fractions[k] * h, s, c)
                elif parts[k] == 1:
                    s = flows.coupling_flow(coupling, fractions[k] * h, s, c)
                else:
                    s = flows.rotation_flow(trig, int(fractions[k]), s)
        return s

    @njit(nogil=True, fastmath={"contract"})
    def block(Z, Phi, P_z, P_phi, n, h, parts, fractions, trig, c):
        for _ in range(n):
            for k in range(parts.size):
                if parts[k] == 0:
                    flows.kick_block(kick, fractions[k] * h, Z, Phi, P_z, P_phi, c)
                elif parts[k] == 1:
                    flows.coupling_block(coupling, fractions[k] * h, Z, Phi, P_z, P_phi, c)
                else:
                    flows.rotation_block(trig, int(fractions[k]), Z, Phi, P_z, P_phi)

    return orbit, block


def written_out(step, block):
    @njit(nogil=True, fastmath={"contract"})
    def orbit(s, n, h, trig, c):
        for _ in range(n):
            s = step(s, h, trig, c)
        return s

    @njit(nogil=True, fastmath={"contract"})
    def blocks(Z, Phi, P_z, P_phi, n, h, trig, c):
        for _ in range(n):
            block(Z, Phi, P_z, P_phi, h, trig, c)

    return orbit, blocks


def median_ns(call, steps: int, orbits: int, repeat: int) -> float:
    call(10)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        call(steps)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / (steps * orbits) * 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    model = Model(Resonance.parse("4:1"), 0.05, 5)
    si = METHODS["si"]
    module, c, h = kernels.method_module(model.structure, si), model.coefficients, 0.05
    trig = flows.rotation_table(module.rotations, h, model.frequencies)
    parts, fractions = table(si)
    table_orbit, table_block = interpreters(model.kernels.kick, model.kernels.coupling)
    code_orbit, code_block = written_out(module.step, module.block)
    x0 = tuple(model.on_h2_surface(5.0, 0.0, 1.55, 0.0))
    X = np.array([model.in_section(5.0, phi, 0.0) for phi in np.linspace(0.3, 2.9, 20)])
    assert np.allclose(code_orbit(x0, 100, h, trig, c), table_orbit(x0, 100, h, parts, fractions, trig, c), atol=1e-13)
    print(f"# SI on 4:1, degree 5, dt = {h}: written out against a flow table ({machine()}; median of {args.repeat})")
    print(f"{'':<24} {'written out':>12} {'flow table':>12} {'ratio':>7}")
    one = [median_ns(lambda n: code_orbit(x0, n, h, trig, c), 1_000_000, 1, args.repeat),
           median_ns(lambda n: table_orbit(x0, n, h, parts, fractions, trig, c), 1_000_000, 1, args.repeat)]  # fmt: skip
    print(f"{'one orbit, ns/step':<24} {one[0]:>12.1f} {one[1]:>12.1f} {one[1] / one[0]:>7.2f}")
    for size in (10, 20, 100):
        arrays = lambda: [X[:size, q].copy() if size <= 20 else np.resize(X[:, q], size) for q in range(4)]
        a, b = arrays(), arrays()
        ns = [median_ns(lambda n: code_block(*a, n, h, trig, c), 100_000, size, args.repeat),
              median_ns(lambda n: table_block(*b, n, h, parts, fractions, trig, c), 100_000, size, args.repeat)]  # fmt: skip
        label = f"block of {size}, ns/orbit-step"
        print(f"{label:<24} {ns[0]:>12.1f} {ns[1]:>12.1f} {ns[1] / ns[0]:>7.2f}")


if __name__ == "__main__":
    main()
