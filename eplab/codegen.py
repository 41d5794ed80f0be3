"""A system's compiled module, written from its sympy expressions and a method's data.

Two kinds of module, each one readable file in the kernel cache (`eplab kernels show`):

- a system module: the contract's kernels of eplab.orbits (load, energy, field, its tangent,
  the section's surface), the exact flows of the splitting's parts and the compositions'
  step, which reads a method's flows from a table at run time, so that every composition
  runs on it without compiling anything new; then the entry points of ENTRIES it can bind;
- a module per system and Runge-Kutta tableau: its stages with only the non-zero entries,
  beside them the same tableau on the variational equations, and the same entry points.

The file name is a digest of what the text follows from: the system's expressions (srepr,
not the parameters' values), the method's data, the generating code and the versions of
sympy, numba and llvmlite.
"""

from __future__ import annotations

import re
import threading
from pathlib import Path

import sympy as sp

from eplab import kernels, orbits
from eplab.errors import EplabError
from eplab.methods.base import Composition, RungeKutta, merged
from eplab.methods.processed import Processed
from eplab.system import ROTATION, SplitError, System

OPTIONS = 'nogil=True, fastmath={"contract"}'
INLINE = f'{OPTIONS}, inline="always"'
ENTRY = f"cache=True, {OPTIONS}"
GENERATORS = ("codegen.py", "orbits.py", "flows.py", "system.py", "methods/taylor.py",
              "methods/gauss_legendre.py")
METHOD_PARTS = {"H3": 0, "H1": 1, "H2": 2}  # a composition's parts: A, then the perturbation's B_1, B_2


def _code_digest() -> str:
    return kernels.code_digest(GENERATORS)


class _Names:
    """The generated code's names: x0.. for the state, v0.. for a tangent vector, c[i] for the
    coefficients (the parameters, then the constants derived from them)."""

    def __init__(self, system: System):
        self.system = system
        D = system.dimension
        self.x = sp.symbols(f"x0:{D}", real=True)
        self.v = sp.symbols(f"v0:{D}", real=True)
        self.c = sp.IndexedBase("c")
        self.derived: list[sp.Expr] = []
        self.put = {**dict(zip(system.state, self.x)), **{s: self.c[i] for i, s in enumerate(system.symbols)}}

    def slot(self, expression: sp.Expr) -> sp.Expr:
        """A constant of the parameters as a coefficient slot, computed once per run (a number
        or a parameter itself stays as it is)."""
        expression = sp.sympify(expression)
        if expression.is_number or expression in self.system.symbols:
            return expression
        if expression not in self.derived:
            self.derived.append(expression)
        return self.c[len(self.system.symbols) + self.derived.index(expression)]

    def fold(self, e: sp.Expr) -> sp.Expr:
        """e with every constant of the parameters in a slot, so that a call computes none: a
        polynomial in the state as its monomials' common factor times the Horner form of the
        rest, one slot per coefficient; otherwise each argument folded in turn."""
        state = self.system.state
        e = sp.sympify(e)
        if not e.free_symbols & set(state):
            return self.slot(e)
        if e.is_polynomial(*state):
            monomial = lambda m: sp.Mul(*(x**k for x, k in zip(state, m)))
            common, rest = sp.Poly(e, *state).terms_gcd()
            terms = [self.slot(a) * monomial(m) for m, a in rest.terms()]
            return monomial(common) * sp.horner(sp.Add(*terms), *state)
        return e.func(*(self.fold(a) for a in e.args))

    def linear(self, J, rows) -> list[sp.Expr]:
        """(J v)_i for the rows i, each partial derivative folded apart (v is an argument)."""
        return [sp.Add(*(self.fold(J[i, j]) * v for j, v in enumerate(self.v) if J[i, j] != 0)) for i in rows]

    def code(self, expressions, folded: bool = False) -> tuple[list[str], str]:
        """Straight-line code for the expressions in the state, their parameters' constants in
        slots (unless already folded): shared subexpressions first."""
        expressions = expressions if folded else [self.fold(e) for e in expressions]
        written = [sp.sympify(e).subs(self.put, simultaneous=True) for e in expressions]
        shared, reduced = sp.cse(written, symbols=sp.numbered_symbols("t"))
        body = [f"    {s} = {sp.pycode(e, fully_qualified_modules=True)}" for s, e in shared]
        return body, ", ".join(sp.pycode(e, fully_qualified_modules=True) for e in reduced)

    def unpack(self, variables=None, name: str = "s") -> str:
        variables = self.x if variables is None else variables
        return f"    {', '.join(map(str, variables))}{',' * (len(variables) == 1)} = {name}"


