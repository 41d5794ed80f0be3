"""Dormand & Prince's DOP853 through scipy.integrate.solve_ivp: an independent cross-check.

Hairer, Norsett & Wanner, Solving ODEs I (2nd ed.), sec. II.10; scipy's coefficients in
scipy/integrate/_ivp/dop853_coefficients.py. Its step loop is Python, so runs stay short.
"""

from eplab.methods.base import Scipy

DOP853 = Scipy(
    name="dop853",
    order=8,
    scipy_name="DOP853",
    source="Dormand & Prince (1980); scipy.integrate.solve_ivp(method='DOP853')",
    max_t_end=2000.0,
)
