"""The drivers: time as n*dt, samples, landing, envelopes, failures, and stop requests."""

import threading

import numpy as np
import pytest

from eplab.errors import EplabError
from eplab.integration import Probe, integrate, step
from eplab.methods import METHODS

SI, RK4, RK78, DOP853 = (METHODS[n] for n in ("si", "rk4", "rk78", "dop853"))


def test_fixed_step_samples_between_grid_points_are_partial_steps(model41, energy_start):
    dt, s = 0.05, np.array([1.0, 1.02, 1.05, 2.5])
    tr = integrate(model41, SI, energy_start, 3.0, dt=dt, probe=Probe("energy", samples=s))
    grid = energy_start
    for _ in range(20):  # to t = 1.0
        grid = step(model41, SI, grid, dt)
    np.testing.assert_array_equal(tr.sampled[0], grid)
    np.testing.assert_array_equal(tr.sampled[1], step(model41, SI, grid, s[1] - 1.0))
    # the orbit continues from the grid, not from the sample
    np.testing.assert_array_equal(tr.sampled[2], step(model41, SI, grid, dt))


def test_adaptive_steps_land_on_samples_and_agree_with_dop853(model41, energy_start):
    s = np.linspace(10.0, 50.0, 9)
    rk = integrate(model41, RK78, energy_start, 50.0, rtol=1e-13, atol=1e-13, probe=Probe("energy", samples=s))
    dop = integrate(model41, DOP853, energy_start, 50.0, rtol=1e-13, atol=1e-13, probe=Probe("energy", samples=s))
    assert rk.t == 50.0 and rk.complete
    assert np.abs(rk.sampled - dop.sampled).max() < 1e-9
    assert 0.01 < rk.step_min <= rk.step_max < 0.1


@pytest.mark.parametrize("h0", [1e10, np.inf])
def test_a_first_step_that_overflows_is_rejected_and_shrinks(model41, energy_start, h0):
    """A trial step that leaves finite values has no error estimate (NaN): it counts as the
    worst, shrinks by factor_min and the run goes on (the controller once read NaN as exact
    and grew the step back to infinity, for ever)."""
    rk = integrate(model41, RK78, energy_start, 5.0, h0=h0, probe=Probe("energy"))
    ref = integrate(model41, RK78, energy_start, 5.0, probe=Probe("energy"))
    assert rk.complete and rk.rejected <= 10  # from 5 (t_end) to the ~0.02 it accepts: 3 measured
    assert np.abs(rk.state - ref.state).max() < 1e-12


def test_fixed_step_time_is_n_dt(model41, energy_start):
    tr = integrate(model41, SI, energy_start, 10.0, dt=0.1, probe=Probe("energy", tail=10.0))
    np.testing.assert_array_equal(tr.tail[:, 0], np.arange(1, 101) * 0.1)


@pytest.mark.parametrize("method, kw", [(SI, {"dt": 0.05}), (RK78, {"rtol": 1e-12, "atol": 1e-12})], ids=["si", "rk78"])
def test_envelope_holds_every_steps_extremes(model41, energy_start, method, kw):
    t_end, bins = 20.0, 8
    tr = integrate(model41, method, energy_start, t_end, probe=Probe("energy", bins=bins, tail=t_end), **kw)
    t, v = tr.tail[:, 0], tr.tail[:, 5]
    # the same compiled H; FMA contraction may round differently where it is inlined: a few ulps of H
    h0 = model41.energy(energy_start)[0]
    np.testing.assert_allclose(v, model41.energy(tr.tail[:, 1:5]) - h0, rtol=0, atol=4 * np.spacing(h0))
    b = np.minimum((t / (t_end / bins)).astype(int), bins - 1)
    for i in range(bins):
        assert tr.envelope[i, 0] == v[b == i].min() and tr.envelope[i, 1] == v[b == i].max()


def test_non_finite_state_stops_with_the_time_and_keeps_what_it_computed(model41):
    # RK4 is unstable for w_z dt = 4 > 2.8: the state grows to overflow
    tr = integrate(model41, RK4, [0.0, 0.1, 1.0, 0.0], 1000.0, dt=1.0, probe=Probe("energy", bins=100))
    assert tr.status == "nonfinite" and 0 < tr.failed_at < 1000
    assert np.all(np.isfinite(tr.state)) and tr.t == tr.failed_at - 1.0
    assert np.isfinite(tr.envelope[0]).all() and np.isnan(tr.envelope[-1]).all()


def test_stop_request_returns_what_was_computed(model41, energy_start):
    stop = threading.Event()
    tr = integrate(model41, SI, energy_start, 1e5, dt=0.01, probe=Probe("energy"), stop=stop,
                   progress=lambda fraction: stop.set())  # asked to stop after the first chunk
    assert tr.status == "interrupted" and 0 < tr.t < 1e5 and tr.steps == round(tr.t / 0.01)
    reached = np.isfinite(tr.envelope[:, 0])
    assert reached[0] and not reached[-1]
    assert np.abs(tr.envelope[reached]).max() < 1e-6


def test_bad_requests_are_refused(model41, energy_start):
    with pytest.raises(EplabError, match="whole number of steps"):
        integrate(model41, SI, energy_start, 1.0, dt=0.3)
    with pytest.raises(EplabError, match="must be positive"):
        integrate(model41, SI, energy_start, -1.0, dt=0.1)
    with pytest.raises(EplabError, match="short runs"):
        integrate(model41, DOP853, energy_start, 1e5)
    with pytest.raises(EplabError, match="sorted"):
        integrate(model41, SI, energy_start, 1.0, dt=0.1, probe=Probe(samples=np.array([0.5, 0.2])))