def _function(name: str, args: str, body: list[str], result: str, options: str = OPTIONS, doc: str = "") -> str:
    lines = [f"@njit({options})", f"def {name}({args}):"]
    if doc:
        lines.append(f'    """{doc}"""')
    return "\n".join([*lines, *body, f"    return {result}"])


def _tuple(result: str, size: int) -> str:
    return f"({result},)" if size == 1 else f"({result})"


def _header(system: System, what: str, imports: list[str]) -> list[str]:
    state = ", ".join(map(str, system.state))
    names = ", ".join(f"x{k} = {s}" for k, s in enumerate(system.state))
    params = ", ".join(f"c[{i}] = {s}" for i, s in enumerate(system.symbols)) or "none"
    return [
        f'"""{what}, written by eplab.codegen: do not edit.',
        "",
        f"H = {system.hamiltonian}",
        f"state ({state}): {names}",
        f"parameters: {params}",
        f"section: {system.surface} = 0, crossed {'upward' if system.direction > 0 else 'downward'}",
        '"""',
        "import math",
        "",
        "import numpy as np",
        "from numba import njit",
        "",
        "from eplab import orbits",
        *imports,
        "",
        f"DIMENSION = {system.dimension}",
    ]


def _kernels(system: System, names: _Names) -> list[str]:
    """load, column, energy, field, field_tangent and surface."""
    D = system.dimension
    out = [_function("load", "X, i", [], "(" + ", ".join(f"X[i, {k}]" for k in range(D)) + ",)", INLINE)]
    column = "(" + ", ".join(f"W[{k}, i]" for k in range(D)) + ",)"
    out.append(_function("column", "W, i", [], column, INLINE, "column i of a block (coordinates, orbits) as a state"))
    body, result = names.code([system.hamiltonian])
    out.append(_function("energy", "s, c", [names.unpack(), *body], result, doc="H(s)"))
    body, result = names.code(system.field)
    out.append(_function("field", "s, c", [names.unpack(), *body], _tuple(result, D),
                         doc="Hamilton's equations: (dH/dp, -dH/dq)"))  # fmt: skip
    J = system.jacobian
    body, result = names.code(names.linear(J, range(D)), folded=True)
    out.append(_function("field_tangent", "s, v, c", [names.unpack(), names.unpack(names.v, "v"), *body],
                         _tuple(result, D), doc="Df(s) v"))  # fmt: skip
    sign = system.direction
    body, result = names.code([sign * system.surface, sign * system.surface_rate])
    out.append(_function("surface", "s, c", [names.unpack(), *body], f"({result})",
                         doc="g and dg/dt, signed so that the crossings wanted go up"))  # fmt: skip
    return out


