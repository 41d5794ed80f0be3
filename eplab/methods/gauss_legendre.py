"""Gauss-Legendre collocation: the s-stage implicit Runge-Kutta method of order 2 s.

Symplectic for every Hamiltonian, separable or not, so it runs a system that no splitting
fits (J. C. Butcher, Math. Comp. 18 (1964) 50; Hairer, Lubich & Wanner, Geometric Numerical
Integration, sec. II.1.3 and VI.4). The tableau is computed from the nodes, not typed:
c_i the roots of the shifted Legendre polynomial P_s(2 t - 1), a_ij = int_0^c_i l_j(t) dt and
b_j = int_0^1 l_j(t) dt with l_j the Lagrange polynomials of the nodes.

The stages K_i = f(y + h sum_j a_ij K_j) are solved by fixed-point iteration from K_i = f(y)
until no stage moves by more than ITERATION_TOLERANCE of the state's scale, at most
MAX_ITERATIONS times: converged to round-off, the step is symplectic to round-off. The tangent
map iterates the stages' derivatives dK_i = Df(Y_i)(v + h sum_j a_ij dK_j) beside them, the
derivative of the converged step.

A method of this kind is this file: its data (Collocation) and the writer of its C step
kernels on a system's contract (eplab/core/eplab.h), which eplab.codegen calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Polynomial, legendre

from eplab.methods.base import fixed_entry

MAX_ITERATIONS = 60
ITERATION_TOLERANCE = 4e-16  # two units of round-off: a converged stage moves by no less


def gauss_tableau(s: int) -> tuple[tuple[float, ...], tuple[tuple[float, ...], ...], tuple[float, ...]]:
    """(c, A, b) of the s-stage Gauss-Legendre method."""
    x, _ = legendre.leggauss(s)
    c = (x + 1) / 2
    A, b = np.empty((s, s)), np.empty(s)
    for j in range(s):
        others = np.delete(c, j)
        lagrange = Polynomial.fromroots(others) / np.prod(c[j] - others)
        integral = lagrange.integ()
        A[:, j] = integral(c) - integral(0.0)
        b[j] = integral(1.0) - integral(0.0)
    return tuple(c), tuple(map(tuple, A)), tuple(b)


@dataclass(frozen=True)
class Collocation:
    """An implicit Runge-Kutta tableau whose stages are solved by iteration each step."""

    name: str
    order: int
    c: tuple[float, ...]
    A: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]
    source: str
    family: str = "collocation"
    adaptive: bool = False

    unit = "own"
    self_stepping = False
    table_flows = ()

    def entry(self, use: str, n: int = 1, samples: bool = False, cores: int = 1) -> str | None:
        return fixed_entry(use, n, samples, cores, blocks=False)

    @property
    def stages(self) -> int:
        return len(self.b)

    def c_kernels(self, system, names) -> tuple[list[str], tuple[str, ...]]:
        """step(s, h, ...) and tangent_step(s, v, h, ...) in C on the contract's field and
        field_tangent (eplab/core/eplab.h)."""
        from eplab.codegen import NO_TABLE, function, unpack

        s, D = self.stages, system.dimension
        A, b = self.A, self.b
        at = lambda row, k, q: " + ".join(f"{float(A[row][j])!r} * {k}{j}[{q}]" for j in range(s))
        stage = lambda row, k, y: "{" + ", ".join(f"{y}{q} + h * ({at(row, k, q)})" for q in range(D)) + "}"
        advance = lambda out, y, k: [f"    {out}[{q}] = {y}{q} + h * (" + " + ".join(f"{float(b[j])!r} * {k}{j}[{q}]" for j in range(s))
                                     + ");" for q in range(D)]  # fmt: skip
        moved = lambda new, old: " + ".join(f"moved({new}{j}, {old}{j})" for j in range(s))
        scale = " + ".join(f"fabs(y{q})" for q in range(D))
        table = "const eplab_row *table, int64_t rows, const double *c"
        copy = lambda to, frm: f"for (int q = 0; q < {D}; q++) {{ {' '.join(f'{to}{j}[q] = {frm}[q];' for j in range(s))} }}"
        copy_all = lambda to, frm: f"for (int q = 0; q < {D}; q++) {{ {' '.join(f'{to}{j}[q] = {frm}{j}[q];' for j in range(s))} }}"
        start = [f"    double f0[{D}], {', '.join(f'k{j}[{D}], n{j}[{D}]' for j in range(s))};", "    field(s, c, f0);",
                 f"    {copy('k', 'f0')}",
                 f"    const double tolerance = {ITERATION_TOLERANCE!r} * (1.0 + {scale}) / eplab_max(fabs(h), 1e-300);"]  # fmt: skip
        step = [
            unpack([f"y{q}" for q in range(D)], "s"),
            *start,
            f"    for (int iteration = 0; iteration < {MAX_ITERATIONS}; iteration++) {{",
            *(f"        {{ const double x[{D}] = {stage(j, 'k', 'y')}; field(x, c, n{j}); }}" for j in range(s)),
            f"        const double change = {moved('n', 'k')};",
            f"        {copy_all('k', 'n')}",
            "        if (change <= tolerance) break;",
            "    }",
            *advance("s", "y", "k"),
            "    (void)table, (void)rows;",
        ]
        tangent = [
            unpack([f"y{q}" for q in range(D)], "s"),
            unpack([f"v{q}" for q in range(D)], "v"),
            *start,
            f"    double g0[{D}], {', '.join(f'd{j}[{D}], e{j}[{D}]' for j in range(s))};",
            "    field_tangent(s, v, c, g0);",
            f"    {copy('d', 'g0')}",
            f"    for (int iteration = 0; iteration < {MAX_ITERATIONS}; iteration++) {{",
            *(f"        {{ const double x[{D}] = {stage(j, 'k', 'y')}, u[{D}] = {stage(j, 'd', 'v')};"
              f" field(x, c, n{j}); field_tangent(x, u, c, e{j}); }}" for j in range(s)),
            f"        const double change = {moved('n', 'k')};",
            f"        {copy_all('k', 'n')}",
            f"        {copy_all('d', 'e')}",
            "        if (change <= tolerance) break;",
            "    }",
            *advance("s", "y", "k"),
            *advance("v", "v", "d"),
            "    (void)table, (void)rows;",
        ]
        moved_ = function("double moved(const double *new, const double *old)",
                          ["    double change = 0.0;",
                           f"    for (int q = 0; q < {D}; q++) change = eplab_max(change, fabs(new[q] - old[q]));",
                           "    return change;"], "the largest change of a stage between iterations")  # fmt: skip
        return [*NO_TABLE, moved_,
                function(f"void step(double *s, double h, {table})", step,
                         f"{self.name}: the stages by fixed-point iteration, then the step"),
                function(f"void tangent_step(double *s, double *v, double h, {table})", tangent,
                         "the step and its derivative on v: the stages' derivatives iterated beside them")], ("EPLAB_HAS_STEP",)


def gauss(stages: int) -> Collocation:
    c, A, b = gauss_tableau(stages)
    return Collocation(name=f"gauss{2 * stages}", order=2 * stages, c=c, A=A, b=b,
                       source="Butcher (1964); Hairer, Lubich & Wanner, GNI sec. II.1.3")  # fmt: skip


GAUSS4, GAUSS6 = gauss(2), gauss(3)
