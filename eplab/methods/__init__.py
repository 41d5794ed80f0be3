"""The integrators, by name. Each is data (eplab.methods.base) run by a compiled driver."""

from eplab.arguments import shown
from eplab.errors import EplabError
from eplab.methods.base import Composition, RungeKutta
from eplab.methods.blanes2013 import ABA864, ABA1064
from eplab.methods.blanes_moan import BM4, BM6
from eplab.methods.dop853 import DOP853
from eplab.methods.extrapolated import EXTRAP8, EXTRAP12
from eplab.methods.gauss_legendre import GAUSS4, GAUSS6
from eplab.methods.processed import PLF764
from eplab.methods.rk4 import RK4
from eplab.methods.rkf78 import RKF78
from eplab.methods.saba import SABA, SABAC, SBAB
from eplab.methods.si import SI
from eplab.methods.strang import STRANG
from eplab.methods.taylor import TAYLOR
from eplab.methods.yoshida6 import YOSHIDA6_METHOD
from eplab.methods.yoshida8 import YOSHIDA8_METHOD

METHODS = {
    m.name: m
    for m in (SI, STRANG, YOSHIDA6_METHOD, YOSHIDA8_METHOD, *SABA, *SABAC, *SBAB, ABA864, ABA1064, BM4, BM6, RK4, RKF78, DOP853,
              GAUSS4, GAUSS6, TAYLOR, PLF764, EXTRAP8, EXTRAP12)
}


USER: dict = {}  # methods registered at run time (eplab.run), which worker processes are sent too


def register(method) -> str:
    """Make a user's own Composition or RungeKutta known by its name, wherever a study takes
    method names; returns the name. A name already taken by a different method is refused."""
    if not isinstance(method, (Composition, RungeKutta)):
        raise EplabError(f"{shown(method)} is not a method: a name, a Composition or a RungeKutta")
    known = METHODS.get(method.name)
    if known is not None and known != method:
        raise EplabError(f"another method is already named {shown(method.name)}")
    METHODS[method.name] = USER[method.name] = method
    return method.name


def get_method(name: str):
    try:
        return METHODS[name]
    except KeyError:
        raise EplabError(f"unknown method {shown(name)}; known: {', '.join(METHODS)}") from None