def _splitting(system: System, names: _Names) -> list[str]:
    """The parts' exact flows, the flow table and the compositions' step, on one orbit and
    its tangent vector."""
    parts = system.splitting.parts
    D = system.dimension
    out = []
    moves = {}  # the coordinates each part's flow changes: a block stores back only those
    for code, part in enumerate(parts):
        if part.kind == ROTATION:
            out += _rotation(system, names, code)
            moves[code] = list(range(D))
            continue
        f = [*(sp.diff(part.expression, p) for p in system.p), *(-sp.diff(part.expression, q) for q in system.q)]
        moved = moves[code] = [k for k in range(D) if f[k] != 0]
        body, result = names.code([f[k] for k in moved])
        new = [f"x{k}" for k in range(D)]
        for j, k in enumerate(moved):
            new[k] = f"x{k} + t * f{j}"
        lines = [names.unpack(), *body, f"    {', '.join(f'f{j}' for j in range(len(moved)))}, = {_tuple(result, len(moved))}"]
        out.append(_function(f"flow_{code}", "s, row, c", [*lines, "    t = row.time"], f"({', '.join(new)},)", INLINE,
                             f"the exact flow of the {part.name} {part.expression}: s + t f(s)"))  # fmt: skip
        J = sp.Matrix(f).jacobian(system.state)
        body, result = names.code(names.linear(J, moved), folded=True)
        newv = [f"v{k}" for k in range(D)]
        for j, k in enumerate(moved):
            newv[k] = f"v{k} + t * d{j}"
        lines = [names.unpack(), names.unpack(names.v, "v"), *body,
                 f"    {', '.join(f'd{j}' for j in range(len(moved)))}, = {_tuple(result, len(moved))}", "    t = row.time"]
        out.append(_function(f"flow_{code}_tangent", "s, v, row, c", lines,
                             f"flow_{code}(s, row, c), ({', '.join(newv)},)", INLINE,
                             "the flow and its Jacobian 1 + t Df(s) on v"))  # fmt: skip
    turns = []
    for k, omega, _ in system.rotations() if parts[0].kind == ROTATION else []:
        turns.append(f"            table[k].tan_half[{k}], table[k].sine[{k}], table[k].sign[{k}] = "
                     f"flows.shears({sp.pycode(names.slot(omega).subs(names.put))} * t)")  # fmt: skip
    fill = [
        "    for k in range(rows.shape[0]):",
        "        part, t = rows[k].part, rows[k].fraction * h",
        "        table[k].part, table[k].time = part, t",
    ]
    if turns:
        fill += ["        if part == 0:", *turns]
    out.append(_function("fill_table", "table, rows, h, c", fill, "table", OPTIONS,
                         "the flow table of a composition's flows at step h"))  # fmt: skip
    out.append(_function("step", "s, h, table, c", _dispatch(len(parts), lambda k: f"s = flow_{k}(s, row, c)"), "s",
                         INLINE, "one step of the composition whose flow table this is"))  # fmt: skip
    out.append(_function("output", "s, h, table, c", [], "step(s, h, table, c)", INLINE,
                         "a run's state as it is read: through the flows of `table`, a processed method's P^-1 "
                         "(eplab.methods.processed); no flows for any other"))  # fmt: skip
    out.append(_function("tangent_step", "s, v, h, table, c",
                         _dispatch(len(parts), lambda k: f"s, v = flow_{k}_tangent(s, v, row, c)"), "s, v", INLINE,
                         "the step and its tangent map: the product of the flows' Jacobians"))  # fmt: skip
    each = lambda k: (f"for i in range(W.shape[1]):\n                y = flow_{k}(column(W, i), row, c)\n"
                      + "\n".join(f"                W[{q}, i] = y[{q}]" for q in moves[k]))  # fmt: skip
    out.append(_function("step_block", "W, h, table, c", _dispatch(len(parts), each), "W", INLINE,
                         "the step on a block of orbits, a column each, in place: each flow one loop over "
                         "them, which the compiler turns into SIMD lanes"))  # fmt: skip
    turned = lambda k: ("for i in range(W.shape[1]):\n"
                        f"                s, v = flow_{k}_tangent(column(W, i), column(U, i), row, c)\n"
                        + "\n".join(f"                W[{q}, i], U[{q}, i] = s[{q}], v[{q}]" for q in moves[k]))  # fmt: skip
    out.append(_function("tangent_step_block", "W, U, h, table, c", _dispatch(len(parts), turned), "W", INLINE,
                         "the step and its tangent map on a block of orbits and their vectors (the columns "
                         "of W and U), in place: each flow one loop over them"))  # fmt: skip
    return out


def _dispatch(parts: int, call) -> list[str]:
    """The loop over a flow table's rows, each row's part by its code."""
    lines = ["    for k in range(table.shape[0]):", "        row = table[k]"]
    if parts == 1:
        return [*lines, f"        {call(0)}"]
    for code in range(parts):
        head = "        else:" if code == parts - 1 else f"        {'if' if code == 0 else 'elif'} row.part == {code}:"
        lines += [head, f"            {call(code)}"]
    return lines


