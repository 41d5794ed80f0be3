"""Yoshida's eighth-order composition of the Strang step (solution D, 15 stages).

psi(h) = S(w7 h) ... S(w1 h) S(w0 h) S(w1 h) ... S(w7 h), w0 = 1 - 2 (w1 + ... + w7).
H. Yoshida, Phys. Lett. A 150 (1990) 262, Table 2, solution D. Yoshida gives 15 digits: the
eighth-order conditions then hold to about 1e-15, enough in double precision.
"""

from eplab.methods.base import Composition, compose
from eplab.methods.strang import STRANG

W = (0.102799849391985, -1.96061023297549, 1.93813913762276, -0.158240635368243, -1.44485223686048,
     0.253693336566229, 0.914844246229740)  # fmt: skip  w1 .. w7
W0 = 1.0 - 2.0 * sum(W)
YOSHIDA8 = (*W[::-1], W0, *W)

YOSHIDA8_METHOD = Composition(
    name="yoshida8",
    order=8,
    flows=compose(STRANG.flows, YOSHIDA8),
    source="Yoshida (1990) Table 2, solution D: 15 Strang steps",
)
