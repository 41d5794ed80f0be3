"""A (system, method)'s translation unit: C99 written from its sympy expressions and the method's data.

One unit holds a system's kernels (eplab/core/eplab.h says what each gets), a method's step
kernels and, included after them, the drivers of eplab/core/drivers.c, so the compiler
inlines the kernels into every driver's loop. Three kinds (`kind_of`):

- "kernels": the system's own (energy, field, its tangent, the section's surface) and the
  coefficients, for energies and fields outside a run;
- "compositions": the same, the exact flows of the splitting's parts and the compositions'
  step, which reads a method's flows from a table at run time: every composition and
  processed method runs on this one library, compiling nothing new;
- a method's own: a Runge-Kutta tableau's stages with only the non-zero entries, beside them
  the same tableau on the variational equations; or what a method of another kind writes
  (its `c_kernels`: eplab.methods.gauss_legendre, .taylor, .extrapolated).

The unit's name holds a digest of all its text follows from: the system's expressions
(srepr, not the parameters' values), the method's data and the generating code. Polynomials
are written in Horner form with a coefficient slot for each constant of the parameters, and
integer powers as products.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cache

from eplab import kernels
from eplab.errors import EplabError
from eplab.symbolic import sp
from eplab.system import ROTATION, SplitError, System

# every file whose text writes code: the cache key covers them all
GENERATORS = ("codegen.py", "orbits.py", "system.py", "methods/base.py", "methods/taylor.py", "methods/gauss_legendre.py",
              "methods/extrapolated.py", "core/eplab.h", "core/drivers.c")  # fmt: skip
METHOD_PARTS = {"H3": 0, "H1": 1, "H2": 2}  # a composition's parts: A, then the perturbation's B_1, B_2
SYSTEM_KERNELS = ("energy", "field", "field_tangent", "surface")


@cache
def _printer():
    """sympy's C99 printer with integer powers as products (pow() is 7-9 times slower in the
    kernels), floats to the last bit and the constants as numbers (M_PI is not C99)."""
    from sympy.printing.c import C99CodePrinter
    from sympy.printing.precedence import PRECEDENCE

    class CPrinter(C99CodePrinter):
        def _print_Pow(self, e):
            base, exponent = e.args
            if exponent.is_Integer and 0 < abs(int(exponent)) <= 16:
                b = self.parenthesize(base, PRECEDENCE["Mul"])
                product = " * ".join([b] * abs(int(exponent)))
                return f"({product})" if exponent > 0 else f"(1.0 / ({product}))"
            return super()._print_Pow(e)

        def _print_Indexed(self, e):  # c[i]: a flat array
            return f"{e.base}[{', '.join(map(self._print, e.indices))}]"

        def _print_Float(self, e):
            return repr(float(e))

        def _print_Pi(self, e):
            return repr(float(sp.pi))

        def _print_Exp1(self, e):
            return repr(float(sp.E))

    return CPrinter


def ccode(e) -> str:
    return _printer()().doprint(sp.sympify(e))  # a printer a call: the units are written on threads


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
        self.parts: dict = {}  # the method parts of the splitting, by code, once its flows are written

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

    def code(self, expressions, folded: bool = False) -> tuple[list[str], list[str]]:
        """Straight-line C for the expressions in the state, their parameters' constants in slots
        (unless already folded): the shared subexpressions' declarations, and each result."""
        expressions = expressions if folded else [self.fold(e) for e in expressions]
        written = [sp.sympify(e).subs(self.put, simultaneous=True) for e in expressions]
        shared, reduced = sp.cse(written, symbols=sp.numbered_symbols("t"))
        return [f"    const double {s} = {ccode(e)};" for s, e in shared], [ccode(e) for e in reduced]


def unpack(variables, array: str) -> str:
    """The named copies of an array's entries: const double x0 = s[0], x1 = s[1], ..."""
    return "    const double " + ", ".join(f"{x} = {array}[{k}]" for k, x in enumerate(variables)) + ";"


def function(head: str, body: list[str], doc: str) -> str:
    return "\n".join([f"/* {doc} */", f"static inline {head} {{", *body, "}"])