def _rotation(system: System, names: _Names, code: int) -> list[str]:
    """A = sum_k a_k q_k^2 + b_k p_k^2: (q_k, r_k p_k) turns by omega_k t, r_k = sqrt(b_k / a_k),
    by three shears of determinant one (eplab.flows.rotate)."""
    d = system.degrees
    body, turned = [], []
    for k, _, r in system.rotations():
        if r == 1:
            body.append(f"    x{k}, x{d + k} = flows.rotate(x{k}, x{d + k}, row.tan_half[{k}], row.sine[{k}], row.sign[{k}])")
            turned.append(f"    v{k}, v{d + k} = flows.rotate(v{k}, v{d + k}, row.tan_half[{k}], row.sine[{k}], row.sign[{k}])")
            continue
        slot = sp.pycode(names.slot(r).subs(names.put))
        body += [f"    x{k}, w = flows.rotate(x{k}, {slot} * x{d + k}, row.tan_half[{k}], row.sine[{k}], row.sign[{k}])",
                 f"    x{d + k} = w / {slot}"]  # fmt: skip
        turned += [f"    v{k}, w = flows.rotate(v{k}, {slot} * v{d + k}, row.tan_half[{k}], row.sine[{k}], row.sign[{k}])",
                   f"    v{d + k} = w / {slot}"]  # fmt: skip
    state = ", ".join(f"x{k}" for k in range(system.dimension))
    vector = ", ".join(f"v{k}" for k in range(system.dimension))
    flow = _function(f"flow_{code}", "s, row, c", [names.unpack(), *body], f"({state},)", INLINE,
                     f"the exact flow of the oscillators {system.splitting.a.expression}")  # fmt: skip
    tangent = _function(f"flow_{code}_tangent", "s, v, row, c", [names.unpack(names.v, "v"), *turned],
                        f"flow_{code}(s, row, c), ({vector},)", INLINE, "linear: v turns as the state does")  # fmt: skip
    return [flow, tangent]


def _coefficients(system: System, names: _Names) -> str:
    """Python: the coefficient tuple c at the parameters' values, the derived constants after."""
    params = [f"p{i}" for i in range(len(system.symbols))]
    values = {s: sp.Symbol(p) for s, p in zip(system.symbols, params)}
    derived = [sp.pycode(e.subs(values), fully_qualified_modules=True) for e in names.derived]
    lines = [
        f"def coefficients({', '.join(params)}):",
        '    """c: the parameters, then the constants derived from them (computed once per run)."""',
        f"    return ({''.join(f'{item}, ' for item in [*params, *(f'float({e})' for e in derived)])})",
    ]
    return "\n".join(lines)


def _entries(available: set) -> list[str]:
    out = []
    for entry in orbits.ENTRIES:
        if set(entry.kernels) <= available:
            out.append("\n".join([
                f"@njit({ENTRY})",
                f"def {entry.name}({entry.arguments}):",
                f"    return orbits.{entry.driver.__name__}({', '.join(entry.kernels)}, {entry.arguments})",
            ]))  # fmt: skip
    return out


def system_source(system: System) -> str:
    """The system module's text: its kernels, its splitting's flows if it has one, its entries."""
    names = _Names(system)
    functions = _kernels(system, names)
    available = {"load", "column", "energy", "field", "field_tangent", "surface"}
    try:
        functions += _splitting(system, names)
        available |= {"step", "output", "tangent_step", "fill_table", "step_block", "tangent_step_block"}
        parts = {name: code for name, code in METHOD_PARTS.items() if code < len(system.splitting.parts)}
    except SplitError as e:
        parts = {}
        functions.append(f"SPLIT_ERROR = {str(e)!r}")
    imports = ["from eplab import flows"] if available & {"step"} else []
    header = _header(system, f"The system {system.name}", imports) + [f"PARTS = {parts!r}"]
    text = "\n\n\n".join(["\n".join(header), _coefficients(system, names), *functions, *_entries(available)]) + "\n"
    return text


_LOADING = threading.RLock()  # a tableau's module loads its system's inside
_LOADED: dict = {}  # modules by name: one import per process, whatever the instance


