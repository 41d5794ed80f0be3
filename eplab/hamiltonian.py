"""The elastic pendulum, derived symbolically: full Hamiltonian, scaled expansion, splitting.

Everything numeric downstream (coefficients, compiled kernels) is computed from the sympy
expressions built here; no coefficient of the expansion is typed by hand.

Coordinates follow Tuwankotta & Quispel (sec. 3): physical (z, phi, p_z, p_phi) with
z = (r - l0)/l0, and scaled coordinates (Z, Phi, P_z, P_phi) with
z = eps Z/sqrt(w_z), phi = eps Phi/sqrt(w_phi), p_z = eps sqrt(w_z) P_z,
p_phi = eps sqrt(w_phi) P_phi, in which H/eps^2 = H2 + eps H3 + eps^2 H4 + ...
The paper drops the bars; its printed initial states are scaled coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import sympy as sp

# physical coordinates and parameters
z, phi, p_z, p_phi = sp.symbols("z phi p_z p_phi", real=True)
w_z, w_phi, eps = sp.symbols("omega_z omega_phi epsilon", positive=True)
# scaled coordinates (the paper's, bars dropped); the state vector order everywhere
Z, Phi, P_z, P_phi = STATE = sp.symbols("Z Phi P_z P_phi", real=True)


def full_hamiltonian() -> sp.Expr:
    """H of the elastic pendulum with sigma = m l^2 scaled to 1 (the paper's eq. (3))."""
    return (
        sp.Rational(1, 2) * (p_z**2 + p_phi**2 / (1 + z) ** 2)
        + sp.Rational(1, 2) * w_z**2 * (z + (w_phi / w_z) ** 2) ** 2
        - w_phi**2 * (1 + z) * sp.cos(phi)
    )


SCALING = {
    z: eps * Z / sp.sqrt(w_z),
    phi: eps * Phi / sp.sqrt(w_phi),
    p_z: eps * sp.sqrt(w_z) * P_z,
    p_phi: eps * sp.sqrt(w_phi) * P_phi,
}


@cache
def expansion(degree: int) -> tuple[sp.Expr, ...]:
    """(H2, H3, ..., H_degree): the homogeneous parts of H/eps^2, H_d weighted by eps^(d-2)."""
    if degree < 2:
        raise ValueError("the expansion starts at degree 2")
    H = full_hamiltonian()
    origin = {z: 0, phi: 0, p_z: 0, p_phi: 0}
    scaled = (H - H.subs(origin)).subs(SCALING, simultaneous=True)
    series = sp.expand(sp.series(scaled, eps, 0, degree + 1).removeO() / eps**2)
    return tuple(sp.factor_terms(series.coeff(eps, d - 2)) for d in range(2, degree + 1))


def truncated_hamiltonian(degree: int) -> sp.Expr:
    """H2 + eps H3 + ... + eps^(degree-2) H_degree."""
    return sum(eps ** (d - 2) * h for d, h in enumerate(expansion(degree), start=2))


@dataclass(frozen=True)
class Splitting:
    """H = H^1 + H^2 + H^3 (paper sec. 4.1), each part with an exact flow.

    H^1(Z, Phi): every position-only term; its flow kicks the momenta.
    H^2 = g(Z) P_phi^2: its flow keeps Z and P_phi.
    H^3 = H2: two harmonic rotations, by w_z t in (Z, P_z) and by w_phi t in (Phi, P_phi).
    """

    h1: sp.Expr
    g: sp.Expr
    h3: sp.Expr

    @property
    def h2(self) -> sp.Expr:
        return self.g * P_phi**2

    @property
    def total(self) -> sp.Expr:
        return self.h1 + self.h2 + self.h3


def split(hamiltonian: sp.Expr) -> Splitting:
    """Sort the monomials of a polynomial Hamiltonian into the paper's three parts.

    The quadratic part is H^3; its flow is the rotation by the frequencies of the model, which
    the tests check against the derived H2.
    """
    quadratic, h1, g = [], [], []
    for term in sp.Add.make_args(sp.expand(hamiltonian)):
        powers = sp.Poly(term, *STATE).monoms()[0]
        _kz, kphi, kpz, kpphi = powers
        if sum(powers) == 2:
            quadratic.append(term)
        elif kpz == 0 and kpphi == 0:
            h1.append(term)
        elif kpz == 0 and kphi == 0 and kpphi == 2:
            g.append(term / P_phi**2)
        else:
            raise ValueError(f"term {term} fits none of the three exactly solvable parts")
    return Splitting(h1=sp.Add(*h1), g=sp.Add(*g), h3=sp.Add(*quadratic))


@cache
def full_splitting() -> Splitting:
    """The untruncated H/eps^2 split like the expansion: closed forms in place of
    the polynomials, H^1 the potential minus its quadratic part and
    g(Z) = w_phi/2 ((1 + eps Z/sqrt(w_z))^(-2) - 1).

    1 - cos(phi) is written 2 sin^2(phi/2) before scaling, so that no O(1) constant cancels
    in an O(eps^2) energy.
    """
    H = full_hamiltonian().subs(sp.cos(phi), 1 - 2 * sp.sin(phi / 2) ** 2)
    origin = {z: 0, phi: 0, p_z: 0, p_phi: 0}
    scaled = sp.expand((H - H.subs(origin)).subs(SCALING, simultaneous=True) / eps**2)
    h3 = sp.expand(expansion(2)[0])
    g = sp.factor(scaled.coeff(P_phi, 2) - h3.coeff(P_phi, 2))
    h1 = sp.expand(scaled.subs({P_z: 0, P_phi: 0}) - h3.subs({P_z: 0, P_phi: 0}))
    return Splitting(h1=h1, g=g, h3=h3)
