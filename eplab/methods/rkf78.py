"""Fehlberg's RKF7(8): 13 stages, an embedded 7th/8th-order pair with step-size control.

E. Fehlberg, "Classical fifth-, sixth-, seventh-, and eighth-order Runge-Kutta formulas
with stepsize control", NASA TR R-287 (1968), Table X (the same rationals are in
jacobwilliams/rklib `rkf78` and Boost.Odeint `runge_kutta_fehlberg78`).

eplab advances the 7th-order solution, as Fehlberg designed it (no local extrapolation);
the estimate (41/840) h (k1 + k11 - k12 - k13) is that solution's local error, O(h^8).
"""

from fractions import Fraction as F

from eplab.methods.base import RungeKutta, tableau_rows

C = (F(0), F(2, 27), F(1, 9), F(1, 6), F(5, 12), F(1, 2), F(5, 6), F(1, 6), F(2, 3), F(1, 3), F(1), F(0), F(1))

A = {
    (2, 1): F(2, 27),
    (3, 1): F(1, 36), (3, 2): F(1, 12),
    (4, 1): F(1, 24), (4, 3): F(1, 8),
    (5, 1): F(5, 12), (5, 3): F(-25, 16), (5, 4): F(25, 16),
    (6, 1): F(1, 20), (6, 4): F(1, 4), (6, 5): F(1, 5),
    (7, 1): F(-25, 108), (7, 4): F(125, 108), (7, 5): F(-65, 27), (7, 6): F(125, 54),
    (8, 1): F(31, 300), (8, 5): F(61, 225), (8, 6): F(-2, 9), (8, 7): F(13, 900),
    (9, 1): F(2), (9, 4): F(-53, 6), (9, 5): F(704, 45), (9, 6): F(-107, 9), (9, 7): F(67, 90),
    (9, 8): F(3),
    (10, 1): F(-91, 108), (10, 4): F(23, 108), (10, 5): F(-976, 135), (10, 6): F(311, 54),
    (10, 7): F(-19, 60), (10, 8): F(17, 6), (10, 9): F(-1, 12),
    (11, 1): F(2383, 4100), (11, 4): F(-341, 164), (11, 5): F(4496, 1025), (11, 6): F(-301, 82),
    (11, 7): F(2133, 4100), (11, 8): F(45, 82), (11, 9): F(45, 164), (11, 10): F(18, 41),
    (12, 1): F(3, 205), (12, 6): F(-6, 41), (12, 7): F(-3, 205), (12, 8): F(-3, 41),
    (12, 9): F(3, 41), (12, 10): F(6, 41),
    (13, 1): F(-1777, 4100), (13, 4): F(-341, 164), (13, 5): F(4496, 1025), (13, 6): F(-289, 82),
    (13, 7): F(2193, 4100), (13, 8): F(51, 82), (13, 9): F(33, 164), (13, 10): F(12, 41),
    (13, 12): F(1),
}  # fmt: skip

B7 = (F(41, 840), 0, 0, 0, 0, F(34, 105), F(9, 35), F(9, 35), F(9, 280), F(9, 280), F(41, 840), 0, 0)
B8 = (0, 0, 0, 0, 0, F(34, 105), F(9, 35), F(9, 35), F(9, 280), F(9, 280), 0, F(41, 840), F(41, 840))

RKF78 = RungeKutta(
    name="rk78",
    order=7,
    c=C,
    A=tableau_rows(A, 13),
    b=tuple(F(x) for x in B7),
    b_hat=tuple(F(x) for x in B8),
    source="Fehlberg, NASA TR R-287 (1968), Table X",
)
