"""Compiled kernels: modules written from the symbolic model and a method's data, then cached.

Two kinds of generated module, each one file in the kernel cache:

- a model module per structure (a truncation degree, or "full"): H, its vector field, the
  H^1 kick and the H^2 coupling g(Z) as straight-line code in coefficient slots c[i], the
  slots' values at (w_z, w_phi, eps), and the drivers of eplab.drivers bound to the
  compositions' step (eplab.flows), which reads a method's flows from a table at run time:
  every composition, a user's own too, runs on this module without compiling anything new;
- a module per structure and Runge-Kutta tableau: its stages written out with only the
  non-zero entries, and the same drivers bound to it.

A driver bound to a module's kernels is an entry point of that module, under the driver's
name (and `<name>_parallel`, on every core). numba compiles an entry point at its first
call, so a run compiles only what it calls, and caches the machine code beside the module
(or under NUMBA_CACHE_DIR), keyed there by the CPU. A module's file name is a digest of all
its text follows from (the generating code of eplab, the tableau, the versions of sympy,
numba and llvmlite), so a warm start finds it without running sympy.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import inspect
import logging
import os
import re
import sys
import threading
from functools import cache
from pathlib import Path

from eplab import drivers, flows
from eplab.errors import EplabError
from eplab.methods.base import Composition, RungeKutta

log = logging.getLogger(__name__)

OPTIONS = 'nogil=True, fastmath={"contract"}'
INLINE = f'{OPTIONS}, inline="always"'  # a method's step: inlined into each driver's loop
ENTRY_OPTIONS = {False: f"cache=True, {OPTIONS}", True: 'cache=True, parallel=True, fastmath={"contract"}'}
# the names a driver takes its kernels by (eplab.drivers, eplab.flows); a module binds those it has
KERNELS = ("step", "pair", "block", "energy", "field", "kick", "coupling", "kick_tangent", "coupling_tangent",
           "field_tangent", "tangent_step", "tangent_pair", "tangent_block", *drivers.BINDINGS)
GENERATORS = ("hamiltonian.py", "kernels.py", "flows.py", "drivers.py")


def cache_dir() -> Path:
    root = os.environ.get("EPLAB_CACHE_DIR") or Path.home() / ".cache" / "eplab"
    return Path(root) / "kernels"


@cache
def _code_digest(generators: tuple[str, ...] = GENERATORS) -> str:
    """What every generated text follows from, besides its own inputs: the generating files of
    eplab and the versions of sympy, numba and llvmlite."""
    here = Path(__file__).parent
    parts = [(here / name).read_text() for name in generators]
    parts += [importlib.metadata.version(p) for p in ("sympy", "numba", "llvmlite")]
    return _digest(*parts)


def _digest(*parts: str) -> str:
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


def _slug(key: int | str) -> str:
    return "full" if key == "full" else f"d{key}"


def describe(key: int | str) -> str:
    return "full" if key == "full" else f"degree-{key}"


# ---------------------------------------------------------------- the model


@cache
def structure(degree: int):
    """Monomial exponents of the truncated H and their symbolic coefficients (w_z, w_phi, eps)."""
    import sympy as sp

    from eplab import hamiltonian as ham

    terms = sp.Poly(ham.truncated_hamiltonian(degree), *ham.STATE).terms()
    powers, coefficients = zip(*terms)
    return powers, coefficients


def slots():
    """The coefficient vector c as sympy symbols c[i]."""
    import sympy as sp

    return sp.IndexedBase("c")


def slotted_splitting(key: int | str):
    """The splitting of H written with coefficient slots c[i]: for a degree, one slot per
    monomial's coefficient; for "full", the closed forms in c = (sqrt(w_z), sqrt(w_phi), eps),
    so that no square root is taken per call."""
    import sympy as sp

    from eplab import hamiltonian as ham

    C = slots()
    if key == "full":
        s_z, s_phi, e = sp.symbols("s_z s_phi e", positive=True)
        parts = ham.full_splitting()
        put = lambda ex: ex.subs({ham.w_z: s_z**2, ham.w_phi: s_phi**2, ham.eps: e}).subs({s_z: C[0], s_phi: C[1], e: C[2]})
        return ham.Splitting(h1=put(parts.h1), g=put(parts.g), h3=put(parts.h3))
    powers, _ = structure(key)
    slotted = sp.Add(*(C[i] * sp.Mul(*(s**k for s, k in zip(ham.STATE, p))) for i, p in enumerate(powers)))
    return ham.split(slotted)


def slot_values(key: int | str):
    """The value of each slot c[i] as a sympy expression in (w_z, w_phi, eps)."""
    import sympy as sp

    from eplab import hamiltonian as ham

    return (sp.sqrt(ham.w_z), sp.sqrt(ham.w_phi), ham.eps) if key == "full" else structure(key)[1]


class _Slots:
    """The coefficient vector c of a model module: the model's own slots, then one slot per
    compound coefficient of a generated polynomial (-3 c[0], 2 c[1] + c[4], ...), computed once
    per model in `coefficients`, so that a call multiplies no constant of its own."""

    def __init__(self, base: int):
        self.base, self.compound = base, {}

    def fold(self, e):
        """e as sum_k c[k] m_k over its monomials m_k in the state: the monomials' common
        factor outside, the rest in Horner form."""
        import sympy as sp

        from eplab import hamiltonian as ham

        if not e.is_polynomial(*ham.STATE):
            return e
        monomial = lambda m: sp.Mul(*(s**k for s, k in zip(ham.STATE, m)))
        common, rest = sp.Poly(e, *ham.STATE).terms_gcd()
        terms = [self._slot(a) * monomial(m) for m, a in rest.terms()]
        return monomial(common) * sp.horner(sp.Add(*terms), *ham.STATE)

    def _slot(self, a):
        import sympy as sp

        if isinstance(a, sp.Indexed):
            return a
        k = self.compound.setdefault(a, self.base + len(self.compound))
        return slots()[k]

    def compound_values(self) -> str:
        """The compound slots as Python on the tuple c of the model's own."""
        import sympy as sp

        return "".join(f"float({sp.pycode(a)}), " for a in self.compound)


