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

A method of this kind is this file: its data (Collocation) and the writer of its step
kernels on a system's contract (eplab.orbits), which eplab.codegen calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Polynomial, legendre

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

    @property
    def stages(self) -> int:
        return len(self.b)

    def step_kernels(self, system) -> list[str]:
        """step(s, h, table, c) and tangent_step(s, v, h, table, c) as Python source on the
        contract's field and field_tangent."""
        s, D = self.stages, system.dimension
        A, b = self.A, self.b
        at = lambda row, k, q: " + ".join(f"{A[row][j]!r} * {k}{j}[{q}]" for j in range(s))
        stage = lambda row, k, y: f"({', '.join(f'{y}{q} + h * ({at(row, k, q)})' for q in range(D))},)"
        moved = lambda new, old: " + ".join(f"moved({new}{j}, {old}{j})" for j in range(s))
        scale = " + ".join(f"abs(y{q})" for q in range(D))
        advance = lambda y, k: f"({', '.join(f'{y}{q} + h * (' + ' + '.join(f'{b[j]!r} * {k}{j}[{q}]' for j in range(s)) + ')' for q in range(D))},)"
        unpack = f"    {', '.join(f'y{q}' for q in range(D))}{',' * (D == 1)} = s"
        start = "    " + ", ".join(f"k{j}" for j in range(s)) + " = " + ", ".join("f0" for _ in range(s))
        step = [
            "@njit(nogil=True, fastmath={\"contract\"})",
            "def step(s, h, table, c):",
            f'    """{self.name}: the stages by fixed-point iteration, then the step."""',
            unpack,
            "    f0 = field(s, c)",
            start,
            f"    tolerance = {ITERATION_TOLERANCE!r} * (1.0 + {scale}) / max(abs(h), 1e-300)",
            f"    for _ in range({MAX_ITERATIONS}):",
            *(f"        n{j} = field({stage(j, 'k', 'y')}, c)" for j in range(s)),
            f"        change = {moved('n', 'k')}",
            "        " + ", ".join(f"k{j}" for j in range(s)) + " = " + ", ".join(f"n{j}" for j in range(s)),
            "        if change <= tolerance:",
            "            break",
            f"    return {advance('y', 'k')}",
        ]
        vs = f"    {', '.join(f'v{q}' for q in range(D))}{',' * (D == 1)} = v"
        tangent = [
            "@njit(nogil=True, fastmath={\"contract\"})",
            "def tangent_step(s, v, h, table, c):",
            '    """The step and its derivative on v: the stages\' derivatives iterated beside them."""',
            unpack,
            vs,
            "    f0 = field(s, c)",
            "    g0 = field_tangent(s, v, c)",
            start,
            "    " + ", ".join(f"d{j}" for j in range(s)) + " = " + ", ".join("g0" for _ in range(s)),
            f"    tolerance = {ITERATION_TOLERANCE!r} * (1.0 + {scale}) / max(abs(h), 1e-300)",
            f"    for _ in range({MAX_ITERATIONS}):",
            *(line for j in range(s) for line in (
                f"        x{j} = {stage(j, 'k', 'y')}",
                f"        n{j} = field(x{j}, c)",
                f"        e{j} = field_tangent(x{j}, {stage(j, 'd', 'v')}, c)",
            )),
            f"        change = {moved('n', 'k')}",
            "        " + ", ".join(f"k{j}" for j in range(s)) + " = " + ", ".join(f"n{j}" for j in range(s)),
            "        " + ", ".join(f"d{j}" for j in range(s)) + " = " + ", ".join(f"e{j}" for j in range(s)),
            "        if change <= tolerance:",
            "            break",
            f"    return {advance('y', 'k')}, {advance('v', 'd')}",
        ]
        moved_ = [
            "@njit(nogil=True, fastmath={\"contract\"}, inline=\"always\")",
            "def moved(new, old):",
            "    change = 0.0",
            "    for q in range(len(new)):",
            "        change = max(change, abs(new[q] - old[q]))",
            "    return change",
        ]
        return ["\n".join(moved_), "\n".join(step), "\n".join(tangent)]


def gauss(stages: int) -> Collocation:
    c, A, b = gauss_tableau(stages)
    return Collocation(name=f"gauss{2 * stages}", order=2 * stages, c=c, A=A, b=b,
                       source="Butcher (1964); Hairer, Lubich & Wanner, GNI sec. II.1.3")  # fmt: skip


GAUSS4, GAUSS6 = gauss(2), gauss(3)