def _kernels(system: System, names: _Names) -> list[str]:
    """energy, field, field_tangent and surface."""
    D = system.dimension
    state = unpack(names.x, "s")
    body, (result,) = names.code([system.hamiltonian])
    out = [function("double energy(const double *s, const double *c)", [state, *body, f"    return {result};"], "H(s)")]
    body, results = names.code(system.field)
    out.append(function("void field(const double *s, const double *c, double *f)",
                        [state, *body, *(f"    f[{k}] = {r};" for k, r in enumerate(results))],
                        "Hamilton's equations: (dH/dp, -dH/dq)"))  # fmt: skip
    body, results = names.code(names.linear(system.jacobian, range(D)), folded=True)
    out.append(function("void field_tangent(const double *s, const double *v, const double *c, double *out)",
                        [state, unpack(names.v, "v"), *body, *(f"    out[{k}] = {r};" for k, r in enumerate(results))],
                        "Df(s) v"))  # fmt: skip
    sign = system.direction
    body, (g, rate) = names.code([sign * system.surface, sign * system.surface_rate])
    out.append(function("void surface(const double *s, const double *c, double *g)",
                        [state, *body, f"    g[0] = {g};", f"    g[1] = {rate};"],
                        "g and dg/dt, signed so that the crossings wanted go up"))  # fmt: skip
    return out


def _coefficients(system: System, names: _Names) -> str:
    """c: the parameters, then the constants derived from them (computed once per run)."""
    p = sp.IndexedBase("p")
    values = {s: p[i] for i, s in enumerate(system.symbols)}
    n = len(system.symbols)
    body = [f"    c[{i}] = p[{i}];" for i in range(n)]
    body += [f"    c[{n + j}] = {ccode(e.subs(values, simultaneous=True))};" for j, e in enumerate(names.derived)]
    return "\n".join(["/* c: the parameters p, then the constants derived from them (once per run) */",
                      "void eplab_coefficients(const double *p, double *c) {", *body, "    (void)p, (void)c;", "}"])  # fmt: skip


# ---------------------------------------------------------------- the splitting's flows


