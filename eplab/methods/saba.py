"""Laskar & Robutel's SABA_n, SBAB_n and the corrected SABAC_n for H = A + eps B (n = 1..4;
SABAC_n to n = 8).

SABA_n kicks by eps B at the Gauss-Legendre nodes of the step with their weights and moves
by A across the gaps; SBAB_n does the same at the Gauss-Lobatto nodes, so it kicks first and
last: all steps positive. Global error O(eps h^(2n) + eps^2 h^2) (Laskar & Robutel's
tau^(2n) eps + tau^2 eps^2); SABAC_n = C SABA_n C removes the eps^2 h^2 term, leaving
O(eps h^(2n) + eps^2 h^4). B = H^1 + H^2 steps by reversible Strang steps (eplab.methods.base),
which add O(eps^3 h^2).

J. Laskar & P. Robutel, Celest. Mech. Dyn. Astron. 80 (2001) 39, sec. 2-4 (the family is
McLachlan's, BIT 35 (1995) 258). The nodes are computed, not typed; tests check them and the
correctors' g against REBOUND's tables (src/integrator_saba.c).

The corrector C = exp(-(g/2) h^3 L_{{A,eps B},eps B}) is a kick only when B depends on the
positions alone; here B holds g(Z) P_phi^2. So C is built from the flows themselves: the
group commutator K(x, y) = A(x) B(y) A(-x) B(-y) has logarithm x y [A,B] + (x^2 y [A,[A,B]]
- x y^2 [[A,B],B]) / 2 + O(4) (BCH); in K(x, y) K(x, -y) every term odd in y cancels, leaving
-x y^2 [[A,B],B] + O(x^2 y^2). With x = y = (g/2)^(1/3) h that is C, up to O(eps^2 h^4), and
symplectic, as every flow is. Its sign was fixed by measurement (the other one doubles the
eps^2 h^2 term). After the step C runs backwards (its flows reversed: C(-h)^(-1), the same C to
leading order), so that SABAC_n is a palindrome, time-symmetric. It costs four B steps and
four rotations, twice a step.
"""

import numpy as np
from numpy.polynomial import legendre

from eplab.methods.base import B_STEP, Composition, merged, splitting


def gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of the n-point Gauss-Legendre rule on [0, 1]."""
    x, w = legendre.leggauss(n)
    return (x + 1) / 2, w / 2


def gauss_lobatto(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of the (n + 1)-point Gauss-Lobatto rule on [0, 1]: the ends and the
    roots of P_n', weights 2 / (n (n + 1) P_n(x)^2) on [-1, 1]."""
    p_n = legendre.Legendre.basis(n)
    x = np.concatenate([[-1.0], np.sort(p_n.deriv().roots().real), [1.0]])
    return (x + 1) / 2, 1.0 / (n * (n + 1) * p_n(x) ** 2)


def palindromic(a: np.ndarray) -> tuple[float, ...]:
    """Symmetrised to the last bit: the method must be a palindrome exactly, or it loses its
    time symmetry (the rules are symmetric, their rounded gaps not quite)."""
    return tuple(float(x) for x in (a + a[::-1]) / 2)


def corrector_coefficient(kicks, times) -> float:
    """g = (1/6 - sum_(i<j) b_i b_j (t_j - t_i)) / 2 for kicks b_i at times t_i of the step
    (Laskar & Robutel 2001; REBOUND computes the same in reb_saba_cc)."""
    n = len(kicks)
    pairs = sum(kicks[i] * kicks[j] * (times[j] - times[i]) for i in range(n) for j in range(i + 1, n))
    return (1.0 / 6.0 - pairs) / 2.0


def corrector(g: float) -> tuple[tuple[str, float], ...]:
    """exp(-(g/2) h^3 L_{{A,eps B},eps B}) as K(x, x) K(x, -x), x = (g/2)^(1/3)."""
    x = (g / 2) ** (1 / 3)
    A = lambda t: (("H3", t),)
    B = lambda t: tuple((p, t * f) for p, f in B_STEP)
    return merged((*A(x), *B(x), *A(-x), *B(-x), *A(x), *B(-x), *A(-x), *B(x)))


def saba(n: int) -> Composition:
    c, w = gauss_legendre(n)
    gaps = np.diff(np.concatenate([[0.0], c, [1.0]]))
    return Composition(
        name=f"saba{n}",
        order=2,
        flows=splitting(palindromic(gaps), palindromic(w)),
        source=f"Laskar & Robutel (2001) SABA{n}: kicks at the {n} Gauss-Legendre nodes",
        eps_orders=(2 * n, 2, 2),
    )


def sbab(n: int) -> Composition:
    c, w = gauss_lobatto(n)
    return Composition(
        name=f"sbab{n}",
        order=2,
        flows=splitting(palindromic(np.diff(c)), palindromic(w)),
        source=f"Laskar & Robutel (2001) SBAB{n}: kicks at the {n + 1} Gauss-Lobatto nodes",
        eps_orders=(2 * n, 2, 2),
    )


def sabac(n: int) -> Composition:
    c, w = gauss_legendre(n)
    C = corrector(corrector_coefficient(w, c))
    return Composition(
        name=f"sabac{n}",
        order=2,
        flows=merged((*C, *saba(n).flows, *C[::-1])),
        source=f"Laskar & Robutel (2001) SABAC{n}: SABA{n} between two correctors",
        eps_orders=(2 * n, 4, 2),
    )


SABA = tuple(saba(n) for n in range(1, 5))
SBAB = tuple(sbab(n) for n in range(1, 5))
# the rules hold for every n, and so does the corrector's g: beyond the paper's and REBOUND's
# n = 4, SABAC_n's eps h^(2n) falls further below its eps^2 h^4 (measured in docs/work-precision.md)
SABAC = tuple(sabac(n) for n in range(1, 9))
