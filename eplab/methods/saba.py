"""Laskar & Robutel's SABA_n and SBAB_n for H = A + eps B (n = 1..4): all steps positive.

SABA_n kicks by eps B at the Gauss-Legendre nodes of the step with their weights and moves
by A across the gaps; SBAB_n does the same at the Gauss-Lobatto nodes, so it kicks first and
last. Global error O(eps h^(2n) + eps^2 h^2) (Laskar & Robutel's tau^(2n) eps + tau^2 eps^2);
B = H^1 + H^2 enters by the chi/chi* form (eplab.methods.base).

J. Laskar & P. Robutel, Celest. Mech. Dyn. Astron. 80 (2001) 39, sec. 2 and 3 (the family
is McLachlan's, BIT 35 (1995) 258). The nodes are computed, not typed; tests check them
against REBOUND's tables (src/integrator_saba.c).

Their correctors exp(-g eps^2 h^3 L_{{A,B},B} / 2) are kicks only when B depends on the
positions alone. Here B = H^1 + g(Z) P_phi^2 depends on P_phi, so {{A, B}, B} has no
explicit flow and the corrected methods SABAC_n are not offered.
"""

import numpy as np
from numpy.polynomial import legendre

from eplab.methods.base import Composition, splitting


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


def saba(n: int) -> Composition:
    c, w = gauss_legendre(n)
    gaps = np.diff(np.concatenate([[0.0], c, [1.0]]))
    return Composition(
        name=f"saba{n}",
        order=2,
        flows=splitting(palindromic(gaps), palindromic(w)),
        source=f"Laskar & Robutel (2001) SABA{n}: kicks at the {n} Gauss-Legendre nodes",
        eps_orders=(2 * n, 2),
    )


def sbab(n: int) -> Composition:
    c, w = gauss_lobatto(n)
    return Composition(
        name=f"sbab{n}",
        order=2,
        flows=splitting(palindromic(np.diff(c)), palindromic(w)),
        source=f"Laskar & Robutel (2001) SBAB{n}: kicks at the {n + 1} Gauss-Lobatto nodes",
        eps_orders=(2 * n, 2),
    )


SABA = tuple(saba(n) for n in range(1, 5))
SBAB = tuple(sbab(n) for n in range(1, 5))
