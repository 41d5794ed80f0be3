"""The compiled core: methods as data (a user's own included), what compiles, and the cache."""

import dataclasses
import json
import logging
import os
import subprocess
import sys
import textwrap
from fractions import Fraction as F

import numpy as np
import pytest

from eplab import codegen
from eplab.engine import on_every_core
from eplab.integration import Probe, integrate
from eplab.methods import METHODS
from eplab.methods.base import Composition, RungeKutta, compose, tableau_rows
from eplab.pendulum import Model, Resonance

# Suzuki's fractal composition of the Strang step, fourth order (Phys. Lett. A 146 (1990) 319)
P = 1.0 / (4.0 - 4.0 ** (1.0 / 3.0))
SUZUKI4 = Composition(
    name="suzuki4",
    order=4,
    flows=compose(METHODS["strang"].flows, (P, P, 1.0 - 4.0 * P, P, P)),
    source="Suzuki (1990), five Strang steps",
)
# Kutta's third-order method (Hairer, Norsett & Wanner, Solving ODEs I, Table 1.1)
KUTTA3 = RungeKutta(
    name="kutta3",
    order=3,
    c=(F(0), F(1, 2), F(1)),
    A=tableau_rows({(2, 1): F(1, 2), (3, 1): F(-1), (3, 2): F(2)}, 3),
    b=(F(1, 6), F(2, 3), F(1, 6)),
    source="Kutta (1901), third order",
)


def measured_order(model, method, x0, dts, t_end=4.0):
    """log2 of the ratio of global errors at dt and dt/2, against Yoshida 8 at dt/8."""
    exact = integrate(model, METHODS["yoshida8"], x0, t_end, dt=dts[-1] / 8, probe=Probe("none")).state
    errors = [np.abs(integrate(model, method, x0, t_end, dt=dt, probe=Probe("none")).state - exact).max() for dt in dts]
    return np.log2(errors[0] / errors[1])


@pytest.fixture(scope="module")
def coupled():
    return Model(Resonance.parse("4:1"), 0.3, 5)


def test_a_users_own_composition_runs_unregistered(coupled):
    """Defined here, in no file of eplab: it compiles from its data, keeps the energy like a
    symplectic method (bounded, no drift) and shows its order 4. At dt = 0.02, 0.01 the next
    term of the error is (dt)^2 ~ 1e-4 of the leading one: the ratio is 2^4 within 0.1."""
    assert "suzuki4" not in METHODS
    x0 = coupled.on_h2_surface(2.0, 0.1, 1.2, 0.3)
    assert abs(measured_order(coupled, SUZUKI4, x0, (0.02, 0.01)) - 4) < 0.1
    tr = integrate(coupled, SUZUKI4, x0, 200.0, dt=0.05, probe=Probe("energy", bins=4, tail=0.0))
    first, last = np.abs(tr.envelope[0]).max(), np.abs(tr.envelope[-1]).max()
    assert last < 2 * first  # bounded: no secular drift over the run


@pytest.mark.slow
def test_a_users_own_tableau_runs_unregistered(coupled):
    x0 = coupled.on_h2_surface(2.0, 0.1, 1.2, 0.3)
    assert abs(measured_order(coupled, KUTTA3, x0, (0.01, 0.005)) - 3) < 0.1


def test_compositions_share_the_models_kernels_and_keep_their_own_flows(model41, energy_start):
    """A composition is data: any number of them, a user's own with a registered name among
    them, run on the model's one compiled module, each with its own flows."""
    other = Composition("si", 4, compose(METHODS["strang"].flows, (0.5, 0.5)), "two half Strang steps")
    system = model41.system
    module = codegen.method_module(system, METHODS["si"])
    assert codegen.method_module(system, SUZUKI4) is module and codegen.method_module(system, other) is module
    integrate(model41, METHODS["si"], energy_start, 1.0, dt=0.05, probe=Probe("none"))
    compiled = len(module.run_fixed.overloads)
    runs = {m.flows: integrate(model41, m, energy_start, 1.0, dt=0.05, probe=Probe("none")).state
            for m in (METHODS["si"], SUZUKI4, other)}  # fmt: skip
    assert len(module.run_fixed.overloads) == compiled  # nothing compiled for the other two
    si, suzuki, halves = runs.values()
    assert np.abs(si - halves).max() > 1e-9 and np.abs(si - suzuki).max() > 1e-9


def test_a_tableau_is_keyed_by_its_data_not_its_name(model41):
    renamed = dataclasses.replace(KUTTA3, b=(F(1, 4), F(1, 2), F(1, 4)))
    a, b = codegen.method_module(model41.system, KUTTA3), codegen.method_module(model41.system, renamed)
    assert a.__name__ != b.__name__ and a.__name__.startswith("eplab_kutta3_elastic_pendulum_degree_5_")


