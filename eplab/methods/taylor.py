"""Taylor's method: the solution's Taylor series at every step, to an order and with a step
chosen from the tolerance, its coefficients by automatic differentiation.

The vector field is decomposed (sympy's common subexpressions, then every node of their trees)
into sums, products, powers, exp, sin and cos, each with the recurrence of its k-th normalised
derivative u^[k] = u^(k)(0) / k! (Jorba & Zou, Exp. Math. 14 (2005) 99, sec. 3):

    w = u v           w^[k] = sum_j u^[j] v^[k-j]
    w = u^a           w^[k] = 1 / (k u^[0]) sum_{j<k} (a (k - j) - j) u^[k-j] w^[j]
    w = exp u         w^[k] = 1 / k sum_{j=1..k} j u^[j] w^[k-j]
    s, c = sin u, cos u   s^[k] = 1 / k sum j u^[j] c^[k-j],  c^[k] = -1 / k sum j u^[j] s^[k-j]

and x^[k+1] = f(x)^[k] / (k + 1). The order is p = ceil(-ln(tol) / 2 + 1) and the step
h = rho / e^2 exp(-0.7 / (p - 1)), rho = min over m = p - 1, p of (scale / |x^[m]|)^(1/m), the
scale max(1, |x|) so that tol is relative for a large state (Jorba & Zou sec. 3.2; the same rule
in heyoka, Biscani & Izzo, MNRAS 504 (2021) 2614), but over the last ORDERS_READ orders, not
two: at a turning point on an inflection of the potential (Henon-Heiles' y = 1/2 on x = 0) the
coefficients of two orders in a row vanish, or nearly, and two orders would allow one step
across the whole run (measured: 3.45 in one step, y off by 0.03). No step is rejected.

Dense output is the series itself: a section crossing is located on it to round-off with no
further evaluation of the field. The variational equations dv/dt = Df(x) v are decomposed with
the field, so MEGNO, FLI and Lyapunov exponents run on the same series.

The state's series is written out for one order, as heyoka writes its kernels: every
coefficient a local variable, every convolution a sum with its indices fixed, a square's cross
terms once and doubled. So a tolerance of another order is another library (eplab.engine asks
for one per order it runs), each compiled once and cached. Its batch form (taylor_block) runs
EPLAB_LANES orbits at once, the whole series in one loop over them that the compiler
vectorises; each lane keeps its own step, as in heyoka's batch mode. The variational series
keeps loops over the orders, for any order.

This file is the method: its data (Taylor) and the writer of its C kernels on the contract of
eplab/core/eplab.h, whose self-stepping drivers (eplab_run_taylor, _taylor_blocks,
_taylor_tangents in drivers.c) call them; and the same series in Python for eplab.extended.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from eplab.errors import EplabError

ORDERS_READ = 3  # the orders whose coefficients bound the step (module docstring)


def order_for(tolerance: float) -> int:
    """p = ceil(-ln(tol) / 2 + 1), at least 2."""
    return max(2, math.ceil(-math.log(tolerance) / 2 + 1))


@dataclass(frozen=True)
class Taylor:
    """Taylor's method with order and step from the tolerance (rtol = atol = tol)."""

    name: str = "taylor"
    source: str = "Jorba & Zou (2005); Biscani & Izzo (2021)"
    family: str = "taylor"
    adaptive: bool = True
    self_stepping: bool = True  # picks its own step: run by eplab_run_taylor
    max_order: int = 40  # tolerances down to e^-78
    # the order its state's kernels are written out for (eplab.engine asks for one library per
    # order it runs); None: the order at the default tolerance 1e-12
    series_order: int | None = None

    unit = "own"
    table_flows = ()

    def entry(self, use: str, n: int = 1, samples: bool = False, cores: int = 1) -> str | None:
        """One orbit, or an ensemble without samples in SIMD lanes; tangent vectors on the series
        of the variational equations; no section map."""
        lanes = "run_taylor_blocks" if n > 1 and not samples else "run_taylor"
        return {"orbits": lanes, "tangents": "run_taylor_tangents"}.get(use)

    @property
    def order(self) -> int:  # the order at the default tolerance 1e-12, for catalogues
        return order_for(1e-12)

    @property
    def stages(self) -> int:
        """What a step costs in the work-precision study's evaluations: one series (whose own
        cost grows as the order squared; the wall time says what it costs)."""
        return 1

    def c_kernels(self, system, names) -> tuple[list[str], tuple[str, ...]]:
        """taylor and taylor_block written out to series_order, tangent_taylor (any order) and the
        step rule they share, as C for this system (eplab/core/eplab.h; the drivers sum the
        series themselves)."""
        import sympy as sp

        D = system.dimension
        order = self.series_order or self.order
        v = sp.symbols(f"v0:{D}", real=True)  # rows of the decomposition, never printed
        J = system.jacobian
        tangent = [sp.Add(*(J[i, j] * v[j] for j in range(D) if J[i, j] != 0)) for i in range(D)]
        rows, series = _c_series(system, [*system.state, *v], [*system.field, *tangent])
        return [
            f"#define EPLAB_TAYLOR_ORDER {order}\n#define TAYLOR_ROWS {D}\n#define TANGENT_TAYLOR_ROWS {rows}",
            _C_STEP_RULE,
            _c_written_out(system, order, lanes=False),
            _c_written_out(system, order, lanes=True),
            series,
        ], ("EPLAB_HAS_TAYLOR",)