def _function(name: str, args: str, outputs, slots_: _Slots, linear=()) -> str:
    """A compiled function returning the outputs, each folded into slots; with `linear` =
    (variables, directions), their directional derivatives sum_j d(output)/d(x_j) dx_j instead,
    each partial derivative folded apart (the directions are arguments, not coefficients)."""
    import sympy as sp

    if linear:
        folded = [sp.Add(*(slots_.fold(sp.diff(e, x)) * d for x, d in zip(*linear))) for e in outputs]
    else:
        folded = [slots_.fold(e) for e in outputs]
    shared, reduced = sp.cse(folded, symbols=sp.numbered_symbols("t"))
    body = [f"    {s} = {sp.pycode(e)}" for s, e in shared]
    result = ", ".join(sp.pycode(e) for e in reduced)
    return "\n".join([f"@njit({OPTIONS})", f"def {name}({args}):", *body, f"    return {result}"])


def model_source(key: int | str) -> str:
    """Python source of the model module for one truncation degree, or "full"."""
    import sympy as sp

    from eplab import hamiltonian as ham

    parts = slotted_splitting(key)
    H = parts.total
    dH = [sp.diff(H, s) for s in ham.STATE]
    state = "Z, Phi, P_z, P_phi"
    values = ", ".join(f"float({sp.pycode(v)})" for v in slot_values(key))
    slots_ = _Slots(len(slot_values(key)))
    header = [
        f'"""The {describe(key)} model, written by eplab.kernels from eplab.hamiltonian: do not edit."""',
        "import math",
        "",
        "from numba import njit",
        "",
        "from eplab import drivers, flows",
        "",
        f"STRUCTURE = {key!r}",
    ]
    field = [dH[2], dH[3], -dH[0], -dH[1]]  # Hamilton's equations
    # H^1 and H^2 each have a field that its own flow leaves unchanged (it depends only on the
    # coordinates that flow keeps), so the flow for time t is x + t f(x), and its Jacobian,
    # exact for the discrete map, is 1 + t Df(x): the tangent kernels return Df dx. The
    # state itself advances by `kick` and `coupling`, so that a tangent run follows, bit for
    # bit, the orbit the method computes without one.
    d = sp.symbols("dZ dPhi dP_z dP_phi", real=True)
    kick = [sp.diff(parts.h1, ham.Z), sp.diff(parts.h1, ham.Phi)]  # -f of P_z, P_phi
    coupling = [parts.g, sp.diff(parts.g, ham.Z)]
    functions = [
        _function("energy", f"{state}, c", [H], slots_),
        _function("field", f"{state}, c", field, slots_),
        _function("kick", "Z, Phi, c", kick, slots_),
        _function("coupling", "Z, c", coupling, slots_),
        _function("field_tangent", f"{state}, {', '.join(map(str, d))}, c", field, slots_, (ham.STATE, d)),
        _function("kick_tangent", "Z, Phi, dZ, dPhi, c", kick, slots_, ((ham.Z, ham.Phi), d[:2])),
        _function("coupling_tangent", "Z, P_phi, dZ, dP_phi, c", [sp.diff(parts.h2, ham.P_phi), -sp.diff(parts.h2, ham.Z)],
                  slots_, ((ham.Z, ham.P_phi), (d[0], d[3]))),  # Df dx of Phi, P_z
    ]
    coefficients = "\n".join([
        f"def coefficients({', '.join(map(str, (ham.w_z, ham.w_phi, ham.eps)))}):",
        '    """The slots c[i] at these frequencies and eps: the model\'s own, then the compound ones."""',
        f"    c = ({values},)",
        f"    return c + ({slots_.compound_values()})",
    ])  # fmt: skip
    compositions = [
        _entry(flows.composition_step, name="step", options=INLINE),
        _entry(flows.composition_block, name="block", options=INLINE),
        _entry(flows.composition_tangent_block, name="tangent_block", options=INLINE),
    ]
    entries = [_entry(getattr(drivers, name)) for name in drivers.MODEL_ENTRIES]
    kernels = {"step", "block", "tangent_block", "energy", "field", "kick", "coupling"}
    return "\n\n\n".join(["\n".join(header), coefficients, *functions, *compositions, *entries, *_drivers(kernels)]) + "\n"


