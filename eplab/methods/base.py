"""What a method is: data. A composition of exact flows, or a Runge-Kutta tableau.

Every kind of method says what the compiled core needs of it (eplab.codegen, eplab.engine
ask it, as scipy's solvers say what an OdeSolver can do):

- `unit`: the translation unit it runs on, "compositions" (the system's one unit, whose
  compositions read their flows from a table) or "own" (a unit of its own, whose C the method
  writes: `c_kernels(system, names) -> (functions, kinds of kernel)`);
- `table_flows`: the flows its flow table is filled from, one segment after another;
- `entry(use, n, samples, cores)`: the entry point of eplab/core/drivers.c that a use calls
  for n orbits (with samples or without, on that many cores), or None if it cannot;
- `self_stepping`: whether it picks its own steps (Taylor's), and so a series order.

A new kind of method is one file with these.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

# what a fixed-step method's uses call: one orbit at a time; a composition's in blocks
FIXED = {"orbits": "run_fixed", "returns": "run_returns", "tangents": "run_tangents"}
ADAPTIVE = {"orbits": "run_adaptive", "tangents": "run_adaptive_tangents"}


def fixed_entry(use: str, n: int, samples: bool, cores: int, blocks: bool) -> str | None:
    """A fixed-step method's entry point for a use. With blocks (a composition's flows, each
    one SIMD loop over the orbits): an ensemble without samples, the section map's returns
    where a core gets two or more orbits, and tangent vectors."""
    if blocks and use == "orbits" and n > 1 and not samples:
        return "run_blocks"
    if blocks and use == "returns" and -(-n // cores) >= 2:
        return "run_block_returns"
    if blocks and use == "tangents":
        return "run_tangent_blocks"
    return FIXED.get(use)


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

    unit = "compositions"
    self_stepping = False

    @property
    def table_flows(self) -> tuple[tuple[tuple[str, float], ...], ...]:
        return (self.flows,)

    def entry(self, use: str, n: int = 1, samples: bool = False, cores: int = 1) -> str | None:
        return fixed_entry(use, n, samples, cores, blocks=True)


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


# H = A + eps B with A = H2, exact rotations (the part H^3), and eps B = H^1 + H^2, which has
# two exact flows. A B step of b h is one of two things:
# - splitting(): a reversible Strang step H^2(b h/2) H^1(b h) H^2(b h/2), the exact flow of a
#   B~ = B + O(eps^2 b^2 h^2), the same for every step: the method is the ABA method of A + eps B~,
#   with its eps-structure and its correctors, at the price of O(eps^3 h^2) (Laskar & Robutel's family).
# - chi_splitting(): McLachlan's chi/chi* form, chi(h) the flows of H^3, H^2, H^1 in turn,
#   chi*(h) its adjoint, the method chi(alpha_1 h) chi*(alpha_2 h) ...; for two parts that is
#   the ABA method itself, for three it keeps the method's order in h (R. I. McLachlan, Commun.
#   Comput. Phys. 31 (2022) 987; pyhamsys steps its methods so); but it leaves an O(eps^2 h^2)
#   term that no corrector removes, so the SABA family keeps Strang steps (docs/methods.md has
#   the measured orders).
B_STEP = strang_flows("H2", "H1")  # reversible: its step at -b undoes the one at b
CHI_ABA = ("H3", "H2", "H1")  # A first: the A steps fall where chi* meets chi
CHI_BAB = ("H1", "H2", "H3")  # B first


def _alternating(a, b) -> tuple[list[float], bool]:
    """The steps a_1, b_1, a_2, ... (ABA) or b_1, a_1, b_2, ... (BAB, when b is longer)."""
    if abs(len(a) - len(b)) != 1:
        raise ValueError("a splitting alternates: one sequence must be one entry longer")
    first, second = (a, b) if len(a) > len(b) else (b, a)
    return [x for pair in zip(first, second) for x in pair] + [first[-1]], len(a) > len(b)


def splitting(a, b) -> tuple[tuple[str, float], ...]:
    """exp(a_1 h A) exp(b_1 h eps B) exp(a_2 h A) ... (ABA form), or with b first when b is
    the longer sequence (BAB form); every B step a reversible Strang step."""
    steps, a_first = _alternating(a, b)
    parts = ((("H3", 1.0),), B_STEP) if a_first else (B_STEP, (("H3", 1.0),))
    return merged((p, w * f) for k, w in enumerate(steps) for p, f in parts[k % 2])


def chi_splitting(a, b) -> tuple[tuple[str, float], ...]:
    """The same method in chi/chi* form: the steps w = (a_1, b_1, a_2, ...) are the sums of
    neighbouring alphas, w_1 = alpha_1, w_k = alpha_(k-1) + alpha_k, w_last = alpha_last."""
    steps, a_first = _alternating(a, b)
    alphas = [steps[0]]
    for w in steps[1:-1]:
        alphas.append(w - alphas[-1])
    if abs(alphas[-1] - steps[-1]) > 1e-14:
        raise ValueError("the A and the B steps must each sum to one")
    if steps == steps[::-1]:  # the recursion rounds from one end: symmetric again, to the last bit
        alphas = [(x + y) / 2 for x, y in zip(alphas, alphas[::-1])]
    chi = CHI_ABA if a_first else CHI_BAB
    maps = (chi if k % 2 == 0 else chi[::-1] for k in range(len(alphas)))
    return merged((part, alpha) for alpha, parts in zip(alphas, maps) for part in parts)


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

    unit = "own"
    self_stepping = False
    table_flows = ()

    @property
    def adaptive(self) -> bool:
        return self.b_hat is not None

    @property
    def stages(self) -> int:
        return len(self.b)

    def entry(self, use: str, n: int = 1, samples: bool = False, cores: int = 1) -> str | None:
        return ADAPTIVE.get(use) if self.adaptive else fixed_entry(use, n, samples, cores, blocks=False)

    def c_kernels(self, system, names) -> tuple[list[str], tuple[str, ...]]:
        """Its stages in C, with only the non-zero entries (eplab.codegen.runge_kutta_kernels)."""
        from eplab.codegen import NO_TABLE, runge_kutta_kernels

        has = ("EPLAB_HAS_STEP", "EPLAB_HAS_PAIR") if self.adaptive else ("EPLAB_HAS_STEP",)
        return [*NO_TABLE, *runge_kutta_kernels(self, system.dimension)], has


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