class _Decomposition:
    """The field as nodes of elementary operations, each with its row of the coefficient array W:
    rows 0 .. D - 1 the variables, then one per node (two for a sine and cosine)."""

    def __init__(self, variables, moving, printer):
        self.printer = printer  # a constant's source text: C, or Python for eplab.extended
        self.rows: dict = {x: k for k, x in enumerate(variables)}
        self.moving = set(moving)  # what carries a series: the variables and shared subexpressions
        self.ops: list[tuple] = []  # (kind, row, operands...)
        self.size = len(variables)

    def node(self, kind: str, *operands, rows: int = 1) -> int:
        new = self.size
        self.size += rows
        self.ops.append((kind, new, *operands))
        return new

    def row(self, e) -> int | str:
        """The row of W holding e's series, or e's value (Python source) when it is constant."""
        import sympy as sp

        if e in self.rows:
            return self.rows[e]
        if not (e.free_symbols & self.moving):
            return self.printer(e)
        if isinstance(e, (sp.Add, sp.Mul)):
            terms = [self.row(a) for a in e.args]
            series = [t for t in terms if isinstance(t, int)]
            scalars = [f"({t})" for t in terms if not isinstance(t, int)]
            kind = "add" if isinstance(e, sp.Add) else "mul"
            result = series[0]
            for other in series[1:]:  # binary nodes, left to right
                result = self.node(kind, result, other)
            if scalars:
                result = self.node(f"{kind}_scalar", result, (" * " if kind == "mul" else " + ").join(scalars))
        elif isinstance(e, sp.Pow):
            base, exponent = e.args
            if exponent.free_symbols & self.moving:
                raise EplabError(f"{e}: a power whose exponent moves has no Taylor recurrence here")
            u = self.row(base)
            if exponent.is_Integer and exponent > 1:  # products: the power recurrence divides by u^[0]
                result = u
                for _ in range(int(exponent) - 1):
                    result = self.node("mul", result, u)
            else:
                result = self.node("pow", u, self.printer(exponent))
        elif isinstance(e, sp.exp):
            result = self.node("exp", self.row(e.args[0]))
        elif isinstance(e, (sp.sin, sp.cos)):
            u = e.args[0]
            sine = self.node("sincos", self.row(u), rows=2)  # the sine's row, the cosine's next
            self.rows[sp.sin(u)], self.rows[sp.cos(u)] = sine, sine + 1
            return self.rows[e]
        else:
            raise EplabError(f"{e}: {type(e).__name__} has no Taylor recurrence here (sums, products, powers, "
                             "exp, sin, cos)")  # fmt: skip
        self.rows[e] = result
        return result