# a fresh process: integrates with Strang and RK4 (quick to compile), then reports numba's
# cache statistics of the entry points it called
PROBE_RUN = textwrap.dedent("""
    import json, sys
    from eplab import codegen
    from eplab.integration import Probe, integrate
    from eplab.methods import METHODS
    from eplab.pendulum import Model, Resonance
    model = Model(Resonance.parse("4:1"), 0.05, 5)
    x0 = model.on_h2_surface(5.0, 0.0, 1.55, 0.0)
    si = integrate(model, METHODS["strang"], x0, 5.0, dt=0.05, probe=Probe("energy"))
    rk = integrate(model, METHODS["rk4"], x0, 5.0, dt=0.05, probe=Probe("energy"))
    entries = [codegen.method_module(model.system, METHODS[m]).run_fixed for m in ("strang", "rk4")]
    entries.append(codegen.system_module(model.system).energies)
    print(json.dumps({"state": [*si.state, *rk.state],
                      "hits": sum(sum(e.stats.cache_hits.values()) for e in entries),
                      "misses": sum(sum(e.stats.cache_misses.values()) for e in entries)}))
""")


# a fresh process that compiles only the model's energy (quicker still), with the same report
PROBE_ENERGY = textwrap.dedent("""
    import json
    from eplab import codegen
    from eplab.pendulum import Model, Resonance
    model = Model(Resonance.parse("4:1"), 0.05, 5)
    energy = model.energy(model.on_h2_surface(5.0, 0.0, 1.55, 0.0))
    entry = codegen.system_module(model.system).energies
    print(json.dumps({"state": energy.ravel().tolist(), "hits": sum(entry.stats.cache_hits.values()),
                      "misses": sum(entry.stats.cache_misses.values())}))
""")


def fresh_run(cache, numba_cache=None, script=PROBE_RUN):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["EPLAB_CACHE_DIR"] = str(cache)
    if numba_cache is not None:
        env["NUMBA_CACHE_DIR"] = str(numba_cache)
    return subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip


def finish(process) -> dict:
    out, err = process.communicate(timeout=600)
    assert process.returncode == 0, err
    return json.loads(out.splitlines()[-1])


@pytest.mark.slow
def test_two_cold_processes_at_once_then_a_warm_one(tmp_path):
    """Started together on an empty cache, both compile and agree to the bit; the text of each
    module is linked into place whole, and a third process loads everything numba cached."""
    first, second = fresh_run(tmp_path), fresh_run(tmp_path)
    a, b = finish(first), finish(second)
    # the later of the two may find a kernel the other has already written (seen on a busy
    # host): each compiled or loaded all three, one of them compiled all three, and they agree
    assert a["misses"] + a["hits"] == b["misses"] + b["hits"] == 3 and max(a["misses"], b["misses"]) == 3
    assert a["state"] == b["state"]
    root = tmp_path / "kernels"
    assert sorted(p.name.split("_")[1] for p in root.glob("*.py")) == ["rk4", "system"]  # Strang runs on the system's
    assert not list(root.glob(".*.tmp"))
    assert list((root / "__pycache__").glob("*.nbi"))  # numba's code lives beside the modules
    warm = finish(fresh_run(tmp_path))
    assert (warm["hits"], warm["misses"], warm["state"]) == (3, 0, a["state"])


@pytest.mark.slow
def test_numba_cache_dir_holds_the_machine_code_when_set(tmp_path):
    cold = finish(fresh_run(tmp_path / "eplab", tmp_path / "numba", PROBE_ENERGY))
    assert not (tmp_path / "eplab" / "kernels" / "__pycache__").exists()
    assert list((tmp_path / "numba").rglob("eplab_system_elastic_pendulum_degree_5_*.energies-*.nbi"))
    warm = finish(fresh_run(tmp_path / "eplab", tmp_path / "numba", PROBE_ENERGY))
    assert (cold["misses"], warm["hits"], warm["misses"], warm["state"]) == (1, 1, 0, cold["state"])


def test_a_first_run_says_each_compile_as_it_finishes(caplog):
    """The wait before a first run's progress shows: each job that returns a name is logged as
    it finishes, from the spawned processes that compile one method per core."""
    with caplog.at_level(logging.INFO, logger="eplab.engine"):
        on_every_core(os.path.basename, ["/kernels/si", "/kernels/rk4"])
    said = sorted(r.getMessage().split(" (")[0] for r in caplog.records)
    assert said == ["compiled rk4", "compiled si"]
