"""The Poincare map P of Sigma = {Z = 0, P_z > 0} on one level H = E0 of the integrated model.

Points of Sigma are (Phi, P_phi); P_z is solved from H = E0 (not H2 = E0: then P maps one
energy level to itself and is area-preserving). Every evaluation integrates continuous
trajectories with a fixed-step method and locates each return on the method's own partial
step; a trajectory is never restarted at a section point, which would mix the method's
modified-energy levels and break area preservation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from eplab.errors import EplabError
from eplab.integration import system_of
from eplab.pendulum import Model


def lift(model: Model, energy: float, xy) -> np.ndarray:
    """States (Z = 0, Phi, P_z > 0, P_phi) above points of Sigma on H = energy; NaN rows off the level.
    On a system of eplab.model, its own lift onto q[0] = 0."""
    if not isinstance(model, Model):
        return model.lift(xy, energy)
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    flat = np.column_stack([np.zeros(len(xy)), xy[:, 0], np.zeros(len(xy)), xy[:, 1]])
    pz2 = 2.0 * (energy - model.energy(flat)) / model.frequencies[0]
    states = flat.copy()
    states[:, 2] = np.sqrt(np.where(pz2 > 0.0, pz2, np.nan))
    states[~(pz2 > 0.0)] = np.nan
    return states


@dataclass(frozen=True)
class SectionMap:
    model: Model
    method: object  # a fixed-step method: a Composition or a Runge-Kutta tableau
    dt: float
    energy: float

    def __post_init__(self):
        if self.method.adaptive:
            raise EplabError(f"the section map needs a fixed-step method; {self.method.name} is adaptive")
        if not self.dt > 0:
            raise EplabError(f"dt = {self.dt} must be positive")
        self.model.check_energy(self.energy)

    def lift(self, xy) -> np.ndarray:
        return lift(self.model, self.energy, xy)

    def advance(self, states: np.ndarray, returns: int, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Continue the trajectories `states` (updated in place) by `returns` returns.

        Returns the points (orbits, returns // stride, 2) of every stride-th return and a mask
        of the orbits that made all their returns; failed orbits are NaN from where they stopped.
        """
        n = states.shape[0]
        points = np.full((n, returns // stride, 2), np.nan)
        counts = np.zeros(n, dtype=np.int64)
        live = np.all(np.isfinite(states), axis=1)
        X = np.ascontiguousarray(states[live])
        sub = np.full((X.shape[0], returns // stride, 2), np.nan)
        sub_counts = np.zeros(X.shape[0], dtype=np.int64)
        if X.shape[0]:
            self._returns(X, returns, stride, sub, sub_counts)
        states[live], points[live], counts[live] = X, sub, sub_counts
        ok = counts == returns
        states[~ok] = np.nan
        return points, ok

    @cached_property
    def engine(self):
        """The method on the engine of the model's system (made once, not per evaluation)."""
        from eplab.engine import Engine

        return Engine(system_of(self.model), self.method)

    @cached_property
    def patience(self) -> int:
        """Steps without a return after which an orbit counts as no longer returning: eight
        periods of the spring (q[0]'s oscillation)."""
        return 8 * int(2.0 * math.pi / (system_of(self.model).mode[0] * self.dt)) + 64

    def compile(self) -> None:
        """Compile, or load from the cache, what this map runs: its orbits one by one, and a
        composition's in blocks."""
        self.engine.warm(("returns",))

    def _returns(self, X, returns: int, stride: int, points, counts) -> None:
        """X on by `returns` returns, in place; every stride-th return's point in `points`, the
        returns made in `counts`."""
        run = self.engine.returns(X, returns, self.dt, stride, self.patience)
        others = [k for k in range(X.shape[1]) if k not in (0, X.shape[1] // 2)]
        kept = run.crossings["state"][:, :, others]
        made = np.arange(kept.shape[1])[None, :] < run.orbit["crossings"][:, None]
        points[:] = np.where(made[:, :, None], kept, np.nan)
        counts[:] = run.orbit["returns"]
        X[:] = run.X

    def __call__(self, xy, returns: int) -> np.ndarray:
        """P^returns of points of Sigma (NaN where an orbit leaves the level or stops returning)."""
        states = self.lift(xy)
        points, ok = self.advance(states, returns, stride=returns)
        out = points[:, -1, :]
        out[~ok] = np.nan
        return out