def _loaded(name: str, source):
    """The module `name`, imported once a process. Keyed by its whole name, which holds the
    system's name as well as the digests: a tableau's module imports its system's by that name."""
    with _LOADING:  # the methods of a study run on threads: one import of a module, whichever asks first
        if name not in _LOADED:
            _LOADED[name] = kernels.load(name, source)
        return _LOADED[name]


def system_module(system: System):
    name = f"eplab_system_{_slug(system.name)}_{kernels.digest(_code_digest(), system.digest)}"
    return _loaded(name, lambda: system_source(system))


def _slug(name: str) -> str:
    return re.sub(r"\W", "_", name)[:40]


# ---------------------------------------------------------------- Runge-Kutta tableaus


def _weighted(weights, q: int) -> str:
    """sum_i w_i k_i[q] over the non-zero weights, with each rational as its nearest double."""
    return " + ".join(f"{float(a)!r} * k{j + 1}[{q}]" for j, a in enumerate(weights) if a != 0) or "0.0"


def _advanced(weights, q: int) -> str:
    """y_q + sum_i (h w_i) k_i[q], the latest stage added last: after it is known, one fused
    multiply-add to go (h w_i is the same for every q and, inside a fixed-step loop, hoisted)."""
    return " + ".join([f"y{q}", *(f"h * {float(a)!r} * k{j + 1}[{q}]" for j, a in enumerate(weights) if a != 0)])


def _stages(method: RungeKutta, size: int, tangent: bool) -> list[str]:
    """k_i = f(y + h sum_j a_ij k_j) over the state (and with the tangent, the vector beside it:
    y{D}.. and Df v, one tuple of 2 D entries, so the state's stages are the step's own)."""
    lines = []
    for i, row in enumerate(method.A, start=1):
        y = ", ".join(_advanced(row, q) for q in range(size))
        if not tangent:
            lines.append(f"    k{i} = field(({y},), c)")
            continue
        half = size // 2
        x = ", ".join(_advanced(row, q) for q in range(half))
        v = ", ".join(_advanced(row, q) for q in range(half, size))
        lines += [f"    x{i} = ({x},)", f"    k{i} = field(x{i}, c) + field_tangent(x{i}, ({v},), c)"]
    return lines


def runge_kutta_kernels(method: RungeKutta, D: int) -> list[str]:
    """A tableau's step kernels: step, or pair and step; tangent_step, and tangent_pair."""
    unpack = f"    {', '.join(f'y{q}' for q in range(D))}{',' * (D == 1)} = s"
    new = ", ".join(_advanced(method.b, q) for q in range(D))
    error = ", ".join(f"h * ({_weighted([x - y for x, y in zip(method.b, method.b_hat)], q)})"
                      for q in range(D)) if method.adaptive else ""  # fmt: skip
    functions = []
    stages = _stages(method, D, tangent=False)
    if method.adaptive:
        functions.append(_function("pair", "s, h, c", [unpack, *stages], f"({new},), ({error},)", OPTIONS,
                                   "the pair's step and its error estimate"))  # fmt: skip
        functions.append(_function("step", "s, h, table, c", [], "pair(s, h, c)[0]", INLINE))
    else:
        functions.append(_function("step", "s, h, table, c", [unpack, *stages], f"({new},)", INLINE))
    tangent_unpack = [unpack, f"    {', '.join(f'y{q}' for q in range(D, 2 * D))}{',' * (D == 1)} = v"]
    stages = _stages(method, 2 * D, tangent=True)
    state = ", ".join(_advanced(method.b, q) for q in range(D))
    vector = ", ".join(_advanced(method.b, q) for q in range(D, 2 * D))
    functions.append(_function("tangent_step", "s, v, h, table, c", [*tangent_unpack, *stages], f"({state},), ({vector},)",
                               OPTIONS if method.adaptive else INLINE, "the tableau on (y, v) with dv/dt = Df v"))  # fmt: skip
    if method.adaptive:
        functions.append(_function("tangent_pair", "s, v, h, c", [*tangent_unpack, *stages],
                                   f"({state},), ({vector},), ({error},)", OPTIONS,
                                   "the pair on (y, v); the error is the state's"))  # fmt: skip
    return functions


