"""The swing about the normal mode: the model's own linearisation is Ince's equation, whose
instability intervals beyond the third are closed (why deps-law's Phi^2 resonances fall one
power of eps faster than (N - 4)/2)."""

import numpy as np
import pytest

from eplab.analysis.chaos import tangent_map
from eplab.analysis.normal_mode import instability, swing_trace
from eplab.methods import get_method
from eplab.pendulum import Model, Resonance


@pytest.mark.parametrize("a", [0.05, 0.1])
def test_the_full_models_swing_about_the_normal_mode_is_inces_equation(a):
    """3:1 on the full model, H2 = 5: SI's tangent map over one spring period along the normal
    mode (4000 steps, where SI's error is below 1e-13 here) has the transverse trace of
    v'' + (1 - rho / (1 + a cos tau)) v = 0 to round-off (measured 4e-14)."""
    resonance, E = Resonance.parse("3:1"), 5.0
    w_z, w_phi = resonance.m, resonance.n
    eps = a * w_z / np.sqrt(2 * E)  # z = eps Z / sqrt(w_z), and Z swings by sqrt(2 E / w_z)
    start = np.array([0.0, 0.0, np.sqrt(2 * E / w_z), 0.0])
    steps = 4000
    x, J = tangent_map(Model(resonance, eps, resonance.order, full=True), get_method("si"), start,
                       2 * np.pi / w_z / steps, steps)  # fmt: skip
    assert np.abs(x - start).max() < 1e-12  # the normal mode is periodic with the spring's period
    assert abs(J[1, 1] + J[3, 3] - swing_trace(w_phi / w_z, a)) < 1e-12


def test_only_the_first_and_third_instability_intervals_are_open():
    """The j-th interval (j w_z = 2 w_phi): j = 1 (the swing-spring) opens like a (|tr| - 2 like a^2),
    j = 3 like a^3 (|tr| - 2 like a^6: 2.2e-9 and 1.5e-7 at a = 0.1 and 0.2); j = 4 .. 7 stay closed
    to round-off at a = 0.3, where a fourth interval open like the third, with a coefficient of
    one, would reach |tr| - 2 ~ a^8 = 7e-5."""
    one = [instability(1, a) for a in (0.1, 0.2)]
    assert np.log(one[1] / one[0]) / np.log(2) == pytest.approx(2.0, abs=0.2)
    three = [instability(3, a) for a in (0.1, 0.2)]
    assert three[0] > 1e-9 and np.log(three[1] / three[0]) / np.log(2) == pytest.approx(6.0, abs=0.3)
    for j in (4, 5, 6, 7):
        assert instability(j, 0.3) < 1e-11, j
