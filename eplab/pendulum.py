"""The elastic pendulum at one resonance and one eps, and the system it runs on.

The Hamiltonian itself, its expansion and its splitting are derived symbolically in
eplab.hamiltonian; Model.system gives it to the engine of systems (eplab.system, eplab.engine)
as any Hamiltonian is given, its parameters eps, w_z and w_phi staying symbols there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, partial

import numpy as np

from eplab.arguments import shown
from eplab.errors import EplabError

MODELS = ("truncated", "full")


@dataclass(frozen=True)
class Resonance:
    """w_z : w_phi = m : n, with the T-symmetry rule for the resonance order N
    (Tuwankotta & Quispel sec. 2: T removes the odd powers of Phi)."""

    m: int
    n: int

    def __post_init__(self):
        if self.m < 1 or self.n < 1 or math.gcd(self.m, self.n) != 1:
            raise EplabError(f"resonance {self.m}:{self.n} must be m:n with positive coprime integers")

    @classmethod
    def parse(cls, text: str) -> Resonance:
        parts = str(text).split(":")
        if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
            raise EplabError(f"resonance {shown(text)} must be m:n with positive coprime integers, e.g. 4:1")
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


def pendulum_system(name: str, full: bool, degree: int, values: tuple[float, float, float]):
    """The System of Model.system: the paper's H (truncated at `degree`, or the full one) on the
    state (Z, Phi, P_z, P_phi), its parameters eps, w_phi, w_z at `values`."""
    from eplab import hamiltonian as ham
    from eplab.system import System

    H = ham.full_splitting().total if full else ham.truncated_hamiltonian(degree)
    parameters = tuple(zip((ham.eps, ham.w_phi, ham.w_z), values))
    return System(name, H, ham.STATE[:2], ham.STATE[2:], parameters)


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

    def __reduce__(self):  # pickled without its compiled kernels, which load again where it lands
        return Model, (self.resonance, self.eps, self.degree, self.w, self.full)

    @property
    def frequencies(self) -> np.ndarray:
        return np.array(self.w if self.w is not None else (self.resonance.m, self.resonance.n), dtype=float)

    @property
    def structure(self) -> int | str:
        """What the compiled code depends on: the truncation degree, or "full"."""
        return "full" if self.full else self.degree

    @cached_property
    def system(self):
        """This model as a system of eplab.model, which every method runs on: its Hamiltonian
        (truncated, or the full one in closed form), the state (Z, Phi, P_z, P_phi) and the
        section Z = 0 upward. The splitting it derives is the paper's: the rotations of H^3 = H2,
        the kick of H^1 and the shear g(Z) P_phi^2 of H^2. A Family keyed by the structure and
        the code that expands H: the expansion runs only where the expressions are needed."""
        from eplab import kernels
        from eplab.system import Family

        name = "elastic-pendulum-full" if self.full else f"elastic-pendulum-degree-{self.degree}"
        wz, wp = map(float, self.frequencies)
        values = (float(self.eps), wp, wz)  # eps, w_phi, w_z: by name, as eplab.model orders them
        key = f"{name}\0{kernels.code_digest(('hamiltonian.py', 'pendulum.py'))}"
        return Family(name, key, 2, values, partial(pendulum_system, name, self.full, self.degree, values))

    def energy(self, states: np.ndarray) -> np.ndarray:
        """Compiled H at each row of an (n, 4) array of states."""
        from eplab import engine

        return engine.energy(self.system, states)

    def h2(self, state) -> float:
        wz, wp = self.frequencies
        zz, ph, pz, pp = state
        return 0.5 * (wz * (zz * zz + pz * pz) + wp * (ph * ph + pp * pp))

    def in_section(self, energy: float, Phi0: float, P_phi0: float, surface: str = "H2") -> np.ndarray:
        """The point of Sigma = {Z = 0, P_z > 0} above (Phi0, P_phi0) on H2 = energy (the paper's
        choice) or, with surface "H", on the energy surface of the integrated Hamiltonian."""
        return self.on_surface(energy, 0.0, Phi0, P_phi0, surface)

    @property
    def energy_reach(self) -> float:
        """The energy at which the spring's amplitude on H2 = E, eps sqrt(2 E) / w_z, reaches 1."""
        return float(0.5 * (self.frequencies[0] / self.eps) ** 2)

    def check_energy(self, energy: float) -> None:
        """Refuse an energy at which the spring could pass through the pivot: on H2 = E the
        spring's amplitude is |z| <= eps sqrt(2 E) / w_z (z = eps Z / sqrt(w_z)), and r = l0 (1 + z)
        needs z > -1, where the expansion of H means anything."""
        reach = self.eps * math.sqrt(2.0 * abs(energy)) / self.frequencies[0]
        if not abs(energy) < self.energy_reach:
            raise EplabError(f"energy {energy:g} is too high for eps = {self.eps}: the spring's amplitude "
                             f"eps sqrt(2 E) / w_z = {reach:.3g} must stay below 1")  # fmt: skip

    def on_surface(self, energy: float, Z0: float, Phi0: float, P_phi0: float, surface: str = "H2") -> np.ndarray:
        """State (Z0, Phi0, P_z > 0, P_phi0) on H2 = energy or, with surface "H", on H = energy.

        P_z enters the Hamiltonian only as w_z P_z^2 / 2 (its kinetic term; sympy's expansion
        keeps it so), so P_z solves in closed form on either surface.
        """
        self.check_energy(energy)
        if surface == "H2":
            return self.on_h2_surface(energy, Z0, Phi0, P_phi0)
        if surface != "H":
            raise EplabError(f"surface = {shown(surface)} must be 'H2' or 'H'")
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
        wz, wp = map(float, self.frequencies)  # Python floats, and no **: a huge start gives inf, not an exception
        pz2 = (2.0 * energy - wz * Z0 * Z0 - wp * (Phi0 * Phi0 + P_phi0 * P_phi0)) / wz
        if not pz2 > 0.0:
            raise EplabError(
                f"start point (z={Z0}, phi={Phi0}, p_phi={P_phi0}) is off the energy surface "
                f"H2 = {energy}: p_z^2 = {pz2:.6g} < 0"
            )
        return np.array([Z0, Phi0, math.sqrt(pz2), P_phi0])
