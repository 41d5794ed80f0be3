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

import math
from dataclasses import dataclass
from functools import cache, cached_property

import numpy as np
import sympy as sp

from eplab.errors import EplabError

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
    """The untruncated H/eps^2 split like the expansion (physics.md): closed forms in place of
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


MODELS = ("truncated", "full")


@dataclass(frozen=True)
class Resonance:
    """w_z : w_phi = m : n, with the T-symmetry rule for the resonance order N (physics.md)."""

    m: int
    n: int

    def __post_init__(self):
        if self.m < 1 or self.n < 1 or math.gcd(self.m, self.n) != 1:
            raise EplabError(f"resonance {self.m}:{self.n} must be m:n with positive coprime integers")

    @classmethod
    def parse(cls, text: str) -> Resonance:
        parts = str(text).split(":")
        if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
            raise EplabError(f"resonance {text!r} must be m:n with positive coprime integers, e.g. 4:1")
        return cls(int(parts[0]), int(parts[1]))

    def __str__(self) -> str:
        return f"{self.m}:{self.n}"

    @property
    def order(self) -> int:
        """Lowest |k1|+|k2| with k1 w_z = k2 w_phi and k2 even (T removes odd powers of Phi)."""
        return self.m + self.n if self.m % 2 == 0 else 2 * (self.m + self.n)

    @property
    def period(self) -> int:
        """q: returns to Sigma = {Z = 0} per period of the chain (the section map turns by -n/m)."""
        return self.m

    @property
    def islands(self) -> int:
        """Islands of the chain: the Phi-power of the resonant monomial Z^a Phi^b (b w_phi = a w_z)."""
        return self.m if self.m % 2 == 0 else 2 * self.m

    @property
    def degree(self) -> int:
        """Default truncation degree: the paper keeps terms up to the resonant degree N."""
        return self.order

    @property
    def analytic_exponent(self) -> float:
        """d_eps = O(eps^((N-4)/2)) (Tuwankotta & Verhulst)."""
        return (self.order - 4) / 2


NAMED_RESONANCES = tuple(Resonance.parse(r) for r in ("4:1", "6:1", "4:3", "3:1"))


@dataclass(frozen=True)
class Model:
    """The scaled Hamiltonian of one resonance at one eps: numbers for the kernels.

    Truncated at `degree` (the paper), or with full = True the untruncated H (degree then
    only names the resonance's order). The frequencies are (w_z, w_phi) = (m, n) unless
    given; given ones must stand in m:n.
    """

    resonance: Resonance
    eps: float
    degree: int
    w: tuple[float, float] | None = None
    full: bool = False

    def __post_init__(self):
        if not 0.0 < self.eps < 1.0:
            raise EplabError(f"eps = {self.eps} must lie in (0, 1)")
        if self.degree < 3:
            raise EplabError(f"degree = {self.degree} must be at least 3 (degree 2 is uncoupled)")
        if self.w is not None:
            wz, wp = self.w
            m, n = self.resonance.m, self.resonance.n
            if not (wz > 0 and wp > 0 and abs(wz * n - wp * m) <= 1e-12 * wz * n):
                raise EplabError(f"frequencies w_z = {wz}, w_phi = {wp} are not in the ratio {self.resonance}")

    @property
    def frequencies(self) -> np.ndarray:
        return np.array(self.w if self.w is not None else (self.resonance.m, self.resonance.n), dtype=float)

    @property
    def structure(self) -> int | str:
        """What the compiled kernels depend on: the truncation degree, or "full"."""
        return "full" if self.full else self.degree

    @cached_property
    def kernels(self):
        """The compiled module for this model's structure (see eplab.kernels)."""
        from eplab.kernels import compile_model

        return compile_model(self.structure)

    @cached_property
    def coefficients(self) -> np.ndarray:
        """Values of the kernel coefficient vector c at this (w_z, w_phi, eps)."""
        from eplab.kernels import coefficient_values

        wz, wp = self.frequencies
        return coefficient_values(self.structure, wz, wp, self.eps)

    def energy(self, states: np.ndarray) -> np.ndarray:
        """Compiled H at each row of an (n, 4) array of states."""
        states = np.ascontiguousarray(states, dtype=float).reshape(-1, 4)
        return self.kernels.energy_rows(states, self.coefficients)

    def h2(self, state) -> float:
        wz, wp = self.frequencies
        zz, ph, pz, pp = state
        return 0.5 * (wz * (zz * zz + pz * pz) + wp * (ph * ph + pp * pp))

    def in_section(self, energy: float, Phi0: float, P_phi0: float, surface: str = "H2") -> np.ndarray:
        """The point of Sigma = {Z = 0, P_z > 0} above (Phi0, P_phi0) on H2 = energy (the paper's
        choice) or, with surface "H", on the energy surface of the integrated Hamiltonian."""
        return self.on_surface(energy, 0.0, Phi0, P_phi0, surface)

    def on_surface(self, energy: float, Z0: float, Phi0: float, P_phi0: float, surface: str = "H2") -> np.ndarray:
        """State (Z0, Phi0, P_z > 0, P_phi0) on H2 = energy or, with surface "H", on H = energy.

        P_z enters the Hamiltonian only as w_z P_z^2 / 2 (its kinetic term; sympy's expansion
        keeps it so), so P_z solves in closed form on either surface.
        """
        if surface == "H2":
            return self.on_h2_surface(energy, Z0, Phi0, P_phi0)
        if surface != "H":
            raise EplabError(f"surface = {surface!r} must be 'H2' or 'H'")
        rest = float(self.energy(np.array([Z0, Phi0, 0.0, P_phi0]))[0])
        pz2 = 2.0 * (energy - rest) / self.frequencies[0]
        if not pz2 > 0.0:
            raise EplabError(
                f"start point (z={Z0}, phi={Phi0}, p_phi={P_phi0}) is off the energy surface H = {energy}: "
                f"p_z^2 = {pz2:.6g} < 0"
            )
        return np.array([Z0, Phi0, math.sqrt(pz2), P_phi0])

    def on_h2_surface(self, energy: float, Z0: float, Phi0: float, P_phi0: float) -> np.ndarray:
        """State (Z0, Phi0, P_z, P_phi0) with P_z > 0 solved from H2 = energy (the paper's choice)."""
        wz, wp = self.frequencies
        pz2 = (2.0 * energy - wz * Z0**2 - wp * (Phi0**2 + P_phi0**2)) / wz
        if not pz2 > 0.0:
            raise EplabError(
                f"start point (z={Z0}, phi={Phi0}, p_phi={P_phi0}) is off the energy surface "
                f"H2 = {energy}: p_z^2 = {pz2:.6g} < 0"
            )
        return np.array([Z0, Phi0, math.sqrt(pz2), P_phi0])
