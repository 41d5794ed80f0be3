"""A composition read from a flow table against the same composition written out, in one run.

    python benchmarks/bench_flow_table.py [--repeat 7] [--short]

eplab runs every composition with one compiled loop that reads the method's flows from a
table at run time (the `composition` of a system's compositions unit, eplab.codegen): nothing
compiles per method, at the price of a branch per flow. The alternative writes each method out
as straight-line code, one call per flow, compiled per method. This compiles the unit both
ways (the written-out one for this comparison only) and prints SI's cost per step through the
drivers' own fixed-step entries, on one orbit and on blocks of orbits, and the ratio. Medians
over --repeat runs on this machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_core import machine

from eplab import codegen, engine, kernels, orbits
from eplab.methods import METHODS
from eplab.pendulum import Model, Resonance


def written_out(text: str, codes: list[int], dimension: int, moved: dict[int, list[int]]) -> str:
    """The unit's text with its step and block step as straight-line code, one call of the
    system's flow per flow of the method (the table still gives each flow's time)."""
    one = "\n".join(f"    flow_{code}(s, &table[{k}], c);" for k, code in enumerate(codes))
    many = []
    for k, code in enumerate(codes):
        load = ", ".join(f"W[{q} * m + i]" for q in range(dimension))
        store = " ".join(f"W[{q} * m + i] = s[{q}];" for q in moved[code])
        many.append(f"    for (int64_t i = 0; i < m; i++) {{ double s[{dimension}] = {{{load}}}; "
                    f"flow_{code}(s, &table[{k}], c); {store} }}")  # fmt: skip
    text = text.replace("    composition(s, h, table, rows, c);\n}", one + "\n    (void)h, (void)rows;\n}", 1)
    return text.replace("    composition_block(W, m, h, table, rows, c);\n}", "\n".join(many) + "\n    (void)h, (void)rows;\n}", 1)


def moved_coordinates(text: str, parts: int, dimension: int) -> dict[int, list[int]]:
    """The coordinates each part's flow stores back in a block, read off the unit's own block step."""
    block = text.split("void composition_block(", 1)[1].split("void composition_tangent_block(", 1)[0]
    out = {}
    for code in range(parts):
        body = block.split(f"flow_{code}(s, row, c);\n", 1)[1].split("}", 1)[0]
        out[code] = [q for q in range(dimension) if f"W[{q} * m + i] = s[{q}];" in body]
    return out


def build(stem: str, text: str, data: dict, root: Path) -> dict[str, kernels.Library]:
    """The unit's libraries of one orbit at a time and of blocks of orbits, by entry point."""
    source = root / f"{stem}.c"
    source.write_text(text)
    (root / f"{stem}.json").write_text(json.dumps(data))
    out = {}
    for entry, use in (("run_fixed", "orbits"), ("run_blocks", "ensembles")):
        target = root / f"{stem}-{use}.so"
        kernels._compile(source, target, kernels.compiler(), use)
        out[entry] = kernels.Library(stem, use, target, source, data)
    return out


def median_ns(run, steps: int, orbits_: int, repeat: int) -> float:
    run(10)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        run(steps)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / (steps * orbits_) * 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--short", action="store_true", help="a few steps: does it still run?")
    args = parser.parse_args()
    model, si, h = Model(Resonance.parse("4:1"), 0.05, 5), METHODS["si"], 0.05
    system = model.system
    unit = codegen.compositions_unit(system)
    rows = engine.flow_rows(system, si)
    D = system.dimension
    written = written_out(unit.text, list(rows["part"]), D, moved_coordinates(unit.text, len(unit.parts), D))
    engine.set_threads(1)
    with tempfile.TemporaryDirectory() as root:
        libraries = [build(f"bench_{name}", text, unit.data(), Path(root))
                     for name, text in (("written", written), ("table", unit.text))]  # fmt: skip
        c = libraries[1]["run_fixed"].coefficients(system.values)
        table = np.zeros(len(rows), dtype=orbits.table_row(system.degrees))
        libraries[1]["run_fixed"].call("flow_table", table, rows, len(rows), h, c)
        none = np.zeros(0, dtype=orbits.table_row(system.degrees))
        run = orbits.Run(c, rows, table, none, h=h)

        def steps(library, X0, entry):
            def go(n: int) -> np.ndarray:
                buf = engine.buffers(system, X0)
                library[entry].call(entry, 0, len(X0), n, run, buf)
                return buf.X

            return go

        x0 = model.on_h2_surface(5.0, 0.0, 1.55, 0.0)[None, :]
        starts = np.array([model.in_section(5.0, phi, 0.0) for phi in np.linspace(0.3, 2.9, 100)])
        for X0, entry in ((x0, "run_fixed"), (starts[:10], "run_blocks")):  # the two ways step alike
            ends = [steps(lib, X0, entry)(100) for lib in libraries]
            assert np.allclose(*ends, rtol=0, atol=1e-13), entry
        print(f"# SI on 4:1, degree 5, dt = {h}: written out against the flow table")
        print(f"# {machine()}; {kernels.compiler().name}; median of {args.repeat}")
        print(f"{'':<30} {'written out':>12} {'flow table':>12} {'ratio':>7}")
        n = 10_000 if args.short else 1_000_000
        ns = [median_ns(steps(lib, x0, "run_fixed"), n, 1, args.repeat) for lib in libraries]
        print(f"{'one orbit, ns/step':<30} {ns[0]:>12.1f} {ns[1]:>12.1f} {ns[1] / ns[0]:>7.2f}")
        for size in (10, 20, 100):
            ns = [median_ns(steps(lib, starts[:size], "run_blocks"), n // 10, size, args.repeat) for lib in libraries]
            print(f"{f'block of {size}, ns per orbit-step':<30} {ns[0]:>12.1f} {ns[1]:>12.1f} {ns[1] / ns[0]:>7.2f}")


if __name__ == "__main__":
    main()