def _decomposed(system, variables, field, printer):
    """The field's decomposition: its nodes, the prelude of constants computed once a step (as
    (name, value) pairs), and each component's row (or constant value)."""
    import sympy as sp

    params = {s: sp.Symbol(f"c[{i}]") for i, s in enumerate(system.symbols)}
    # a polynomial component in Horner form: fewer products, each a convolution of series
    horner = lambda f: sp.horner(f, *variables) if f.is_polynomial(*variables) and f != 0 else f
    shared, outputs = sp.cse([horner(sp.expand(sp.sympify(f))).subs(params, simultaneous=True) for f in field],
                             symbols=sp.numbered_symbols("cse"))  # fmt: skip
    tree = _Decomposition(variables, variables, printer)
    prelude = []
    for symbol, e in shared:
        r = tree.row(e)
        if isinstance(r, int):
            tree.rows[symbol] = r
            tree.moving.add(symbol)
        else:
            prelude.append((symbol, r))
    return tree, prelude, [tree.row(e) for e in outputs]


def _series(name: str, system, variables, field, watched: int) -> list[str]:
    """The kernel name(s, order, W, c) -> h in plain Python on any number type (eplab.extended):
    the series of the variables to any `order` in the rows of W, its convolutions `dot` over
    slices of W, and the step they allow (from the first `watched` variables' coefficients)."""
    import sympy as sp

    tree, prelude, out = _decomposed(system, variables, field, sp.pycode)
    # x^[i+1] = f^[i] / (i + 1): the division itself, since a reciprocal would be a double's
    derivative = [f"W[{k}, i + 1] = W[{o}, i] / (i + 1)" if isinstance(o, int) else
                  f"W[{k}, i + 1] = (({o}) if i == 0 else 0.0) / (i + 1)" for k, o in enumerate(out)]  # fmt: skip
    lines = [
        f"def {name}(s, order, W, c):",
        '    """The series to `order` in the rows of W, and the step they allow."""',
        *(f"    W[{k}, 0] = s[{k}]" for k in range(system.dimension)),
        *(f"    {symbol} = {value}" for symbol, value in prelude),
        "    for i in range(order):",
        *(f"        {line}" for op in tree.ops for line in _recurrence(op)),
        *(f"        {line}" for line in derivative),
        *_step_rule(watched),
    ]
    return [f"{name.upper()}_ROWS = {tree.size}", "\n".join(lines)]


def _c_written_out(system, order: int, lanes: bool) -> str:
    """The state's series to `order` written out in C, every coefficient a local w{row}_{i}
    (registers, not memory), as heyoka writes its Taylor kernels; the state's coefficients then
    stored in W for the step rule and the sums. taylor(s, W, c) -> h on one orbit, or with lanes
    taylor_block(S, W, c, h) on the EPLAB_LANES columns of S, all of it one loop over the lanes,
    which the compiler vectorises (W is (rows, order + 1, EPLAB_LANES))."""
    from eplab.codegen import ccode

    d = system.dimension
    tree, prelude, out = _decomposed(system, list(system.state), list(system.field), ccode)
    load = (lambda k: f"S[{k} * EPLAB_LANES + l]") if lanes else (lambda k: f"s[{k}]")
    body = [f"const double w{k}_0 = {load(k)};" for k in range(d)]
    for i in range(order):
        body += [line for op in tree.ops for line in _written_recurrence(op, i)]
        r = repr(1.0 / (i + 1))
        body += [f"const double w{k}_{i + 1} = w{o}_{i} * {r};" if isinstance(o, int) else
                 f"const double w{k}_{i + 1} = {f'({o}) * {r}' if i == 0 else '0.0'};" for k, o in enumerate(out)]  # fmt: skip
    constants = [f"    const double {symbol} = {value};" for symbol, value in prelude]
    if lanes:
        body += [f"W[({k * (order + 1) + i}) * EPLAB_LANES + l] = w{k}_{i};" for i in range(order + 1) for k in range(d)]
        lines = [*constants, "    for (int l = 0; l < EPLAB_LANES; l++) {", *(f"        {x}" for x in body), "    }",
                 "    for (int l = 0; l < EPLAB_LANES; l++)",
                 f"        h[l] = taylor_step(W + l, {order}, EPLAB_LANES, {d});"]  # fmt: skip
        head = "void taylor_block(const double *S, double *W, const double *c, double *h)"
    else:
        body += [f"W[{k * (order + 1) + i}] = w{k}_{i};" for i in range(order + 1) for k in range(d)]
        lines = [*constants, *(f"    {x}" for x in body), f"    return taylor_step(W, {order}, 1, {d});"]
        head = "double taylor(const double *s, double *W, const double *c)"
    from eplab.codegen import function

    return function(head, lines, f"the series to order {order} written out, and the step{'s' * lanes} they allow")


