"""Extrapolation of a symmetric splitting: a step of h from n_i steps of h / n_i of the base
method, combined to cancel its leading error terms.

A symmetric method of order p has a global error expansion in even powers, e(h) = c_p h^p +
c_(p+2) h^(p+2) + ... (Hairer, Lubich & Wanner, Geometric Numerical Integration, sec. II.4). The
k results T_i of the substeps n_i are combined as sum_i g_i T_i, with sum_i g_i = 1 and
sum_i g_i n_i^-m = 0 for m = p, p + 2, ..., p + 2 (k - 2). That removes k - 1 terms, so the
order is p + 2 (k - 1). The weights are computed exactly, as fractions. This is the local,
step by step, extrapolation of symplectic integrators that S. Blanes, F. Casas & J. Ros study,
"Extrapolation of symplectic integrators", Celest. Mech. Dyn. Astron. 75 (1999) 149.

The combination is not symplectic, and neither is it time-symmetric. Its energy error therefore
drifts, where a splitting's stays bounded: docs/work-precision.md measures both over long runs.

On the contract of eplab/core/eplab.h, the method composes the system's own flows. Its flow table
holds one segment per n_i, the base's flows at a step of h / n_i. Its step runs each segment
n_i times and forms the combination (as differences from the last result, to keep round-off
small). The tangent step is the same combination of the base's tangent maps, the exact
derivative of the step.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

from eplab.methods.base import Composition, fixed_entry
from eplab.methods.strang import STRANG


def weights(order: int, substeps: tuple[int, ...]) -> tuple[Fraction, ...]:
    """g_i with sum g_i = 1 and sum g_i n_i^-m = 0 for m = order, order + 2, ... (k - 1 of them)."""
    import sympy as sp

    k = len(substeps)
    rows = [[Fraction(1)] * k] + [[Fraction(1, n**m) for n in substeps] for m in range(order, order + 2 * (k - 1), 2)]
    solution = sp.Matrix(rows).LUsolve(sp.Matrix([1] + [0] * (k - 1)))
    return tuple(Fraction(int(sp.fraction(g)[0]), int(sp.fraction(g)[1])) for g in solution)


@dataclass(frozen=True)
class Extrapolated:
    """The base composition (symmetric) extrapolated over the substep counts `substeps`."""

    name: str
    base: Composition
    substeps: tuple[int, ...]
    source: str
    family: str = "extrapolated"
    adaptive: bool = False

    unit = "own"  # its own step, on a copy of the system's flows
    self_stepping = False

    def entry(self, use: str, n: int = 1, samples: bool = False, cores: int = 1) -> str | None:
        return fixed_entry(use, n, samples, cores, blocks=False)

    @property
    def order(self) -> int:
        return self.base.order + 2 * (len(self.substeps) - 1)

    @property
    def weights(self) -> tuple[Fraction, ...]:
        return weights(self.base.order, self.substeps)

    @property
    def table_flows(self) -> tuple[tuple[tuple[str, float], ...], ...]:
        """The base's flows at a step of h / n_i, one segment per n_i: the flow table's rows."""
        return tuple(tuple((part, a / n) for part, a in self.base.flows) for n in self.substeps)

    @property
    def stages(self) -> int:
        """Kicks by H^1 a step: the base's, sum n_i times."""
        return sum(part == "H1" for part, _ in self.base.flows) * sum(self.substeps)

    def c_kernels(self, system, names) -> tuple[list[str], tuple[str, ...]]:
        """The system's flows and composition step (eplab.codegen), and on them step and
        tangent_step in C: each segment of the flow table run n_i times, then combined."""
        from eplab import codegen
        from eplab.methods.base import merged

        flows = codegen.splitting(system, names)
        # a segment's rows: the base's flows on the parts the system has (eplab.engine.flow_rows)
        rows = len(merged((p, a) for p, a in self.base.flows if p in names.parts))
        D = system.dimension
        g = [float(x) for x in self.weights]
        last = len(self.substeps) - 1

        def combined(results: str, k: int) -> str:  # T_last + sum_i g_i (T_i - T_last), component k
            return f"{results}{last}[{k}] + " + " + ".join(f"{g[i]!r} * ({results}{i}[{k}] - {results}{last}[{k}])"
                                                           for i in range(last))  # fmt: skip

        def kernel(tangent: bool) -> str:
            lines = []
            for i, n in enumerate(self.substeps):
                segment = f"table + {i * rows}, {rows}, c"
                lines += [f"    double T{i}[{D}];", f"    for (int q = 0; q < {D}; q++) T{i}[q] = s[q];"]
                if tangent:
                    lines += [f"    double V{i}[{D}];", f"    for (int q = 0; q < {D}; q++) V{i}[q] = v[q];",
                              f"    for (int k = 0; k < {n}; k++) composition_tangent(T{i}, V{i}, h, {segment});"]  # fmt: skip
                else:
                    lines.append(f"    for (int k = 0; k < {n}; k++) composition(T{i}, h, {segment});")
            lines += [f"    s[{k}] = {combined('T', k)};" for k in range(D)]
            if tangent:
                lines += [f"    v[{k}] = {combined('V', k)};" for k in range(D)]
            head = f"void {'tangent_step(double *s, double *v' if tangent else 'step(double *s'}, double h, "
            return codegen.function(head + "const eplab_row *table, int64_t rows, const double *c)",
                                    [*lines, "    (void)rows;"],
                                    f"one step of {self.base.name} extrapolated over {self.substeps} substeps"
                                    + " on (s, v)" * tangent)  # fmt: skip

        output = codegen.function("void output(double *s, double h, const eplab_row *post, int64_t rows, const double *c)",
                                  ["    (void)s, (void)h, (void)post, (void)rows, (void)c;"],
                                  "a run's state as it is read: itself")  # fmt: skip
        return [*flows, output, kernel(False), kernel(True)], ("EPLAB_HAS_STEP",)


EXTRAP8 = Extrapolated("extrap8", STRANG, (1, 2, 3, 4),
                       "Strang's splitting extrapolated over 1, 2, 3, 4 substeps (Blanes, Casas & Ros 1999)")  # fmt: skip
EXTRAP12 = Extrapolated("extrap12", STRANG, (1, 2, 3, 4, 5, 6),
                        "Strang's splitting extrapolated over 1 to 6 substeps (Blanes, Casas & Ros 1999)")  # fmt: skip
