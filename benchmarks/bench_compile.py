"""Compile time of every shipped (system, method), from an empty kernel cache, in one run.

    python benchmarks/bench_compile.py [--short]

For every shipped system and every method that runs on it: the seconds sympy takes to write
the unit's C (eplab.codegen) and the seconds the C compiler takes on each of its libraries (one
a use, eplab.codegen.USES: a run compiles only those it calls), each compile alone on one core. Taylor's method at the default tolerance 1e-12
(order 15) and at order 20. The compiler and the machine are named at the top. --short: two
systems and four methods, to show it still runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_core import machine

from eplab import codegen, kernels, models
from eplab.methods import METHODS
from eplab.pendulum import Model, Resonance
from eplab.system import SplitError


def units(system, methods) -> list[tuple[str, object, tuple[str, ...]]]:
    """(what, method, uses) for every unit of these methods on the system: the compositions
    share one, every other method has its own."""
    out, shared = [], []
    for name, method in methods.items():
        kind = codegen.kind_of(method)
        if kind == "compositions":
            shared.append(name)
        elif name == "taylor":
            out += [(f"taylor at order {order}", dataclasses.replace(method, series_order=order),
                     ("orbits", "ensembles")) for order in (15, 20)]  # fmt: skip
        else:
            out.append((name, method, ("orbits", "tangents")))
    if shared:
        out.insert(0, (f"compositions ({len(shared)} methods)", methods[shared[0]], codegen.USES))
    return out


def measure(system, method, uses, root: Path) -> tuple[float, dict[str, float]]:
    """Seconds to write the unit, and to compile each use's library."""
    t0 = time.perf_counter()
    unit = codegen.compositions_unit(system) if codegen.kind_of(method) == "compositions" else codegen.method_unit(
        system, method)  # fmt: skip
    text_s = time.perf_counter() - t0
    source = root / f"{codegen.stem(system, method)}.c"
    source.write_text(unit.text)
    compiled = {}
    for use in uses:
        target = root / f"{source.stem}-{use}.so"
        t0 = time.perf_counter()
        kernels._compile(source, target, kernels.compiler(), use)
        compiled[use] = time.perf_counter() - t0
    return text_s, compiled


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true", help="two systems, four methods")
    args = parser.parse_args()
    systems = {"elastic-pendulum (4:1, degree 5)": Model(Resonance.parse("4:1"), 0.05, 5).system}
    if not args.short:
        systems["elastic-pendulum (full)"] = Model(Resonance.parse("4:1"), 0.05, 5, full=True).system
    for name in models.MODELS if not args.short else ["henon-heiles"]:
        systems[name] = models.get(name)
    methods = {name: m for name, m in METHODS.items() if m.family != "scipy"}
    if args.short:
        methods = {name: methods[name] for name in ("si", "rk4", "gauss4", "taylor")}
    print(f"# compile times from an empty cache: {machine()}; {kernels.compiler().name}, flags "
          f"{' '.join(kernels.FLAGS)}, -march=native = {kernels.compiler().cpu}")
    print(f"{'system':<34} {'unit':<26} {'write C s':>9} " + " ".join(f"{u + ' s':>11}" for u in codegen.USES))
    every = []
    with tempfile.TemporaryDirectory() as root:
        for label, system in systems.items():
            for what, method, uses in units(system, methods):
                try:
                    text_s, compiled = measure(system, method, uses, Path(root))
                except SplitError:
                    continue  # a composition on a system with no splitting
                every += list(compiled.values())
                cells = [f"{compiled[u]:>11.2f}" if u in compiled else f"{'':>11}" for u in codegen.USES]
                print(f"{label:<34} {what:<26} {text_s:>9.2f} {' '.join(cells)}")
    print(f"\n{len(every)} libraries: median {statistics.median(every):.2f} s, largest {max(every):.2f} s")


if __name__ == "__main__":
    main()
