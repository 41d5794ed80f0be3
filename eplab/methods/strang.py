"""Strang splitting: F1(h/2) F2(h/2) F3(h) F2(h/2) F1(h/2), second order.

G. Strang, SIAM J. Numer. Anal. 5 (1968) 506; the paper's eq. for phi_tau (sec. 4.1).
"""

from eplab.methods.base import Composition, strang_flows

STRANG = Composition(
    name="strang",
    order=2,
    flows=strang_flows("H1", "H2", "H3"),
    source="Strang (1968); Tuwankotta & Quispel sec. 4.1",
)
