# %% [markdown]
# # Your own Hamiltonian
#
# A system is a sympy expression H(q, p): eplab derives its field, Jacobian and splitting,
# writes the compiled kernels and runs every method on them. Henon-Heiles (Henon & Heiles,
# Astron. J. 69 (1964) 73), typed here as a user would type it.

# %%
import numpy as np
import sympy as sp

import eplab

x, y, px, py = sp.symbols("x y p_x p_y")
hh = eplab.model((px**2 + py**2) / 2 + (x**2 + y**2) / 2 + x**2 * y - y**3 / 3, q=[x, y], p=[px, py],
                 name="henon-heiles")
print("splitting:", " + ".join(f"{part.name} {part.expression}" for part in hh.splitting.parts))
print("reversors:", hh.reversors)

# %% [markdown]
# One orbit with SI against the same orbit with the 8th-order Yoshida composition at a quarter of
# the step: SI's energy error is bounded, and its final state agrees to its order.

# %%
x0 = [0.0, 0.1, 0.4, 0.05]
si = eplab.integrate("si", x0, 200.0, dt=0.02, model=hh)
fine = eplab.integrate("yoshida8", x0, 200.0, dt=0.005, model=hh)
difference = float(np.max(np.abs(si.final - fine.final)))
print(f"SI at dt = 0.02: max |H - H(0)| = {si.max_energy_error:.2e}, final state off by {difference:.2e}")
assert si.max_energy_error < 1e-8 and difference < 1e-6

# %% [markdown]
# The section x = 0, p_x > 0: points are given in (y, p_y) and lifted onto H = E0. Below the
# escape energy 1/6 every orbit keeps returning.

# %%
P = eplab.section("si", [[0.1, 0.0], [0.3, 0.0]], 50, dt=0.02, E0=1 / 12, model=hh)
print("returns:", P.shape, "all finite:", bool(np.isfinite(P).all()))
assert P.shape == (2, 50, 2) and np.isfinite(P).all()

# %% [markdown]
# The share of chaotic orbits (MEGNO <Y> > 3) on a grid of the section grows with the energy, as
# Henon and Heiles found.

# %%
grid = np.stack(np.meshgrid(np.linspace(-0.35, 0.55, 10), np.linspace(-0.35, 0.35, 8)), axis=-1).reshape(-1, 2)
share = {}
for E in (1 / 12, 1 / 7):
    inside = grid[np.isfinite(hh.lift(grid, E)).all(axis=1)]
    found = eplab.chaos("si", inside, 1000.0, dt=0.02, E0=E, model=hh)
    share[E] = float(np.mean(found.megno > 3))
    print(f"E = {E:.4f}: {share[E]:.0%} of {len(inside)} points chaotic")
assert share[1 / 12] < share[1 / 7]

# %% [markdown]
# A shipped system runs every study by name in a recipe: the chaos map of the section at E = 1/8,
# shortened here, with the Gauss-Legendre method (implicit, symplectic for any H) beside SI.

# %%
chaos_map = eplab.run("henon-heiles-chaos-map", grid=[40, 40], t_end=300.0, methods=["si", "gauss4"], points=[[0.3, 0.0]])
fractions = {m: row["chaotic_fraction"] for m, row in chaos_map.metrics.items()}
print("chaotic share:", {m: round(f, 3) for m, f in fractions.items()})
assert abs(fractions["si"] - fractions["gauss4"]) < 0.05

# %%
# the map, inline in rerun's viewer (pip install 'eplab[notebook]')
chaos_map