def _c_series(system, variables, field) -> tuple[int, str]:
    """tangent_taylor(s, v, order, W, c) -> h in C: the series of the state and its tangent
    vector to any `order` in the rows of W, by loops over the orders; the step from the
    state's coefficients. And the rows of W it fills."""
    from eplab.codegen import ccode, function

    tree, prelude, out = _decomposed(system, variables, field, ccode)
    D = system.dimension
    derivative = [f"W[{k} * n + i + 1] = W[{o} * n + i] * r;" if isinstance(o, int) else
                  f"W[{k} * n + i + 1] = (i == 0 ? ({o}) : 0.0) * r;" for k, o in enumerate(out)]  # fmt: skip
    lines = [
        "    const int64_t n = order + 1;",
        *(f"    W[{k} * n] = s[{k}];" for k in range(D)),
        *(f"    W[{D + k} * n] = v[{k}];" for k in range(D)),
        *(f"    const double {symbol} = {value};" for symbol, value in prelude),
        "    for (int64_t i = 0; i < order; i++) {",
        *(f"        {line}" for op in tree.ops for line in _c_recurrence(op)),
        "        const double r = 1.0 / (i + 1);",
        *(f"        {line}" for line in derivative),
        "    }",
        f"    return taylor_step(W, order, 1, {D});",
    ]
    head = "double tangent_taylor(const double *s, const double *v, int64_t order, double *W, const double *c)"
    return tree.size, function(head, lines, "the series of the state and its tangent vector, and the step they allow")


