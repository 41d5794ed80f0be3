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

This file is the method: its data (Taylor) and the writer of its kernels on the contract of
eplab.orbits, whose self-stepping drivers (run_taylor, run_taylor_tangents) call them.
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
    self_stepping: bool = True  # picks its own step: eplab.orbits runs it by run_taylor
    max_order: int = 40  # tolerances down to e^-78

    @property
    def order(self) -> int:  # the order at the default tolerance 1e-12, for catalogues
        return order_for(1e-12)

    @property
    def stages(self) -> int:
        """What a step costs in the work-precision study's evaluations: one series (whose own
        cost grows as the order squared; the wall time says what it costs)."""
        return 1

    def step_kernels(self, system) -> list[str]:
        """taylor, dense, tangent_taylor and dense_tangent as Python source for this system."""
        import sympy as sp

        D = system.dimension
        v = sp.symbols(f"__v0:{D}", real=True)
        J = system.jacobian
        tangent = [sp.Add(*(J[i, j] * v[j] for j in range(D) if J[i, j] != 0)) for i in range(D)]
        return [
            *_series("taylor", system, list(system.state), list(system.field), watched=D),
            *_series("tangent_taylor", system, [*system.state, *v], [*system.field, *tangent], watched=D),
            _dense("dense", D, "s, tau, table, c", "table"),
            _dense("dense_tangent", 2 * D, "tau, table", "table", split=D),
        ]


class _Decomposition:
    """The field as nodes of elementary operations, each with its row of the coefficient array W:
    rows 0 .. D - 1 the variables, then one per node (two for a sine and cosine)."""

    def __init__(self, variables, moving):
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
            return sp.pycode(e)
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
                result = self.node("pow", u, sp.pycode(exponent))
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


def _series(name: str, system, variables, field, watched: int, compiled: bool = True) -> list[str]:
    """The kernel name(s, [v,] order, W, c) -> h: the series of the variables to `order` in the
    rows of W, and the step they allow (from the first `watched` variables' coefficients).
    Compiled, for numba; or not, for plain Python on any number type (eplab.extended), the
    convolutions then as `dot` over slices of W."""
    import sympy as sp

    D = len(variables)
    params = {s: sp.Symbol(f"c[{i}]") for i, s in enumerate(system.symbols)}
    # a polynomial component in Horner form: fewer products, each a convolution of series
    horner = lambda f: sp.horner(f, *variables) if f.is_polynomial(*variables) and f != 0 else f
    shared, outputs = sp.cse([horner(sp.expand(sp.sympify(f))).subs(params, simultaneous=True) for f in field],
                             symbols=sp.numbered_symbols("__t"))  # fmt: skip
    tree = _Decomposition(variables, variables)
    prelude = []  # the shared constants of the parameters, computed once a step
    for symbol, e in shared:
        r = tree.row(e)
        if isinstance(r, int):
            tree.rows[symbol] = r
            tree.moving.add(symbol)
        else:
            prelude.append(f"    {symbol} = {r}")
    out = [tree.row(e) for e in outputs]
    derivative = [f"W[{k}, i + 1] = W[{o}, i] / (i + 1)" if isinstance(o, int) else
                  f"W[{k}, i + 1] = (({o}) if i == 0 else 0.0) / (i + 1)" for k, o in enumerate(out)]  # fmt: skip
    d = system.dimension
    args = ", ".join(["s", *(["v"] if D > d else []), "order", "W", "c"])
    load = [f"    W[{k}, 0] = s[{k}]" for k in range(d)] + [f"    W[{d + k}, 0] = v[{k}]" for k in range(D - d)]
    lines = [
        *(['@njit(nogil=True, fastmath={"contract"})'] if compiled else []),
        f"def {name}({args}):",
        '    """The series to `order` in the rows of W, and the step they allow."""',
        *load,
        *prelude,
        "    for i in range(order):",
        *(f"        {line}" for op in tree.ops for line in _recurrence(op, compiled)),
        *(f"        {line}" for line in derivative),
        "    scale = 1.0",
        f"    for k in range({watched}):",
        "        scale = max(scale, abs(W[k, 0]))",
        "    rho = math.inf",
        f"    for m in range(max(1, order - {ORDERS_READ - 1}), order + 1):",
        "        top = 0.0",
        f"        for k in range({watched}):",
        "            top = max(top, abs(W[k, m]))",
        "        if top > 0.0:",
        "            rho = min(rho, (scale / top) ** (1.0 / m))",
        "    return rho / math.e**2 * math.exp(-0.7 / (order - 1))",
    ]
    return [f"{name.upper()}_ROWS = {tree.size}", "\n".join(lines)]


def _recurrence(op: tuple, compiled: bool = True) -> list[str]:
    """The i-th coefficient of one node, from the coefficients 0..i of its operands."""
    kind, w = op[0], op[1]
    if kind == "add":
        return [f"W[{w}, i] = W[{op[2]}, i] + W[{op[3]}, i]"]
    if kind == "add_scalar":
        return [f"W[{w}, i] = W[{op[2]}, i] + ({op[3]} if i == 0 else 0.0)"]
    if kind == "mul_scalar":
        return [f"W[{w}, i] = ({op[3]}) * W[{op[2]}, i]"]
    if kind == "mul":
        u, v = op[2], op[3]
        if not compiled:
            return [f"W[{w}, i] = dot(W[{u}, :i + 1], W[{v}, i::-1])"]
        return ["acc = 0.0", "for j in range(i + 1):", f"    acc += W[{u}, j] * W[{v}, i - j]", f"W[{w}, i] = acc"]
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


def _dense(name: str, size: int, args: str, table: str, split: int | None = None) -> str:
    """The series in the rows of `table` summed at tau (Horner): the state there."""
    body = [
        "    order = table.shape[1] - 1",
        *(f"    y{k} = table[{k}, order]" for k in range(size)),
        "    for i in range(order - 1, -1, -1):",
        *(f"        y{k} = y{k} * tau + table[{k}, i]" for k in range(size)),
    ]
    result = (f"({', '.join(f'y{k}' for k in range(size))},)" if split is None else
              f"({', '.join(f'y{k}' for k in range(split))},), ({', '.join(f'y{k}' for k in range(split, size))},)")  # fmt: skip
    return "\n".join(["@njit(nogil=True, fastmath={\"contract\"}, inline=\"always\")", f"def {name}({args}):",
                      *body, f"    return {result}"])  # fmt: skip


TAYLOR = Taylor()
