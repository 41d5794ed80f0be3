"""Yoshida's sixth-order composition of the Strang step (solution A, 7 stages).

psi(h) = S(w3 h) S(w2 h) S(w1 h) S(w0 h) S(w1 h) S(w2 h) S(w3 h), w0 = 1 - 2 (w1 + w2 + w3).
H. Yoshida, Phys. Lett. A 150 (1990) 262, Table 1, solution A (his w1..w3).
"""

from eplab.methods.base import Composition, compose
from eplab.methods.strang import STRANG

W1, W2, W3 = -1.17767998417887100695, 0.23557321335935813368, 0.78451361047755726382
W0 = 1.0 - 2.0 * (W1 + W2 + W3)
YOSHIDA6 = (W3, W2, W1, W0, W1, W2, W3)

YOSHIDA6_METHOD = Composition(
    name="yoshida6",
    order=6,
    flows=compose(STRANG.flows, YOSHIDA6),
    source="Yoshida (1990) Table 1, solution A: 7 Strang steps",
)