@cache
def model_module(key: int | str):
    """The model module of this structure, written on first use and imported."""
    name = f"eplab_model_{_slug(key)}_{_digest(_code_digest(), repr(key))}"
    return _load(name, lambda: model_source(key))


# ---------------------------------------------------------------- the methods


def _weighted(weights, q: int) -> str:
    """sum_i w_i k_i[q] over the non-zero weights, with each rational as its nearest double."""
    return " + ".join(f"{float(a)!r} * k{j + 1}[{q}]" for j, a in enumerate(weights) if a != 0) or "0.0"


def _advanced(weights, q: int) -> str:
    """y_q + sum_i (h w_i) k_i[q], the latest stage added last: after it is known, one fused
    multiply-add to go (h w_i is the same for every q and, inside a fixed-step loop, hoisted)."""
    return " + ".join([f"y{q}", *(f"h * {float(a)!r} * k{j + 1}[{q}]" for j, a in enumerate(weights) if a != 0)])


def _stages(method: RungeKutta, tangent: bool = False) -> list[str]:
    """The stages k_i = f(y + h sum_j a_ij k_j) of a tableau, y = (y0, y1, y2, y3); with the
    tangent, beside each the stage Df v of the variational equations, v = (y4, ..., y7), as
    k_i[4..7] (so the state's stages are the step's own, bit for bit)."""
    lines = []
    for i, row in enumerate(method.A, start=1):
        y = ", ".join(_advanced(row, q) for q in range(4))
        if not tangent:
            lines.append(f"    k{i} = field({y}, c)")
            continue
        v = ", ".join(_advanced(row, q) for q in range(4, 8))
        lines += [f"    x{i} = ({y})", f"    k{i} = field(*x{i}, c) + field_tangent(*x{i}, {v}, c)"]
    return lines


def _runge_kutta(method: RungeKutta) -> list[str]:
    """step(s, h, table, c), and for an embedded pair pair(s, h, c) -> (state, h sum (b - b_hat)_i k_i);
    beside them the same tableau on the variational equations d/dt (y, v) = (f, Df v), whose
    tangent map is the derivative of the step: tangent_step(s, v, h, c) -> (*state, *tangent),
    one 8-tuple, or for a pair tangent_pair(s, v, h, c) -> ((*state, *tangent), the state's error),
    which only the adaptive driver takes (a pair at fixed steps is its tableau without b_hat)."""
    # an embedded pair costs 13 stages a step: called, not inlined, it costs its call alone
    name, signature, options = ("pair", "s, h, c", OPTIONS) if method.adaptive else ("step", "s, h, table, c", INLINE)
    lines = [f"@njit({options})", f"def {name}({signature}):", "    y0, y1, y2, y3 = s", *_stages(method)]
    new = ", ".join(_advanced(method.b, q) for q in range(4))
    error = ", ".join(f"h * ({_weighted([x - y for x, y in zip(method.b, method.b_hat)], q)})" for q in range(4)
                      ) if method.adaptive else ""  # fmt: skip
    tangent = "\n".join([
        f"@njit({OPTIONS if method.adaptive else INLINE})",
        f"def {'tangent_pair' if method.adaptive else 'tangent_step'}(s, v, h, c):",
        "    y0, y1, y2, y3 = s",
        "    y4, y5, y6, y7 = v",
        *_stages(method, tangent=True),
        f"    return ({new}, {', '.join(_advanced(method.b, q) for q in range(4, 8))})" + (f", ({error})" * bool(error)),
    ])  # fmt: skip
    if not method.adaptive:
        return ["\n".join([*lines, f"    return ({new})"]), tangent]
    step = "\n".join([f"@njit({INLINE})", "def step(s, h, table, c):", "    return pair(s, h, c)[0]"])
    return ["\n".join([*lines, f"    return ({new}), ({error})"]), step, tangent]


