# %% [markdown]
# # The paper in ten cells
#
# Tuwankotta & Quispel, *Geometric numerical integration applied to the elastic pendulum at
# higher order resonance*: their symplectic splitting SI against RK4 and RKF7(8), on the
# 4:1 resonance at eps = 0.05, truncated at degree 5. Each cell checks the numbers it shows.

# %%
import numpy as np

import eplab

# %% [markdown]
# **Fig. 3, right panel**: H - H(0) to t = 1e5 at dt = 0.05. SI's error stays bounded, RK4's
# drifts away, RKF7(8) (its own steps at rtol = atol = 1e-14) stays small.

# %%
drift = eplab.run("energy-drift", dt=0.05)
print({m: row["max_abs_energy_error"] for m, row in drift.metrics.items()})
assert drift.metrics["si"]["max_abs_energy_error"] < 2e-6
assert drift.metrics["rk4"]["max_abs_energy_error"] > 1.0
assert drift.metrics["rk78"]["max_abs_energy_error"] < 1e-6

# %%
# the recording inline, in rerun's viewer (pip install 'eplab[notebook]'), methods side by side
drift

# %%
# the last 10 s of SI's H - H(0) at every step, as numpy arrays
t, dH = drift.series["si"]["energy/tail"]
print(t[[0, -1]], np.abs(dH).max())
assert t[-1] == 1e5 and np.abs(dH).max() <= drift.metrics["si"]["max_abs_energy_error"]

# %% [markdown]
# **Fig. 2**: the normal mode z = sqrt(2 H2 / w_z) sin(w_z t) to t = 1e5 at dt = 0.025: the
# error of SI and RKF7(8) at the last 200 sample times is far below RK4's. Then **Fig. 4**, the
# section z = 0, p_z > 0 of 20 orbits, and **Table 1**'s measurement for one eps.

# %%
mode = eplab.run("error-vs-time")
errors = {m: row["max_abs_error"] for m, row in mode.metrics.items()}
print(errors)
assert errors["si"] < 1e-3 and errors["rk78"] < 1e-6 and errors["rk4"] > 10 * errors["si"]

# %%
# Fig. 4: 20 orbits on H2 = 5 to t = 5e3, the 4:1 chain of islands, SI's and RKF7(8)'s points alike
sections = eplab.run("section-4-1", methods=["si", "rk78"])
points = {m: sum(len(xy) for xy in q.values()) for m, q in sections.points.items()}
print(points)
assert points["si"] > 10_000 and abs(points["si"] / points["rk78"] - 1) < 0.01

# %%
# Table 1, one row: d_eps of 4:1 at eps = 0.05 from the chain's separatrices, and the pendulum model's
domain = eplab.resonance_domain("4:1", 0.05)
print(f"d_eps = {domain.d_eps:.4f}, pendulum model {domain.d_check:.4f}, flags {domain.flags}")
assert not domain.flags and abs(domain.d_check / domain.d_eps - 1) < 0.01