def splitting(system: System, names: _Names) -> list[str]:
    """The parts' exact flows, fill_table and the compositions' step (composition, and its
    tangent and block forms), on one orbit or a block; the method parts the system has in
    names.parts. SplitError if H has none."""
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
        body, results = names.code([f[k] for k in moved])
        out.append(function(f"void flow_{code}(double *s, const eplab_row *row, const double *c)",
                            [unpack(names.x, "s"), *body, *(f"    const double f{j} = {r};" for j, r in enumerate(results)),
                             "    const double t = row->time;",
                             *(f"    s[{k}] = x{k} + t * f{j};" for j, k in enumerate(moved))],
                            f"the exact flow of the {part.name} {part.expression}: s + t f(s)"))  # fmt: skip
        J = sp.Matrix(f).jacobian(system.state)
        body, results = names.code(names.linear(J, moved), folded=True)
        out.append(function(f"void flow_{code}_tangent(double *s, double *v, const eplab_row *row, const double *c)",
                            [unpack(names.x, "s"), unpack(names.v, "v"), *body,
                             *(f"    const double d{j} = {r};" for j, r in enumerate(results)),
                             "    const double t = row->time;",
                             *(f"    v[{k}] = v{k} + t * d{j};" for j, k in enumerate(moved)),
                             f"    flow_{code}(s, row, c);"],
                            "the flow and its Jacobian 1 + t Df(s) on v"))  # fmt: skip
    turns = []
    for k, omega, _ in system.rotations() if parts[0].kind == ROTATION else []:
        turns.append(f"            eplab_shears({ccode(names.slot(omega).subs(names.put))} * t, &table[k].tan_half[{k}], "
                     f"&table[k].sine[{k}], &table[k].sign[{k}]);")  # fmt: skip
    fill = ["    for (int64_t k = 0; k < rows; k++) {",
            "        const int64_t part = flows[k].part;",
            "        const double t = flows[k].fraction * h;",
            "        table[k].part = part;",
            "        table[k].time = t;"]  # fmt: skip
    if turns:
        fill += ["        if (part == 0) {", *turns, "        }"]
    fill += ["    }", "    (void)c;"]
    out.append(function("void fill_table(eplab_row *table, const eplab_flow *flows, int64_t rows, double h, const double *c)",
                        fill, "the flow table of a composition's flows at step h"))  # fmt: skip
    table = "const eplab_row *table, int64_t rows, const double *c"
    out.append(function(f"void composition(double *s, double h, {table})",
                        [*_dispatch(len(parts), lambda k: f"flow_{k}(s, row, c);"), "    (void)h;"],
                        "one step of the composition whose flow table this is"))  # fmt: skip
    out.append(function(f"void composition_tangent(double *s, double *v, double h, {table})",
                        [*_dispatch(len(parts), lambda k: f"flow_{k}_tangent(s, v, row, c);"), "    (void)h;"],
                        "the step and its tangent map: the product of the flows' Jacobians"))  # fmt: skip
    load = lambda W: f"double s[{D}] = {{{', '.join(f'{W}[{q} * m + i]' for q in range(D))}}};"
    each = lambda k: (f"for (int64_t i = 0; i < m; i++) {{\n                {load('W')}\n"
                      f"                flow_{k}(s, row, c);\n"
                      + "\n".join(f"                W[{q} * m + i] = s[{q}];" for q in moves[k]) + "\n            }")  # fmt: skip
    out.append(function(f"void composition_block(double *W, int64_t m, double h, {table})",
                        [*_dispatch(len(parts), each), "    (void)h;"],
                        "the step on a block of m orbits, a column each, in place: each flow one loop over them, "
                        "which the compiler turns into SIMD lanes"))  # fmt: skip
    turned = lambda k: (f"for (int64_t i = 0; i < m; i++) {{\n                {load('W')}\n"
                        f"                double u[{D}] = {{{', '.join(f'U[{q} * m + i]' for q in range(D))}}};\n"
                        f"                flow_{k}_tangent(s, u, row, c);\n"
                        + "\n".join(f"                W[{q} * m + i] = s[{q}], U[{q} * m + i] = u[{q}];" for q in moves[k])
                        + "\n            }")  # fmt: skip
    out.append(function(f"void composition_tangent_block(double *W, double *U, int64_t m, double h, {table})",
                        [*_dispatch(len(parts), turned), "    (void)h;"],
                        "the step and its tangent map on a block of orbits and their vectors (the columns of W "
                        "and U), in place: each flow one loop over them"))  # fmt: skip
    names.parts = {name: code for name, code in METHOD_PARTS.items() if code < len(parts)}
    return out


def _dispatch(parts: int, call) -> list[str]:
    """The loop over a flow table's rows, each row's part by its code."""
    lines = ["    for (int64_t k = 0; k < rows; k++) {", "        const eplab_row *row = &table[k];"]
    if parts == 1:
        return [*lines, f"        {call(0)}", "    }"]
    for code in range(parts):
        head = "        else" if code == parts - 1 else f"        {'if' if code == 0 else 'else if'} (row->part == {code})"
        lines += [f"{head} {{", f"            {call(code)}", "        }"]
    return [*lines, "    }"]


def _rotation(system: System, names: _Names, code: int) -> list[str]:
    """A = sum_k a_k q_k^2 + b_k p_k^2: (q_k, r_k p_k) turns by omega_k t, r_k = sqrt(b_k / a_k),
    by three shears of determinant one (eplab_rotate)."""
    d = system.degrees
    body = {"s": [], "v": []}
    for k, _, r in system.rotations():
        shears = f"row->tan_half[{k}], row->sine[{k}], row->sign[{k}]"
        for x, lines in body.items():
            if r == 1:
                lines.append(f"    eplab_rotate(&{x}[{k}], &{x}[{d + k}], {shears});")
                continue
            slot = ccode(names.slot(r).subs(names.put))
            lines += [f"    {{ double w = {slot} * {x}[{d + k}];", f"      eplab_rotate(&{x}[{k}], &w, {shears});",
                        f"      {x}[{d + k}] = w / {slot}; }}"]  # fmt: skip
    flow = function(f"void flow_{code}(double *s, const eplab_row *row, const double *c)", [*body["s"], "    (void)c;"],
                    f"the exact flow of the oscillators {system.splitting.a.expression}")  # fmt: skip
    tangent = function(f"void flow_{code}_tangent(double *s, double *v, const eplab_row *row, const double *c)",
                       [*body["v"], f"    flow_{code}(s, row, c);"], "linear: v turns as the state does")  # fmt: skip
    return [flow, tangent]