def runge_kutta_source(key: int | str, method: RungeKutta) -> str:
    """Python source of the module of a Runge-Kutta tableau on the model of this structure."""
    model = model_module(key).__name__
    header = [
        f'"""{method.name} on the {describe(key)} model, written by eplab.kernels from its tableau: do not edit.',
        "",
        f"{method.source}",
        '"""',
        "from numba import njit",
        "",
        "from eplab import drivers",
        f"from {model} import energy, field, field_tangent",
        "",
        f"METHOD = {method.name!r}",
    ]
    kernels = {"step", "energy", "field"} | ({"pair", "tangent_pair"} if method.adaptive else {"tangent_step", "tangent_block"})
    tangent_block = [] if method.adaptive else [_entry(drivers.pointwise_tangent_block, name="tangent_block",
                                                       options=INLINE)]  # fmt: skip
    return "\n\n\n".join(["\n".join(header), *_runge_kutta(method), *tangent_block, *_drivers(kernels)]) + "\n"


def method_module(key: int | str, method):
    """The module a method runs on: the model module for a composition (its flows are data),
    a module of its own, written on first use, for a Runge-Kutta tableau."""
    if isinstance(method, Composition):
        return model_module(key)
    if isinstance(method, RungeKutta):
        return _runge_kutta_module(key, method)
    raise EplabError(f"{method.name} runs on systems of eplab.model only: the elastic pendulum's kernels take "
                     "compositions and explicit tableaus")


@cache
def _runge_kutta_module(key: int | str, method: RungeKutta):
    model = model_module(key)  # imported first: the method's module imports it by name
    slug = re.sub(r"\W", "_", method.name)
    data = repr((method.A, method.b, method.b_hat))
    name = f"eplab_{slug}_{_slug(key)}_{_digest(model.__name__, method.name, method.source, data)}"
    return _load(name, lambda: runge_kutta_source(key, method))


# ---------------------------------------------------------------- entry points and the cache


def _bound(function) -> list[str]:
    """The leading parameters of a driver that name kernels."""
    params = list(inspect.signature(function).parameters)
    return params[: next(i for i, p in enumerate(params) if p not in KERNELS)]


def _entry(function, name: str | None = None, options: str = ENTRY_OPTIONS[False]) -> str:
    """A function of eplab.drivers or eplab.flows with this module's kernels bound: by default
    an entry point that Python calls, under the function's name, cached."""
    params = list(inspect.signature(function).parameters)
    free = params[len(_bound(function)) :]
    where = function.__module__.rsplit(".", 1)[-1]
    return "\n".join([
        f"@njit({options})",
        f"def {name or function.__name__}({', '.join(free)}):",
        f"    return {where}.{function.__name__}({', '.join(params)})",
    ])  # fmt: skip


def _drivers(kernels: set) -> list[str]:
    """The out-of-line kernels and the entry points a module with these kernels can bind."""
    out = []
    for name, driver in drivers.BINDINGS.items():
        if set(_bound(getattr(drivers, driver))) <= kernels:
            out.append(_entry(getattr(drivers, driver), name=name))
            kernels = kernels | {name}
    for name, variants in drivers.METHOD_ENTRIES.items():
        function = getattr(drivers, name)
        if set(_bound(function)) <= kernels:
            out += [_entry(function, name + ("_parallel" if on_every_core else ""), ENTRY_OPTIONS[on_every_core])
                    for on_every_core in variants]  # fmt: skip
    return out


def _load(name: str, source):
    """Import the module `name` from the cache, writing it first from source() if absent.

    The text is written to a private file (of this process and thread) and linked into place,
    never replacing one that is there: concurrent first runs each write their own and one wins,
    whole.
    """
    path = cache_dir() / f"{name}.py"
    if not path.exists():
        text = source()
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{name}.{os.getpid()}.{threading.get_ident()}.tmp")  # a writer of its own
        tmp.write_text(text)
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass
        finally:
            tmp.unlink()
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def is_compiled(module) -> bool:
    """Whether numba's cache holds machine code of a driver bound in this module."""
    entry = next(v for k, v in vars(module).items() if k.startswith("run_"))
    locator = getattr(getattr(entry, "_cache", None), "_cache_path", None)
    return locator is not None and any(Path(locator).glob(f"{module.__name__}.run_*.nbi"))


def uncompiled(key: int | str, methods) -> list:
    """Of these methods, one for each module this machine has not compiled drivers of (the
    compositions share one), said in the log."""
    todo = {}
    for m in methods:
        module = method_module(key, m)
        if not is_compiled(module):
            todo.setdefault(module.__name__, []).append(m)
    if todo:
        names = ", ".join(m.name for group in todo.values() for m in group)
        log.info("compiling %s for the %s model: first run on this machine", names, describe(key))
    return [group[0] for group in todo.values()]