def _written_recurrence(op: tuple, i: int) -> list[str]:
    """One node's coefficient of order i in C, a sum written out over the coefficients 0..i of
    its operands (the recurrences of the module docstring)."""
    kind, w = op[0], op[1]
    at = lambda row, k: f"w{row}_{k}"
    let = lambda row, value: f"const double {at(row, i)} = {value};"
    if kind == "add":
        return [let(w, f"{at(op[2], i)} + {at(op[3], i)}")]
    if kind == "add_scalar":
        return [let(w, at(op[2], i) + (f" + ({op[3]})" if i == 0 else ""))]
    if kind == "mul_scalar":
        return [let(w, f"({op[3]}) * {at(op[2], i)}")]
    if kind == "mul":
        u, v = op[2], op[3]
        if u == v:  # a square: each cross term twice
            cross = [f"{at(u, j)} * {at(u, i - j)}" for j in range((i + 1) // 2)]
            middle = [f"{at(u, i // 2)} * {at(u, i // 2)}"] if i % 2 == 0 else []
            return [let(w, " + ".join(([f"2.0 * ({' + '.join(cross)})"] if cross else []) + middle))]
        return [let(w, " + ".join(f"{at(u, j)} * {at(v, i - j)}" for j in range(i + 1)))]
    if kind == "pow":
        u, a = op[2], op[3]
        if i == 0:
            return [let(w, f"pow({at(u, 0)}, {a})")]
        terms = " + ".join(f"(({a}) * {i - j} - {j}) * {at(u, i - j)} * {at(w, j)}" for j in range(i))
        return [let(w, f"({terms}) / ({i} * {at(u, 0)})")]
    if kind == "exp":
        u = op[2]
        if i == 0:
            return [let(w, f"exp({at(u, 0)})")]
        return [let(w, "(" + " + ".join(f"{j} * {at(u, j)} * {at(w, i - j)}" for j in range(1, i + 1)) + f") / {i}")]
    if kind == "sincos":
        u, c = op[2], w + 1
        if i == 0:
            return [let(w, f"sin({at(u, 0)})"), let(c, f"cos({at(u, 0)})")]
        sine = " + ".join(f"{j} * {at(u, j)} * {at(c, i - j)}" for j in range(1, i + 1))
        cosine = " + ".join(f"{j} * {at(u, j)} * {at(w, i - j)}" for j in range(1, i + 1))
        return [let(w, f"({sine}) / {i}"), let(c, f"-({cosine}) / {i}")]
    raise AssertionError(kind)


def _c_recurrence(op: tuple) -> list[str]:
    """The i-th coefficient of one node in C, from the coefficients 0..i of its operands; row r's
    coefficient j at W[r * n + j]."""
    kind, w = op[0], op[1]
    at = lambda row, j="i": f"W[{row} * n + {j}]"
    if kind == "add":
        return [f"{at(w)} = {at(op[2])} + {at(op[3])};"]
    if kind == "add_scalar":
        return [f"{at(w)} = {at(op[2])} + (i == 0 ? ({op[3]}) : 0.0);"]
    if kind == "mul_scalar":
        return [f"{at(w)} = ({op[3]}) * {at(op[2])};"]
    if kind == "mul":
        return [(f"{{ double acc = 0.0; for (int64_t j = 0; j <= i; j++) acc += {at(op[2], 'j')} * {at(op[3], 'i - j')};"
                 f" {at(w)} = acc; }}")]  # fmt: skip
    if kind == "pow":
        u, a = op[2], op[3]
        return [f"if (i == 0) {at(w, 0)} = pow({at(u, 0)}, {a});",
                (f"else {{ double acc = 0.0; for (int64_t j = 0; j < i; j++) acc += (({a}) * (i - j) - j) * {at(u, 'i - j')}"
                 f" * {at(w, 'j')}; {at(w)} = acc / (i * {at(u, 0)}); }}")]  # fmt: skip
    if kind == "exp":
        u = op[2]
        return [f"if (i == 0) {at(w, 0)} = exp({at(u, 0)});",
                (f"else {{ double acc = 0.0; for (int64_t j = 1; j <= i; j++) acc += j * {at(u, 'j')} * {at(w, 'i - j')};"
                 f" {at(w)} = acc / i; }}")]  # fmt: skip
    if kind == "sincos":
        u, c = op[2], w + 1
        return [f"if (i == 0) {{ {at(w, 0)} = sin({at(u, 0)}); {at(c, 0)} = cos({at(u, 0)}); }}",
                ("else { double acc_s = 0.0, acc_c = 0.0; for (int64_t j = 1; j <= i; j++) {"
                 f" acc_s += j * {at(u, 'j')} * {at(c, 'i - j')}; acc_c += j * {at(u, 'j')} * {at(w, 'i - j')}; }}"
                 f" {at(w)} = acc_s / i; {at(c)} = -acc_c / i; }}")]  # fmt: skip
    raise AssertionError(kind)


# The step rule: rho = min over the last ORDERS_READ orders m of (scale / max_k |x_k^[m]|)^(1/m),
# the step rho / e^2 exp(-0.7 / (order - 1)) (the module docstring), in logarithms (a log an
# order and one exp, cheaper than a power an order); coefficient m of row k at
# W[(k (order + 1) + m) stride], for one orbit (stride 1) or a lane of a block
_C_STEP_RULE = f"""/* the step the series' last {ORDERS_READ} orders allow (eplab.methods.taylor) */
static inline double taylor_step(const double *W, int64_t order, int64_t stride, int watched) {{
    double scale = 1.0;
    for (int k = 0; k < watched; k++) scale = eplab_max(scale, fabs(W[k * (order + 1) * stride]));
    double log_rho = INFINITY;
    for (int64_t m = order - {ORDERS_READ - 1} > 1 ? order - {ORDERS_READ - 1} : 1; m <= order; m++) {{
        double top = 0.0;
        for (int k = 0; k < watched; k++) top = eplab_max(top, fabs(W[(k * (order + 1) + m) * stride]));
        if (top > 0.0) log_rho = eplab_min(log_rho, (log(scale) - log(top)) / m);
    }}
    return exp(log_rho - 2.0 - 0.7 / (order - 1));
}}"""


def _step_rule(watched: int) -> list[str]:
    """The step rule above, in Python (eplab.extended)."""
    return [
        "    scale = 1.0",
        f"    for k in range({watched}):",
        "        scale = max(scale, abs(W[k, 0]))",
        "    log_rho = math.inf",
        f"    for m_ in range(max(1, order - {ORDERS_READ - 1}), order + 1):",
        "        top = 0.0",
        f"        for k in range({watched}):",
        "            top = max(top, abs(W[k, m_]))",
        "        if top > 0.0:",
        "            log_rho = min(log_rho, (math.log(scale) - math.log(top)) / m_)",
        "    return math.exp(log_rho - 2.0 - 0.7 / (order - 1))",
    ]


def _recurrence(op: tuple) -> list[str]:
    """The i-th coefficient of one node in Python, from the coefficients 0..i of its operands."""
    kind, w = op[0], op[1]
    if kind == "add":
        return [f"W[{w}, i] = W[{op[2]}, i] + W[{op[3]}, i]"]
    if kind == "add_scalar":
        return [f"W[{w}, i] = W[{op[2]}, i] + ({op[3]} if i == 0 else 0.0)"]
    if kind == "mul_scalar":
        return [f"W[{w}, i] = ({op[3]}) * W[{op[2]}, i]"]
    if kind == "mul":
        return [f"W[{w}, i] = dot(W[{op[2]}, :i + 1], W[{op[3]}, i::-1])"]
    if kind == "pow":
        u, a = op[2], op[3]
        return ["if i == 0:", f"    W[{w}, 0] = W[{u}, 0] ** ({a})", "else:", "    acc = 0.0", "    for j in range(i):",
                f"        acc += (({a}) * (i - j) - j) * W[{u}, i - j] * W[{w}, j]",
                f"    W[{w}, i] = acc / (i * W[{u}, 0])"]  # fmt: skip
    if kind == "exp":
        u = op[2]
        return ["if i == 0:", f"    W[{w}, 0] = math.exp(W[{u}, 0])", "else:", "    acc = 0.0",
                "    for j in range(1, i + 1):", f"        acc += j * W[{u}, j] * W[{w}, i - j]", f"    W[{w}, i] = acc / i"]  # fmt: skip
    if kind == "sincos":
        u, c = op[2], w + 1
        return ["if i == 0:", f"    W[{w}, 0] = math.sin(W[{u}, 0])", f"    W[{c}, 0] = math.cos(W[{u}, 0])", "else:",
                "    acc_s = 0.0", "    acc_c = 0.0", "    for j in range(1, i + 1):",
                f"        acc_s += j * W[{u}, j] * W[{c}, i - j]", f"        acc_c += j * W[{u}, j] * W[{w}, i - j]",
                f"    W[{w}, i] = acc_s / i", f"    W[{c}, i] = -acc_c / i"]  # fmt: skip
    raise AssertionError(kind)


TAYLOR = Taylor()
