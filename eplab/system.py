"""A Hamiltonian system given as a sympy expression: its field, Jacobian, splitting and section.

Everything the compiled kernels run on is derived here from H(q, p) by sympy:

- the vector field f = (dH/dp, -dH/dq) on the state (q..., p...), and its Jacobian, for the
  Runge-Kutta, adaptive and tangent methods;
- a splitting H = A + B_1 + ... into parts with exact flows, for the compositions. A is
  either a sum of uncoupled oscillators a_k q_k^2 + b_k p_k^2 (exact rotations) or the
  kinetic energy T(p); every B part is a shear, a part whose field is constant along its own
  flow (Df f = 0), so that its flow for time t is x + t f(x) exactly. The potential V(q)
  (kicks), a kinetic T(p) (drifts) and the elastic pendulum's g(q) p^2 are shears;
- the section g(q, p) = 0, crossed in a given direction, default q[0] = 0 upward;
- the reversing symmetries among the sign flips of coordinates.

Symbols of H other than q and p are parameters: they stay symbols in the compiled code and
take their values at run time, so that a new value compiles nothing.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from eplab.arguments import ArgumentTypeError, ArgumentValueError, shown
from eplab.errors import EplabError
from eplab.symbolic import sp

ROTATION, SHEAR = "rotation", "shear"
SPLITTINGS = ("auto", "rotation", "kinetic")
MAX_DEGREES = 12  # of freedom: the compiled code is straight-line in every coordinate


class SplitError(EplabError):
    """H has no splitting into exactly solvable parts: the compositions cannot run it."""


class NoRotation(SplitError):
    """H's quadratic part is no set of uncoupled oscillators to rotate by."""


@dataclass(frozen=True)
class Part:
    """One exactly solvable part of H: a rotation (A, uncoupled oscillators) or a shear."""

    kind: str
    expression: sp.Expr
    name: str  # what the part is, in the field's words: "rotation", "kick", "drift", "shear"


@dataclass(frozen=True)
class Splitting:
    """H = A + B_1 + ... + B_m: A solved exactly (a rotation or a drift), each B_k a shear.

    The compositions of eplab.methods are written on the parts H3 (A), H1 and H2 (the
    perturbation's two parts, as in the elastic pendulum): H1 is B_1 and H2 is B_2, or no
    flow at all when H has one perturbation part.
    """

    a: Part
    b: tuple[Part, ...]

    @property
    def parts(self) -> tuple[Part, ...]:
        return (self.a, *self.b)


def _unpickled(name, texts, q, p, parameters, direction, splitting_kind) -> System:
    # eval(srepr(e)) gives e back (sympy's promise for srepr); unevaluated, the trees as they were
    import sympy

    with sp.evaluate(False):
        hamiltonian, section = (None if t is None else eval(t, vars(sympy)) for t in texts)
    return System(name, hamiltonian, q, p, parameters, section, direction, splitting_kind)


def _free_of(expr, symbols) -> bool:
    return not (expr.free_symbols & set(symbols))


