"""A composition read from a flow table against the same composition written out, in one run.

    python benchmarks/bench_flow_table.py [--repeat 7]

eplab runs every composition with one compiled loop that reads the method's flows from a
table at run time (eplab.flows.composition_step): nothing compiles per method, at the price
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
from numba import njit, prange

sys.path.insert(0, str(Path(__file__).parent))
from bench_core import machine

from eplab import flows
from eplab.integration import flow_rows
from eplab.methods import METHODS
from eplab.pendulum import Model, Resonance

CALLS = {
    "H1": ("s = flows.kick_flow(kick, table[{k}, 1], s, c)", "flows.kick_block(kick, table[{k}, 1], Z, Phi, P_z, P_phi, c)"),
    "H2": ("s = flows.coupling_flow(coupling, table[{k}, 1], s, c)",
           "flows.coupling_block(coupling, table[{k}, 1], Z, Phi, P_z, P_phi, c)"),
    "H3": ("s = flows.rotation_flow(table, {k}, s)", "flows.rotation_block(table, {k}, Z, Phi, P_z, P_phi)"),
}  # fmt: skip


def written_out(method, kick, coupling):
    """The method's step as straight-line code, one call per flow (for this comparison only)."""
    one = ["def step(s, table, c):", *(f"    {CALLS[p][0].format(k=k)}" for k, (p, _) in enumerate(method.flows)),
           "    return s"]  # fmt: skip
    many = ["def block(Z, Phi, P_z, P_phi, table, c):",
            *(f"    {CALLS[p][1].format(k=k)}" for k, (p, _) in enumerate(method.flows))]  # fmt: skip
    space = {"flows": flows, "kick": kick, "coupling": coupling}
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
    # a block runs as eplab's does, in the body of a prange loop: numba compiles that body with
    # its arrays marked as not aliased, which its loops need to vectorize (a plain function of
    # the same code measured up to 3.5 times slower)
    @njit(parallel=True, fastmath={"contract"})
    def run(X, n, table, c):
        for _block in prange(1):
            Z, Phi, P_z, P_phi = X[:, 0].copy(), X[:, 1].copy(), X[:, 2].copy(), X[:, 3].copy()
            for _ in range(n):
                step(Z, Phi, P_z, P_phi, table, c)
            X[0, 0] = Z[0]

    return run


def loops(model, method):
    """(one orbit, a block) n steps: written out, and from the flow table."""
    kick, coupling = model.kernels.kick, model.kernels.coupling
    inline = {"nogil": True, "fastmath": {"contract"}, "inline": "always"}
    step, block = written_out(method, kick, coupling)
    table_step = njit(**inline)(lambda s, table, c: flows.composition_step(kick, coupling, s, 0.0, table, c))
    table_block = njit(**inline)(
        lambda Z, Phi, P_z, P_phi, table, c: flows.composition_block(kick, coupling, Z, Phi, P_z, P_phi, 0.0, table, c)
    )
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
    table, c = flows.flow_table(flow_rows(si), h, model.frequencies), model.coefficients
    orbit, block = loops(model, si)
    x0 = tuple(model.on_h2_surface(5.0, 0.0, 1.55, 0.0))
    assert np.allclose(orbit[0](x0, 100, table, c), orbit[1](x0, 100, table, c), rtol=0, atol=1e-13)
    print(f"# SI on 4:1, degree 5, dt = {h}: written out against the flow table")
    print(f"# {machine()}; median of {args.repeat}")
    print(f"{'':<30} {'written out':>12} {'flow table':>12} {'ratio':>7}")
    ns = [median_ns(lambda n, f=f: f(x0, n, table, c), 1_000_000, 1, args.repeat) for f in orbit]
    print(f"{'one orbit, ns/step':<30} {ns[0]:>12.1f} {ns[1]:>12.1f} {ns[1] / ns[0]:>7.2f}")
    starts = np.array([model.in_section(5.0, phi, 0.0) for phi in np.linspace(0.3, 2.9, 100)])
    for size in (10, 20, 100):
        X = starts[:size]
        ns = [median_ns(lambda n, f=f, X=X: f(X.copy(), n, table, c), 100_000, size, args.repeat) for f in block]
        print(f"{f'block of {size}, ns per orbit-step':<30} {ns[0]:>12.1f} {ns[1]:>12.1f} {ns[1] / ns[0]:>7.2f}")


if __name__ == "__main__":
    main()
