"""The paper's SI: Yoshida's triple jump of the Strang step, fourth order.

psi(h) = S(g h) S((1 - 2g) h) S(g h), g = 1/(2 - 2^(1/3)).
H. Yoshida, Phys. Lett. A 150 (1990) 262, eq. (4.4); Tuwankotta & Quispel sec. 4.1.
"""

from eplab.methods.base import Composition, compose
from eplab.methods.strang import STRANG

GAMMA = 1.0 / (2.0 - 2.0 ** (1.0 / 3.0))
YOSHIDA4 = (GAMMA, 1.0 - 2.0 * GAMMA, GAMMA)

SI = Composition(
    name="si",
    order=4,
    flows=compose(STRANG.flows, YOSHIDA4),
    source="Yoshida (1990) triple jump of Strang; Tuwankotta & Quispel sec. 4.1",
)