@dataclass(frozen=True, eq=False)
class System:
    """H(q, p) with its parameters' values; see eplab.model for how a user makes one."""

    name: str
    hamiltonian: sp.Expr
    q: tuple[sp.Symbol, ...]
    p: tuple[sp.Symbol, ...]
    parameters: tuple[tuple[sp.Symbol, float], ...] = ()
    section: sp.Expr | None = None  # g(q, p); default q[0]
    direction: int = 1  # crossed with dg/dt of this sign
    splitting_kind: str = "auto"

    def __post_init__(self):
        if not isinstance(self.hamiltonian, sp.Expr):
            raise ArgumentTypeError(f"the Hamiltonian must be a sympy expression, got {shown(self.hamiltonian)}")
        for side, symbols in (("q", self.q), ("p", self.p)):
            if not symbols or not all(isinstance(s, sp.Symbol) for s in symbols):
                raise ArgumentTypeError(f"{side} must be a list of sympy symbols, got {shown(symbols)}")
        if len(self.q) != len(self.p):
            raise ArgumentValueError(f"q has {len(self.q)} coordinates and p {len(self.p)}: they must pair up")
        if len(set(self.state)) != len(self.state):
            raise ArgumentValueError(f"the coordinates {shown(self.state)} repeat a symbol")
        if len(self.q) > MAX_DEGREES:
            raise ArgumentValueError(f"{len(self.q)} degrees of freedom; at most {MAX_DEGREES}")
        given = {s for s, _ in self.parameters}
        unknown = self.hamiltonian.free_symbols - set(self.state) - given
        if unknown:
            names = ", ".join(sorted(map(str, unknown)))
            raise ArgumentValueError(f"H has symbols {names} that are neither coordinates nor given parameters")
        for symbol, value in self.parameters:
            if not math.isfinite(value):
                raise ArgumentValueError(f"parameter {symbol} = {value} must be finite")
        if self.section is not None and not (self.section.free_symbols <= set(self.state) | given):
            raise ArgumentValueError(f"the section {self.section} is not a function of the state and parameters")
        if self.direction not in (1, -1):
            raise ArgumentValueError(f"direction = {shown(self.direction)} must be +1 (upward) or -1 (downward)")
        if self.splitting_kind not in SPLITTINGS:
            raise ArgumentValueError(f"splitting = {shown(self.splitting_kind)} must be one of {', '.join(SPLITTINGS)}")

    def __reduce__(self):
        """Pickled (to a compiling process, a dask worker) without its derived, cached parts. The
        expressions go as their srepr, rebuilt unevaluated: sympy's own pickling evaluates them
        again, which can reorder the terms of an expression built otherwise (an expansion), and
        then the other process would write and look for another module."""
        texts = (sp.srepr(self.hamiltonian), None if self.section is None else sp.srepr(self.section))
        return _unpickled, (self.name, texts, self.q, self.p, self.parameters, self.direction, self.splitting_kind)

    # ------------------------------------------------------------ the state and its field

    @property
    def degrees(self) -> int:
        return len(self.q)

    @property
    def dimension(self) -> int:
        return 2 * len(self.q)

    @property
    def state(self) -> tuple[sp.Symbol, ...]:
        """The state vector's symbols, laid out (q..., p...)."""
        return (*self.q, *self.p)

    @property
    def symbols(self) -> tuple[sp.Symbol, ...]:
        """The parameters in the order of the coefficient vector c."""
        return tuple(s for s, _ in self.parameters)

    @property
    def values(self) -> tuple[float, ...]:
        return tuple(float(v) for _, v in self.parameters)

    @cached_property
    def field(self) -> tuple[sp.Expr, ...]:
        """Hamilton's equations: dq/dt = dH/dp, dp/dt = -dH/dq."""
        H = self.hamiltonian
        return (*(sp.diff(H, p) for p in self.p), *(-sp.diff(H, q) for q in self.q))

    @cached_property
    def jacobian(self) -> sp.Matrix:
        return sp.Matrix(self.field).jacobian(self.state)

    @cached_property
    def surface(self) -> sp.Expr:
        """The section function g(q, p)."""
        return self.q[0] if self.section is None else self.section

    @cached_property
    def surface_rate(self) -> sp.Expr:
        """dg/dt = grad g . f along the flow."""
        return sp.Add(*(sp.diff(self.surface, x) * f for x, f in zip(self.state, self.field)))

    @cached_property
    def digest(self) -> str:
        """What the compiled code follows from: the expressions (srepr), not their values."""
        parts = [sp.srepr(e) for e in (self.hamiltonian, *self.state, *self.symbols, self.surface)]
        parts += [str(self.direction), self.splitting_kind]
        return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]

    # ------------------------------------------------------------ the splitting

    @cached_property
    def splitting(self) -> Splitting:
        """The parts with exact flows (module docstring); SplitError names a term that fits none."""
        kinds = ("rotation", "kinetic") if self.splitting_kind == "auto" else (self.splitting_kind,)
        failures = []
        for kind in kinds:
            try:
                return self._split(kind)
            except SplitError as e:
                failures.append(e)
        # with no oscillators, why the kinetic splitting failed is the news
        raise failures[1] if isinstance(failures[0], NoRotation) and len(failures) > 1 else failures[0]

    def _terms(self, expression) -> list[sp.Expr]:
        """The terms of an expression that depend on the state (a constant moves nothing)."""
        state = set(self.state)
        return [t for t in sp.Add.make_args(sp.expand(expression)) if t.free_symbols & state]

    def _split(self, kind: str) -> Splitting:
        """A, then the rest of H: its terms free of the momenta (the kick of a potential) and its
        terms with momenta, one shear if together they are one, else a drift and a shear."""
        if kind == "rotation":
            a = Part(ROTATION, self._oscillators(), "rotation")
        else:
            kinetic = [t for t in self._terms(self.hamiltonian) if _free_of(t, self.q)]
            if not kinetic:
                raise SplitError("H has no kinetic part T(p) to drift by")
            a = Part(SHEAR, sp.Add(*kinetic), "drift")
        rest = self._terms(self.hamiltonian - a.expression)
        potential = [t for t in rest if _free_of(t, self.p)]
        moving = [t for t in rest if not _free_of(t, self.p)]
        b = [Part(SHEAR, sp.Add(*potential), "kick")] if potential else []
        if moving and self._is_shear(sp.Add(*moving)):
            b.append(Part(SHEAR, sp.Add(*moving), "drift" if all(_free_of(t, self.q) for t in moving) else "shear"))
        elif moving:
            kinetic = [t for t in moving if _free_of(t, self.q)]
            mixed = [t for t in moving if not _free_of(t, self.q)]
            for group, name in ((kinetic, "drift"), (mixed, "shear")):
                if not group:
                    continue
                if not self._is_shear(sp.Add(*group)):
                    bad = next((t for t in group if not self._is_shear(t)), group[0])
                    raise SplitError(f"the term {bad} of H has no exact flow: its field changes along it "
                                     "(only the Runge-Kutta and adaptive methods run this H)")  # fmt: skip
                b.append(Part(SHEAR, sp.Add(*group), name))
        if len(b) > 2:
            raise SplitError(f"H splits into {len(b)} perturbation parts ({', '.join(p.name for p in b)}); "
                             "the compositions take at most two")  # fmt: skip
        return Splitting(a, tuple(b))

    def _oscillators(self) -> sp.Expr:
        """A = sum_k a_k q_k^2 + b_k p_k^2: H's quadratic part at the origin (its Hessian there),
        or where H is not smooth at the origin, its quadratic monomials; uncoupled and positive."""
        H = self.hamiltonian
        origin = dict.fromkeys(self.state, 0)
        hessian = [[sp.diff(H, u, v).subs(origin) for v in self.state] for u in self.state]
        if all(e.is_finite for row in hessian for e in row):
            coupled = [(u, v) for i, u in enumerate(self.state) for j, v in enumerate(self.state)
                       if i < j and sp.simplify(hessian[i][j]) != 0]  # fmt: skip
            if coupled:
                u, v = coupled[0]
                raise NoRotation(f"the quadratic part of H couples {u} and {v}: its oscillators are not uncoupled")
            squares = {x: sp.simplify(hessian[k][k] / 2) for k, x in enumerate(self.state)}
        else:
            squares = dict.fromkeys(self.state, sp.S.Zero)
            for t in self._terms(H):
                coefficient, powers = self._monomial(t)
                if coefficient is not None and sorted(powers)[-2:] == [0, 2]:
                    squares[self.state[powers.index(2)]] += coefficient
        value = dict(self.parameters)
        for q, p in zip(self.q, self.p):
            a, b = squares[q], squares[p]
            if a == 0 or b == 0:
                raise NoRotation(f"H has no oscillator a {q}^2 + b {p}^2 in its quadratic part to rotate by")
            if not (float(a.subs(value)) > 0 and float(b.subs(value)) > 0):
                raise NoRotation(f"the oscillator {a} {q}^2 + {b} {p}^2 is not positive definite")
        return sp.Add(*(c * x**2 for x, c in squares.items()))

    def _monomial(self, term):
        """(coefficient, exponents) of a term that is a monomial in the state with a coefficient
        free of it, else (None, None)."""
        coefficient, rest = term.as_independent(*self.state, as_Add=False)
        try:
            poly = sp.Poly(rest, *self.state)
        except sp.PolynomialError:
            return None, None
        if len(poly.terms()) != 1:
            return None, None
        return coefficient, poly.monoms()[0]

    def _is_shear(self, part: sp.Expr) -> bool:
        """Whether the part's field is constant along its own flow: Df f = 0."""
        f = sp.Matrix([*(sp.diff(part, p) for p in self.p), *(-sp.diff(part, q) for q in self.q)])
        return all(sp.simplify(e) == 0 for e in f.jacobian(self.state) * f)

    def rotations(self) -> list[tuple[int, sp.Expr, sp.Expr]]:
        """For A a rotation: per degree of freedom k, (k, omega_k, r_k) with omega_k = 2 sqrt(a b)
        and r_k = sqrt(b / a): (q_k, r_k p_k) turns by the angle omega_k t."""
        A = self.splitting.a.expression
        out = []
        for k, (q, p) in enumerate(zip(self.q, self.p)):
            a, b = A.coeff(q, 2), A.coeff(p, 2)
            out.append((k, sp.simplify(2 * sp.sqrt(a * b)), sp.simplify(sp.sqrt(b / a))))
        return out

    @cached_property
    def mode(self) -> tuple[float, float]:
        """(omega, r) of q[0]'s degree of freedom in the rotation part a q0^2 + b p0^2, at the
        parameters' values: on its own, q0(t) = q0(0) cos(omega t) + r p0(0) sin(omega t). The
        exact solution on a normal mode along which H is its quadratic part (the watch "mode")."""
        if self.splitting.a.kind != ROTATION:
            raise EplabError(f"the system {self.name} has no oscillators in its quadratic part: no mode to watch")
        _, omega, r = self.rotations()[0]
        values = dict(self.parameters)
        return float(omega.subs(values)), float(r.subs(values))

    # ------------------------------------------------------------ symmetries

    @cached_property
    def reversors(self) -> tuple[tuple[int, ...], ...]:
        """The reversing symmetries among the sign flips x -> S x of the coordinates: H(S x) = H(x)
        and S anti-commutes with the flow, which a flip does when it reverses the time (q, p) ->
        (q, -p) composed with a flip of some positions and their momenta. Each as its signs."""
        H = sp.expand(self.hamiltonian)
        found = []
        n = self.degrees
        for flips in itertools.product((1, -1), repeat=n):
            signs = (*flips, *(-f for f in flips))  # the momenta turn with time and with the flip
            image = H.subs({x: s * x for x, s in zip(self.state, signs)}, simultaneous=True)
            if sp.expand(image - H) == 0:
                found.append(signs)
        return tuple(found)

    # ------------------------------------------------------------ numbers

    @cached_property
    def _energy(self):
        return sp.lambdify((self.state, self.symbols), self.hamiltonian, modules="numpy")

    def energy(self, states) -> np.ndarray:
        """H at each row of an (n, 2 d) array of states (numpy, not compiled: for set-up)."""
        X = np.asarray(states, dtype=float).reshape(-1, self.dimension)
        return np.broadcast_to(np.asarray(self._energy(X.T, self.values), dtype=float), (X.shape[0],)).copy()

    def lift(self, points, energy: float) -> np.ndarray:
        """States on the section q[0] = 0 and the level H = energy above points given in the
        other coordinates (q[1:], p[1:]), p[0] solved with the sign of the crossing direction:
        rows of NaN where the level has no point there. Only the default section q[0] = 0 lifts."""
        if self.section is not None:
            raise EplabError("points lift onto the default section q[0] = 0 only; give full states for another section")
        d = self.degrees
        xy = np.asarray(points, dtype=float).reshape(-1, 2 * d - 2)
        X = np.zeros((len(xy), 2 * d))
        X[:, 1:d], X[:, d + 1 :] = xy[:, : d - 1], xy[:, d - 1 :]
        out = np.full_like(X, np.nan)
        for i, x in enumerate(X):
            root = self._level_momentum(x, energy)
            if root is not None:
                out[i] = x
                out[i, d] = root
        return out

    @cached_property
    def _momentum_polynomial(self):
        """H on q[0] = 0 as a function of p[0]: its coefficients, if it is a polynomial in p[0]."""
        on = self.hamiltonian.subs(self.q[0], 0)
        try:
            poly = sp.Poly(on, self.p[0])
        except sp.PolynomialError:
            return None
        rest = (*self.state[1 : self.degrees], *self.state[self.degrees + 1 :])
        return [sp.lambdify((rest, self.symbols), c, modules="math") for c in poly.all_coeffs()]

    @cached_property
    def _crossing_rate(self):
        return sp.lambdify((self.state, self.symbols), self.field[0], modules="math")

    def _level_momentum(self, x: np.ndarray, energy: float) -> float | None:
        """The p[0] with H = energy at x and dq[0]/dt of the crossing's sign, the smallest such."""
        coefficients = self._momentum_polynomial
        if coefficients is None:
            raise EplabError(f"H is not a polynomial in {self.p[0]} on q[0] = 0: give full states, not section points")
        d = self.degrees
        rest = (*x[1:d], *x[d + 1 :])
        c = [float(f(rest, self.values)) for f in coefficients]
        c[-1] -= energy
        roots = np.roots(c) if any(c[:-1]) else np.empty(0)
        real = sorted((r.real for r in roots if abs(r.imag) <= 1e-12 * max(1.0, abs(r))), key=abs)
        for r in real:
            y = x.copy()
            y[d] = r
            if self.direction * self._crossing_rate(y, self.values) > 0:
                return float(r)
        return None


