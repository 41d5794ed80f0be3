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
    # for H = A + eps B: global error O(eps h^s + eps^2 h^n + eps^3 h^m) as (s, n, m), the
    # notation of Blanes et al. (2013); () for a method blind to eps
    eps_orders: tuple[int, ...] = ()


def strang_flows(*parts: str) -> tuple[tuple[str, float], ...]:
    """Symmetric second-order splitting: halves of each part around the last one, whole."""
    inner, *outer = parts[::-1]
    return tuple((p, 0.5) for p in outer[::-1]) + ((inner, 1.0),) + tuple((p, 0.5) for p in outer)


def merged(flows) -> tuple[tuple[str, float], ...]:
    """Neighbouring flows of one part joined: exact, since each part's flow is a one-parameter group."""
    out: list[tuple[str, float]] = []
    for part, a in flows:
        if out and out[-1][0] == part:
            out[-1] = (part, out[-1][1] + a)
        else:
            out.append((part, a))
    return tuple(out)


def compose(flows, weights) -> tuple[tuple[str, float], ...]:
    """The step psi(w_1 h) ... psi(w_k h) of a one-step map psi given as flows."""
    return merged((part, w * a) for w in weights for part, a in flows)


# H = A + eps B with A = H2, exact rotations (the part H^3), and eps B = H^1 + H^2. B's flow is
# its own Strang sub-splitting, with the cheaper H^2 flow outside; since {H^1, H^2} = O(eps^2),
# it adds O(eps^3 h^2) to the error.
A_FLOW = (("H3", 1.0),)
B_FLOW = strang_flows("H2", "H1")


def splitting(a, b) -> tuple[tuple[str, float], ...]:
    """exp(a_1 h A) exp(b_1 h eps B) exp(a_2 h A) ... (ABA form), or with b first when b is
    the longer sequence (BAB form); a and b alternate, one of them one entry longer."""
    if abs(len(a) - len(b)) != 1:
        raise ValueError("a splitting alternates: one sequence must be one entry longer")
    first, second = (a, b) if len(a) > len(b) else (b, a)
    flow_1, flow_2 = (A_FLOW, B_FLOW) if len(a) > len(b) else (B_FLOW, A_FLOW)
    steps = [(flow_1, w) for w in first]
    for i, w in enumerate(second):
        steps.insert(2 * i + 1, (flow_2, w))
    return merged((part, w * x) for flow, w in steps for part, x in flow)


def palindrome(half, length: int) -> tuple[float, ...]:
    """A symmetric sequence of `length` entries from its first ceil(length / 2)."""
    half = tuple(half)
    if len(half) != (length + 1) // 2:
        raise ValueError(f"{len(half)} entries do not make half of a palindrome of {length}")
    return half + half[: length // 2][::-1]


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