def step_kernels(method, system: System) -> list[str]:
    """A method's step kernels on the contract: a tableau's written here, any other kind's by
    the method itself (its `step_kernels`: eplab.methods.gauss_legendre, eplab.methods.taylor)."""
    if isinstance(method, RungeKutta):
        return runge_kutta_kernels(method, system.dimension)
    return method.step_kernels(system)


def method_source(system: System, method) -> str:
    """The module of a method that is not a composition on this system: its step kernels on
    the system module's, and the entry points they make."""
    model = system_module(system).__name__
    composes = hasattr(method, "segments")  # it steps the system's own flows (eplab.methods.extrapolated)
    functions = [_function("output", "s, h, table, c", [], "s", INLINE, "a run's state as it is read: itself"),
                 *step_kernels(method, system)]  # fmt: skip
    if not composes:
        functions.insert(0, _function("fill_table", "table, rows, h, c", [], "table", INLINE,
                                      "no flow table: the method is not a composition"))  # fmt: skip
    defined = {re.match(r"(?:@njit\(.*\)\ndef )?(\w+)", f).group(1) for f in functions}  # functions and constants
    available = {"load", "column", "energy", "field", "field_tangent", "surface"} | defined
    imports = [f"from {model} import coefficients, column, energy, field, field_tangent, load, surface"]
    if composes:
        if not system_module(system).PARTS:
            raise SplitError(f"{method.name} needs a splitting of H: {system_module(system).SPLIT_ERROR}")
        available.add("fill_table")
        imports.append(f"from {model} import fill_table, step as composition, tangent_step as composition_tangent")
    header = _header(system, f"{method.name} on the system {system.name} ({method.source})", imports)
    return "\n\n\n".join(["\n".join(header), *functions, *_entries(available)]) + "\n"


def _own_module(system: System, method):
    system_module(system)  # imported first: the method's module imports it by name
    data = repr(sorted(vars(method).items()))
    name = f"eplab_{_slug(method.name)}_{_slug(system.name)}_{kernels.digest(_code_digest(), system.digest, data)}"
    return _loaded(name, lambda: method_source(system, method))


def method_module(system: System, method):
    """The module a method runs on: the system's own for a composition (its flows are data),
    one of its own for a tableau."""
    if isinstance(method, (Composition, Processed)):
        module = system_module(system)
        if not module.PARTS:
            raise SplitError(f"{method.name} needs a splitting of H: {module.SPLIT_ERROR}")
        return module
    if isinstance(method, RungeKutta) or hasattr(method, "step_kernels"):
        return _own_module(system, method)
    raise EplabError(f"method {method.name!r} does not run on a system given by its Hamiltonian")


def method_flows(system: System, method):
    """The FLOW rows a method's flow table is filled from: a composition's (or a processed
    method's kernel), one segment after another for a method of segments, none for the rest."""
    import numpy as np

    if isinstance(method, (Composition, Processed)):
        return flow_rows(system, method)
    if hasattr(method, "segments"):
        return np.concatenate([flow_rows(system, method, segment) for segment in method.segments])
    return np.zeros(0, dtype=orbits.FLOW)


def flow_rows(system: System, method, flows=None):
    """A composition's flows (or the method's other `flows`) on this system's parts, as FLOW
    rows; a part the system does not have (H2 of a system with one perturbation part) is no
    flow, and its neighbours join."""
    import numpy as np

    flows = method.flows if flows is None else flows
    parts = system_module(system).PARTS
    unknown = {p for p, _ in flows} - set(METHOD_PARTS)
    if unknown:
        raise EplabError(f"method {method.name}: unknown parts {sorted(unknown)} (the parts are H1, H2, H3)")
    rows = merged((p, a) for p, a in flows if p in parts)
    out = np.zeros(len(rows), dtype=orbits.FLOW)
    out["part"] = [parts[p] for p, _ in rows]
    out["fraction"] = [a for _, a in rows]
    return out


def source(system: System, method) -> str:
    """The text of the module this method runs on this system (what `eplab kernels show` prints)."""
    return Path(method_module(system, method).__file__).read_text()