class Family(System):
    """A shipped system named by a key (a family's name and structure, and the code that builds
    it) that says what it is more cheaply than its expressions: its degrees of freedom and
    parameter values are known at once, its expressions are built by `build()` at their first
    use. So a warm run finds its compiled kernels by the key, without building H in sympy.
    Pickled as the key and the builder (a module-level function, or a partial of one)."""

    def __init__(self, name: str, key: str, degrees: int, values: tuple[float, ...], build):
        for attribute, value in (("name", name), ("key", key), ("_degrees", degrees),
                                 ("_values", tuple(float(v) for v in values)), ("_build", build)):  # fmt: skip
            object.__setattr__(self, attribute, value)

    def __reduce__(self):
        return Family, (self.name, self.key, self._degrees, self._values, self._build)

    @cached_property
    def built(self) -> System:
        """The System the key stands for, its parameters' values this family's."""
        system = self._build()
        if system.degrees != self._degrees or system.values != self._values:
            raise AssertionError(f"{self.name}: built with {system.degrees} degrees and values {system.values}")
        return system

    hamiltonian = property(lambda self: self.built.hamiltonian)
    q = property(lambda self: self.built.q)
    p = property(lambda self: self.built.p)
    parameters = property(lambda self: self.built.parameters)
    section = property(lambda self: self.built.section)
    direction = property(lambda self: self.built.direction)
    splitting_kind = property(lambda self: self.built.splitting_kind)

    @property
    def degrees(self) -> int:
        return self._degrees

    @property
    def dimension(self) -> int:
        return 2 * self._degrees

    @property
    def values(self) -> tuple[float, ...]:
        return self._values

    @cached_property
    def digest(self) -> str:
        """The key's, not the expressions': what a warm run can compute without them."""
        return hashlib.sha256(f"family\0{self.key}".encode()).hexdigest()[:16]