COMPOSITION_STEP = [
    function("void step(double *s, double h, const eplab_row *table, int64_t rows, const double *c)",
             ["    composition(s, h, table, rows, c);"], "a composition's step: its flows, from the table"),
    function("void output(double *s, double h, const eplab_row *post, int64_t rows, const double *c)",
             ["    composition(s, h, post, rows, c);"],
             "a run's state as it is read: through the flows of `post`, a processed method's P^-1 (none for any other)"),
    function("void tangent_step(double *s, double *v, double h, const eplab_row *table, int64_t rows, const double *c)",
             ["    composition_tangent(s, v, h, table, rows, c);"], "the step and its tangent map"),
    function("void step_block(double *W, int64_t m, double h, const eplab_row *table, int64_t rows, const double *c)",
             ["    composition_block(W, m, h, table, rows, c);"], "the step on a block of orbits"),
    function("void tangent_step_block(double *W, double *U, int64_t m, double h, const eplab_row *table, int64_t rows, "
             "const double *c)", ["    composition_tangent_block(W, U, m, h, table, rows, c);"],
             "the step and its tangent map on a block"),
]  # fmt: skip
NO_TABLE = [
    function("void fill_table(eplab_row *table, const eplab_flow *flows, int64_t rows, double h, const double *c)",
             ["    (void)table, (void)flows, (void)rows, (void)h, (void)c;"], "no flow table: not a composition"),
    function("void output(double *s, double h, const eplab_row *post, int64_t rows, const double *c)",
             ["    (void)s, (void)h, (void)post, (void)rows, (void)c;"], "a run's state as it is read: itself"),
]  # fmt: skip


# ---------------------------------------------------------------- Runge-Kutta tableaus


def _weighted(weights, q: int) -> str:
    """sum_i w_i k_i[q] over the non-zero weights, with each rational as its nearest double."""
    return " + ".join(f"{float(a)!r} * k{j + 1}[{q}]" for j, a in enumerate(weights) if a != 0) or "0.0"


def _advanced(weights, q: int) -> str:
    """y_q + sum_i (h w_i) k_i[q], the latest stage added last: after it is known, one fused
    multiply-add to go (h w_i is the same for every q and, inside a fixed-step loop, hoisted)."""
    return " + ".join([f"y{q}", *(f"h * {float(a)!r} * k{j + 1}[{q}]" for j, a in enumerate(weights) if a != 0)])


def _stages(method, size: int, tangent: bool) -> list[str]:
    """k_i = f(y + h sum_j a_ij k_j) over the state (and with the tangent, the vector beside it:
    y{D}.. and Df v, 2 D entries, so the state's stages are the step's own)."""
    lines = []
    for i, row in enumerate(method.A, start=1):
        lines.append(f"    double k{i}[{size}];")
        if not tangent:
            lines.append(f"    {{ const double x[{size}] = {{{', '.join(_advanced(row, q) for q in range(size))}}};"
                         f" field(x, c, k{i}); }}")  # fmt: skip
            continue
        half = size // 2
        x = ", ".join(_advanced(row, q) for q in range(half))
        v = ", ".join(_advanced(row, q) for q in range(half, size))
        lines.append(f"    {{ const double x[{half}] = {{{x}}}, u[{half}] = {{{v}}};"
                     f" field(x, c, k{i}); field_tangent(x, u, c, k{i} + {half}); }}")  # fmt: skip
    return lines


