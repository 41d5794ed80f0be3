"""A composition read from a flow table against the same composition written out, in one run.

    python benchmarks/bench_flow_table.py [--repeat 7]

eplab runs every composition with one compiled loop that reads the method's flows from a
table at run time (the `step` of a system's module, eplab.codegen): nothing compiles per method, at the price
of a branch per flow. The alternative writes each method out as straight-line code, one
call per flow, compiled per method. This prints SI's cost per step both ways, on one orbit
and on blocks of orbits, and the ratio. Medians over --repeat runs on this machine.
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
import sympy as sp
from bench_core import machine

from eplab import codegen, orbits
from eplab.methods import METHODS
from eplab.pendulum import Model, Resonance


def moved(system) -> dict[int, list[int]]:
    """The coordinates each part's flow changes (a block stores back only those, as the
    system's step_block does): all for a rotation, those of the part's field for a shear."""
    out = {}
    for code, part in enumerate(system.splitting.parts):
        field = [*(sp.diff(part.expression, p) for p in system.p), *(-sp.diff(part.expression, q) for q in system.q)]
        out[code] = [k for k, f in enumerate(field) if part.kind == "rotation" or f != 0]
    return out


def written_out(method, system, module):
    """The method's step as straight-line code, one call of the system's flow per flow of the
    method (for this comparison only): on one orbit, and on a block of orbits (a column each)."""
    parts, moves = module.PARTS, moved(system)
    codes = [parts[p] for p, _ in method.flows]
    one = ["def step(s, table, c):", *(f"    s = flow_{code}(s, table[{k}], c)" for k, code in enumerate(codes)),
           "    return s"]  # fmt: skip
    many = ["def block(W, table, c):"]
    for k, code in enumerate(codes):
        many += ["    for i in range(W.shape[1]):", f"        y = flow_{code}(module.column(W, i), table[{k}], c)",
                 *(f"        W[{q}, i] = y[{q}]" for q in moves[code])]  # fmt: skip
    space = {"module": module, **{f"flow_{code}": getattr(module, f"flow_{code}") for code in set(codes)}}
    exec("\n".join(one) + "\n\n" + "\n".join(many), space)  # noqa: S102  a generated comparison, not a module
    return (njit(nogil=True, fastmath={"contract"}, inline="always")(space[f]) for f in ("step", "block"))


def orbit_runner(step):
    @njit(nogil=True, fastmath={"contract"})
    def run(s, n, table, c):
        for _ in range(n):
            s = step(s, table, c)
        return s

    return run


def block_runner(step):
    # a block runs as the engine's run_blocks does: a plain compiled loop over the steps
    @njit(nogil=True, fastmath={"contract"})
    def run(W, n, table, c):
        for _ in range(n):
            step(W, table, c)

    return run


def loops(system, module, method):
    """(one orbit, a block) n steps: written out, and from the flow table (the system's step)."""
    inline = {"nogil": True, "fastmath": {"contract"}, "inline": "always"}
    step, block = written_out(method, system, module)
    table_step = njit(**inline)(lambda s, table, c: module.step(s, 0.0, table, c))
    table_block = njit(**inline)(lambda W, table, c: module.step_block(W, 0.0, table, c))
    return (orbit_runner(step), orbit_runner(table_step)), (block_runner(block), block_runner(table_block))


def median_ns(run, steps: int, orbits: int, repeat: int) -> float:
    run(10)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        run(steps)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / (steps * orbits) * 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    model, si, h = Model(Resonance.parse("4:1"), 0.05, 5), METHODS["si"], 0.05
    system = model.system
    module = codegen.system_module(system)
    c = module.coefficients(*system.values)
    rows = codegen.flow_rows(system, si)
    table = np.zeros(len(rows), dtype=orbits.table_row(system.degrees))
    module.flow_table(table, rows, h, c)
    orbit, block = loops(system, module, si)
    x0 = tuple(model.on_h2_surface(5.0, 0.0, 1.55, 0.0))
    assert np.allclose(orbit[0](x0, 100, table, c), orbit[1](x0, 100, table, c), rtol=0, atol=1e-13)
    print(f"# SI on 4:1, degree 5, dt = {h}: written out against the flow table")
    print(f"# {machine()}; median of {args.repeat}")
    print(f"{'':<30} {'written out':>12} {'flow table':>12} {'ratio':>7}")
    ns = [median_ns(lambda n, f=f: f(x0, n, table, c), 1_000_000, 1, args.repeat) for f in orbit]
    print(f"{'one orbit, ns/step':<30} {ns[0]:>12.1f} {ns[1]:>12.1f} {ns[1] / ns[0]:>7.2f}")
    starts = np.array([model.in_section(5.0, phi, 0.0) for phi in np.linspace(0.3, 2.9, 100)])
    for size in (10, 20, 100):
        W = np.ascontiguousarray(starts[:size].T)  # (coordinates, orbits), as the engine's blocks
        ns = [median_ns(lambda n, f=f, W=W: f(W.copy(), n, table, c), 100_000, size, args.repeat) for f in block]
        print(f"{f'block of {size}, ns per orbit-step':<30} {ns[0]:>12.1f} {ns[1]:>12.1f} {ns[1] / ns[0]:>7.2f}")


if __name__ == "__main__":
    main()
