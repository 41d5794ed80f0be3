"""What a method is: data. A composition of exact flows, or a Runge-Kutta tableau.

eplab/kernels.py writes each method out as compiled code and eplab/drivers.py runs it;
nothing here is compiled.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction


@dataclass(frozen=True)
class Composition:
    """A product of the exact flows of H^1, H^2, H^3: ((part, fraction of the step), ...).

    Applied left to right. Symplectic because every factor is an exact Hamiltonian flow.
    """

    name: str
    order: int
    flows: tuple[tuple[str, float], ...]
    source: str
    family: str = "composition"
    adaptive: bool = False


def strang_flows(*parts: str) -> tuple[tuple[str, float], ...]:
    """Symmetric second-order splitting: halves of each part around the last one, whole."""
    inner, *outer = parts[::-1]
    return tuple((p, 0.5) for p in outer[::-1]) + ((inner, 1.0),) + tuple((p, 0.5) for p in outer)


def compose(flows, weights) -> tuple[tuple[str, float], ...]:
    """The step psi(w_1 h) ... psi(w_k h), with neighbouring flows of one part merged.

    Merging is exact because the flow of one part is a one-parameter group.
    """
    out: list[tuple[str, float]] = []
    for w in weights:
        for part, a in flows:
            if out and out[-1][0] == part:
                out[-1] = (part, out[-1][1] + w * a)
            else:
                out.append((part, w * a))
    return tuple(out)


@dataclass(frozen=True)
class RungeKutta:
    """Explicit Butcher tableau; with b_hat, an embedded pair whose difference controls h."""

    name: str
    order: int
    c: tuple[Fraction, ...]
    A: tuple[tuple[Fraction, ...], ...]
    b: tuple[Fraction, ...]
    source: str
    b_hat: tuple[Fraction, ...] | None = None
    family: str = "runge-kutta"

    @property
    def adaptive(self) -> bool:
        return self.b_hat is not None

    @property
    def stages(self) -> int:
        return len(self.b)


def tableau_rows(entries: dict[tuple[int, int], Fraction], stages: int) -> tuple[tuple[Fraction, ...], ...]:
    """Lower-triangular rows from the non-zero entries {(i, j): a_ij}, numbered from 1."""
    return tuple(tuple(entries.get((i, j), Fraction(0)) for j in range(1, i)) for i in range(1, stages + 1))


@dataclass(frozen=True)
class Scipy:
    """A scipy.integrate.solve_ivp method, run through its Python step loop (short runs)."""

    name: str
    order: int
    scipy_name: str
    source: str
    max_t_end: float
    family: str = "scipy"
    adaptive: bool = True
