"""The classical fourth-order Runge-Kutta method (Kutta 1901)."""

from fractions import Fraction as F

from eplab.methods.base import RungeKutta, tableau_rows

RK4 = RungeKutta(
    name="rk4",
    order=4,
    c=(F(0), F(1, 2), F(1, 2), F(1)),
    A=tableau_rows({(2, 1): F(1, 2), (3, 2): F(1, 2), (4, 3): F(1)}, 4),
    b=(F(1, 6), F(1, 3), F(1, 3), F(1, 6)),
    source="Kutta (1901); Hairer, Norsett & Wanner, Solving ODEs I, Table 1.2",
)