def runge_kutta_kernels(method, D: int) -> list[str]:
    """A tableau's step kernels: step, or pair and step; tangent_step, and tangent_pair."""
    y = unpack([f"y{q}" for q in range(D)], "s")
    yv = [y, unpack([f"y{q}" for q in range(D, 2 * D)], "v")]
    table = "const eplab_row *table, int64_t rows, const double *c"
    error = [f"    err[{q}] = h * ({_weighted([x - z for x, z in zip(method.b, method.b_hat)], q)});"
             for q in range(D)] if method.adaptive else []  # fmt: skip
    new = lambda name, offset=0: [f"    {name}[{q}] = {_advanced(method.b, q + offset)};" for q in range(D)]
    out = []
    if method.adaptive:
        out.append(function("void pair(const double *s, double h, const double *c, double *new, double *err)",
                            [y, *_stages(method, D, False), *new("new"), *error], "the pair's step and its error estimate"))
        out.append(function(f"void step(double *s, double h, {table})",
                            [f"    double err[{D}];", "    pair(s, h, c, s, err);", "    (void)table, (void)rows;"],
                            "the pair's step"))  # fmt: skip
    else:
        out.append(function(f"void step(double *s, double h, {table})",
                            [y, *_stages(method, D, False), *new("s"), "    (void)table, (void)rows;"], "one step"))
    stages = _stages(method, 2 * D, True)
    out.append(function(f"void tangent_step(double *s, double *v, double h, {table})",
                        [*yv, *stages, *new("s"), *new("v", D), "    (void)table, (void)rows;"],
                        "the tableau on (y, v) with dv/dt = Df v"))  # fmt: skip
    if method.adaptive:
        out.append(function("void tangent_pair(const double *s, const double *v, double h, const double *c, double *new, "
                            "double *w, double *err)", [*yv, *stages, *new("new"), *new("w", D), *error],
                            "the pair on (y, v); the error is the state's"))  # fmt: skip
    return out


# ---------------------------------------------------------------- units


@dataclass
class Unit:
    """One translation unit's text and what a run needs of it, besides the library: the
    entry points it defines, the coefficients' count and the splitting's parts."""

    text: str
    entries: dict[str, str | None]  # each entry point's use (ENTRIES)
    coefficients: int
    parts: dict = field(default_factory=dict)

    def data(self) -> dict:
        return {"entries": self.entries, "coefficients": self.coefficients, "parts": self.parts}


# a unit's libraries, one a use, each compiled when a run first calls it: orbits one at a time,
# ensembles in blocks (SIMD over the orbits), the section map's returns, tangent vectors
USES = ("orbits", "ensembles", "returns", "tangents")
# the entry points of drivers.c: the kind of kernel each needs (its #ifdef), and the use whose
# library holds it (None: every library of the unit)
ENTRIES = {
    "energies": ("", None), "fields": ("", None), "watched_rows": ("", None), "flow_table": ("EPLAB_HAS_STEP", None),
    "flowed": ("EPLAB_HAS_STEP", "orbits"), "step": ("EPLAB_HAS_STEP", "orbits"),
    "run_fixed": ("EPLAB_HAS_STEP", "orbits"), "run_returns": ("EPLAB_HAS_STEP", "returns"),
    "run_tangents": ("EPLAB_HAS_STEP", "tangents"), "run_blocks": ("EPLAB_HAS_BLOCK", "ensembles"),
    "run_block_returns": ("EPLAB_HAS_BLOCK", "returns"), "run_tangent_blocks": ("EPLAB_HAS_BLOCK", "tangents"),
    "run_adaptive": ("EPLAB_HAS_PAIR", "orbits"), "run_adaptive_tangents": ("EPLAB_HAS_PAIR", "tangents"),
    "run_taylor": ("EPLAB_HAS_TAYLOR", "orbits"), "run_taylor_blocks": ("EPLAB_HAS_TAYLOR", "ensembles"),
    "run_taylor_tangents": ("EPLAB_HAS_TAYLOR", "tangents"),
}  # fmt: skip


