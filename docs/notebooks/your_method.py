# %% [markdown]
# # Your own method
#
# A method is data: a composition of the three exact flows of the splitting, defined here,
# runs wherever a shipped method does. Suzuki's fourth-order composition of five Strang steps
# (M. Suzuki, Phys. Lett. A 146 (1990) 319) against the paper's SI (Yoshida's three).

# %%
import numpy as np

import eplab
from eplab.methods import METHODS
from eplab.methods.base import Composition, compose

p = 1 / (4 - 4 ** (1 / 3))
suzuki4 = Composition("suzuki4", 4, compose(METHODS["strang"].flows, (p, p, 1 - 4 * p, p, p)), "Suzuki (1990)")
print(len(suzuki4.flows), "flows a step;", len(METHODS["si"].flows), "for SI")

# %% [markdown]
# Its order, from the energy error of one orbit at dt and dt/2:

# %%
x0 = eplab.paper_model().on_h2_surface(5.0, 0.0, 1.55, 0.0)
errors = [eplab.integrate(suzuki4, x0, 1000.0, dt=dt).max_energy_error for dt in (0.1, 0.05)]
order = np.log2(errors[0] / errors[1])
print(f"max |H - H(0)|: {errors[0]:.3g} at dt = 0.1, {errors[1]:.3g} at dt = 0.05: order {order:.2f}")
assert abs(order - 4) < 0.3

# %% [markdown]
# Work against precision beside SI: final-state error and cost per step size on the
# energy-drift orbit to t = 1000 (the study `eplab run work-precision` runs, shortened).

# %%
wp = eplab.run("work-precision", methods=["si", suzuki4], orbits=["energy-drift"], dts=[0.1, 0.05, 0.025],
               tolerances=[1e-10], scipy_tolerances=[1e-7], repeats=1, reference_tol=1e-20)
runs = wp.summary["orbits"]["energy-drift"]["runs"]
for run in runs:
    print(f"{run['method']:<8} dt = {run['value']:<6} evaluations {run['evaluations']:>7}  final error {run['final_error']:.3e}")
error = {(r["method"], r["value"]): r["final_error"] for r in runs}
evaluations = {(r["method"], r["value"]): r["evaluations"] for r in runs}
# n Strang steps merged make n + 1 kicks: Suzuki's 6 force evaluations a step to SI's 4, and
# at the same step an error 15-70 times smaller, so it wins at equal work too
assert all(2 * evaluations["suzuki4", dt] == 3 * evaluations["si", dt] for dt in (0.1, 0.05, 0.025))
assert all(10 * error["suzuki4", dt] < error["si", dt] for dt in (0.1, 0.05, 0.025))
assert error["suzuki4", 0.05] < error["si", 0.025]  # 120000 evaluations against 160000

# %%
# the work-precision diagram, inline in rerun's viewer (pip install 'eplab[notebook]')
wp
