"""Systems beyond the paper, each written from its Hamiltonian (eplab.model): by name.

- henon-heiles: H = (p_x^2 + p_y^2)/2 + (x^2 + y^2)/2 + x^2 y - y^3/3 (Henon & Heiles,
  Astron. J. 69 (1964) 73), escape energy 1/6, section x = 0 upward in (y, p_y);
- henon-heiles-separable: the cubic term + y^3/3 in place of - y^3/3, which separates in
  u, v = (y +- x)/sqrt 2 into two one-dimensional oscillators, bounded and integrable below
  E = 1/12 (the C/D = -1 case of Chang, Tabor & Weiss, J. Math. Phys. 23 (1982) 531);
- toda: the periodic Toda lattice of three particles, H = sum p_i^2/2 + sum exp(q_i - q_(i+1)) - 3
  (M. Toda, J. Phys. Soc. Japan 22 (1967) 431), integrable with Henon's third integral
  (M. Henon, Phys. Rev. B 9 (1974) 1921), which `toda_integrals` gives;
- swinging-spring: the three-dimensional elastic pendulum, a unit mass on a spring of
  stiffness k and rest length l0 under gravity g (z downward), H = |p|^2/2 + k (r - l0)^2/2 - g z
  + g l0 + g^2/(2k), the constant making H = 0 at the hanging equilibrium; by default at its 2:1
  resonance: hanging length l = l0 + g/k = 1, spring frequency sqrt(k) = 2 sqrt(g / l) (Holm &
  Lynch, SIAM J. Appl. Dyn. Syst. 1 (2002) 44). The paper's elastic pendulum is its planar
  restriction.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from eplab.arguments import shown
from eplab.errors import EplabError

if TYPE_CHECKING:
    import sympy as sp

    from eplab.system import System

# sympy loads when a system is made, not when its name is looked up (every recipe's resolve)


def henon_heiles(cubic: int = -1) -> System:
    import sympy as sp

    from eplab.system import System

    x, y, px, py = sp.symbols("x y p_x p_y", real=True)
    H = (px**2 + py**2) / 2 + (x**2 + y**2) / 2 + x**2 * y + cubic * y**3 / 3
    return System("henon-heiles" if cubic < 0 else "henon-heiles-separable", H, (x, y), (px, py))


def toda() -> System:
    import sympy as sp

    from eplab.system import System

    q = sp.symbols("q1:4", real=True)
    p = sp.symbols("p1:4", real=True)
    H = sum(pi**2 for pi in p) / 2 + sum(sp.exp(q[i] - q[(i + 1) % 3]) for i in range(3)) - 3
    return System("toda", H, q, p)


def toda_integrals(system: System) -> tuple[sp.Expr, ...]:
    """The Toda lattice's total momentum and Henon's third integral
    I3 = p1 p2 p3 - p1 e^(q2 - q3) - p2 e^(q3 - q1) - p3 e^(q1 - q2), in involution with H."""
    import sympy as sp

    (q1, q2, q3), (p1, p2, p3) = system.q, system.p
    momentum = p1 + p2 + p3
    third = p1 * p2 * p3 - p1 * sp.exp(q2 - q3) - p2 * sp.exp(q3 - q1) - p3 * sp.exp(q1 - q2)
    return momentum, third


def swinging_spring(k: float = 4.0, l0: float = 0.75, g: float = 1.0) -> System:
    import sympy as sp

    from eplab.system import System

    x, y, z, px, py, pz = sp.symbols("x y z p_x p_y p_z", real=True)
    K, L0, G = sp.symbols("k l_0 g", positive=True)
    r = sp.sqrt(x**2 + y**2 + z**2)
    H = (px**2 + py**2 + pz**2) / 2 + K * (r - L0) ** 2 / 2 - G * z + G * L0 + G**2 / (2 * K)
    return System("swinging-spring", H, (x, y, z), (px, py, pz), ((G, g), (K, k), (L0, l0)))


MODELS = {
    "henon-heiles": henon_heiles,
    "henon-heiles-separable": lambda: henon_heiles(cubic=1),
    "toda": toda,
    "swinging-spring": swinging_spring,
}


def get(name: str) -> System:
    """A shipped system by its name (MODELS)."""
    try:
        return MODELS[name]()
    except KeyError:
        raise EplabError(f"unknown model {shown(name)}; known: {', '.join(MODELS)}") from None