def _unit(system: System, title: str, step_kernels) -> Unit:
    """The text: its header comment, the sizes, eplab.h, the system's kernels, the method's
    (step_kernels(names) -> (functions, has)), the coefficients, drivers.c."""
    names = _Names(system)
    functions = _kernels(system, names)
    extra, has = step_kernels(names)
    functions += extra
    state = ", ".join(f"x{k} = {s}" for k, s in enumerate(system.state))
    params = ", ".join(f"c[{i}] = {s}" for i, s in enumerate(system.symbols)) or "none"
    head = [
        f"/* {title}, written by eplab.codegen: do not edit.",
        " *",
        f" * H = {system.hamiltonian}",
        f" * state: {state}",
        f" * parameters: {params}",
        f" * section: {system.surface} = 0, crossed {'upward' if system.direction > 0 else 'downward'}",
        " */",
        f"#define EPLAB_DIM {system.dimension}",
        f"#define EPLAB_DEGREES {system.degrees}",
        *(f"#define {k} 1" for k in has),
        '#include "eplab.h"',
    ]
    entries = {e: use for e, (flag, use) in ENTRIES.items() if flag in ("", *has)}
    text = "\n\n".join(["\n".join(head), *functions, _coefficients(system, names), '#include "drivers.c"']) + "\n"
    return Unit(text, entries, len(system.symbols) + len(names.derived), names.parts)


def kernels_unit(system: System) -> Unit:
    return _unit(system, f"The kernels of the system {system.name}", lambda names: ([], ()))


def compositions_unit(system: System) -> Unit:
    """The system's kernels and its splitting's flows, on which every composition runs."""
    kernels_ = lambda names: ([*splitting(system, names), *COMPOSITION_STEP], ("EPLAB_HAS_STEP", "EPLAB_HAS_BLOCK"))
    return _unit(system, f"The compositions on the system {system.name}", kernels_)


def method_unit(system: System, method) -> Unit:
    """A method that is not a composition: its step kernels on the system's."""

    kernels_ = lambda names: method.c_kernels(system, names)
    return _unit(system, f"{method.name} on the system {system.name} ({method.source})", kernels_)


def _slug(name: str) -> str:
    return re.sub(r"\W", "_", name)[:40]


def kind_of(method) -> str:
    """Which unit a method runs on (its `unit`, eplab.methods.base): "compositions" for a
    composition or a processed method (their flows are data), "own" for a kind that writes
    its C; "kernels" for None, the system's own."""
    if method is None:
        return "kernels"
    unit = getattr(method, "unit", None)
    if unit not in ("compositions", "own"):
        raise EplabError(f"method {method.name!r} does not run on a system given by its Hamiltonian")
    return unit


def stem(system: System, method=None) -> str:
    """The name of the unit a method runs on (kind_of), with the digest of what its text follows from."""
    kind = kind_of(method)
    if kind == "own":
        data = repr(sorted(vars(method).items()))
        return f"eplab_{_slug(method.name)}_{_slug(system.name)}_{kernels.digest(_code_digest(), system.digest, data)}"
    return f"eplab_{kind}_{_slug(system.name)}_{kernels.digest(_code_digest(), system.digest)}"


def _unit_of(system: System, method):
    """The factory of the unit a method runs on."""
    kind = kind_of(method)
    return {"kernels": kernels_unit, "compositions": compositions_unit}.get(kind, lambda s: method_unit(s, method))


def parts(system: System, method) -> dict[str, int]:
    """The method parts (H3, H1, H2) that the unit a method runs on has, by their codes: its
    data in the cache, with nothing compiled; SplitError if H has no splitting."""
    try:
        data = kernels.written(stem(system, method), lambda: _unit_of(system, method)(system))[1]
    except SplitError as e:
        raise SplitError(f"{method.name} needs a splitting of H: {e}") from None
    return {name: int(code) for name, code in data["parts"].items()}


def library(system: System, method=None, use: str | None = None) -> kernels.Library:
    """The compiled library a method runs on for one use (USES; the system's kernels alone for
    method None), compiled and cached at its first call."""
    unit = _unit_of(system, method)
    try:
        return kernels.library(stem(system, method), lambda: unit(system), use)
    except SplitError as e:
        raise SplitError(f"{method.name} needs a splitting of H: {e}") from None
