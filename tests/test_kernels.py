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
from helpers import libraries

from eplab import codegen, kernels, models, orbits
from eplab.engine import Warm, compile_ahead
from eplab.integration import Probe, integrate
from eplab.kernels import _verdict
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
    them, run on the model's one compiled library, each with its own flows."""
    other = Composition("si", 4, compose(METHODS["strang"].flows, (0.5, 0.5)), "two half Strang steps")
    system = model41.system
    library = codegen.library(system, METHODS["si"], "orbits")
    assert codegen.library(system, SUZUKI4, "orbits") is library and codegen.library(system, other, "orbits") is library
    integrate(model41, METHODS["si"], energy_start, 1.0, dt=0.05, probe=Probe("none"))
    loaded = libraries()
    runs = {m.flows: integrate(model41, m, energy_start, 1.0, dt=0.05, probe=Probe("none")).state
            for m in (METHODS["si"], SUZUKI4, other)}  # fmt: skip
    assert libraries() == loaded  # nothing compiled for the other two
    si, suzuki, halves = runs.values()
    assert np.abs(si - halves).max() > 1e-9 and np.abs(si - suzuki).max() > 1e-9


def test_a_tableau_is_keyed_by_its_data_not_its_name(model41):
    renamed = dataclasses.replace(KUTTA3, b=(F(1, 4), F(1, 2), F(1, 4)))
    a, b = codegen.library(model41.system, KUTTA3, "orbits"), codegen.library(model41.system, renamed, "orbits")
    assert a.stem != b.stem and a.stem.startswith("eplab_kutta3_elastic_pendulum_degree_5_")


def test_the_header_and_its_mirrors_agree(model41):
    """Every struct of eplab/core/eplab.h that Python hands the drivers has the size and the
    offsets its numpy mirror (eplab.orbits) says, on one degree of freedom and on three."""
    spring = models.get("swinging-spring")
    for system in (model41.system, spring):
        library = codegen.library(system)
        assert library.layout()[: len(orbits.layout(system.degrees))].tolist() == orbits.layout(system.degrees)


# a fresh process: integrates with Strang and RK4 (quick to compile), then reports its state and
# the libraries it compiled (eplab.kernels logs each)
PROBE_RUN = textwrap.dedent("""
    import json, logging
    compiled, warned = [], []
    class Count(logging.Handler):
        def emit(self, record):
            compiled.extend([record.getMessage()] if record.getMessage().startswith("compiled ") else [])
            warned.extend([record.getMessage()] if record.levelno >= logging.WARNING else [])
    logging.getLogger("eplab").addHandler(Count())
    logging.getLogger("eplab").setLevel(logging.INFO)
    from eplab.integration import Probe, integrate
    from eplab.methods import METHODS
    from eplab.pendulum import Model, Resonance
    model = Model(Resonance.parse("4:1"), 0.05, 5)
    x0 = model.on_h2_surface(5.0, 0.0, 1.55, 0.0)
    si = integrate(model, METHODS["strang"], x0, 5.0, dt=0.05, probe=Probe("energy"))
    rk = integrate(model, METHODS["rk4"], x0, 5.0, dt=0.05, probe=Probe("energy"))
    print(json.dumps({"state": [*si.state, *rk.state], "compiled": len(compiled), "warned": warned}))
""")


def fresh_run(cache, script=PROBE_RUN, **env):
    env = {**os.environ, "EPLAB_CACHE_DIR": str(cache), **env}
    return subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip


def finish(process, code: int = 0) -> dict:
    out, err = process.communicate(timeout=600)
    assert process.returncode == code, err
    return json.loads(out.splitlines()[-1]) if code == 0 else {"stderr": err}


def test_two_cold_processes_at_once_then_a_warm_one(tmp_path):
    """Started together on an empty cache, both finish and agree to the bit; the cache holds one
    whole copy of each library, its record beside it, and no file half written; a third process
    compiles nothing."""
    first, second = fresh_run(tmp_path), fresh_run(tmp_path)
    a, b = finish(first), finish(second)
    # kernels, compositions, rk4: each compiled by one of them at least (by both, where they raced)
    assert a["state"] == b["state"] and a["compiled"] + b["compiled"] >= 3
    root = tmp_path / "kernels"
    libraries_ = sorted(p.name.split("_")[1] for p in root.glob("*.so"))
    assert libraries_ == ["compositions", "kernels", "rk4"], libraries_
    assert all(p.with_name(p.name + ".json").exists() for p in root.glob("*.so"))
    assert not list(root.glob(".*.tmp"))
    warm = finish(fresh_run(tmp_path))
    assert (warm["compiled"], warm["state"]) == (0, a["state"])


@pytest.mark.parametrize("damage", ["truncated", "corrupt", "another CPU"])
def test_a_damaged_library_is_rebuilt_and_never_loaded(tmp_path, damage):
    """A library cut short, one whose bytes changed, or one built for another CPU (recorded
    beside it): the next process says so in one line, compiles it again and runs as before."""
    cold = finish(fresh_run(tmp_path))
    library = next((tmp_path / "kernels").glob("eplab_rk4_*.so"))
    if damage == "truncated":
        library.write_bytes(library.read_bytes()[:4096])
    elif damage == "corrupt":
        data = bytearray(library.read_bytes())
        data[len(data) // 2] ^= 0xFF
        library.write_bytes(bytes(data))
    else:
        record = library.with_name(library.name + ".json")
        record.write_text(json.dumps({**json.loads(record.read_text()), "cpu": "a-cpu-of-another-kind"}))
    again = finish(fresh_run(tmp_path))
    assert again["state"] == cold["state"] and again["compiled"] == 1
    why = {"truncated": "truncated or corrupt", "corrupt": "truncated or corrupt", "another CPU": "a-cpu-of-another-kind"}
    assert len(again["warned"]) == 1 and library.name in again["warned"][0] and why[damage] in again["warned"][0]
    assert _verdict(library, kernels.compiler()) is None and not list((tmp_path / "kernels").glob(".*.tmp"))


def test_no_compiler_is_one_line_naming_how_to_get_one(tmp_path):
    """CC naming a program that does not exist: the command line says so in one line, exit 2."""
    process = subprocess.run([sys.executable, "-m", "eplab", "run", "energy-drift", "--t-end", "10", "--out",
                              str(tmp_path)], capture_output=True, text=True, timeout=300, check=False,
                             env={**os.environ, "EPLAB_CACHE_DIR": str(tmp_path), "CC": str(tmp_path / "no-such-cc")})  # fmt: skip
    assert process.returncode == 2, process.stderr
    lines = process.stderr.strip().splitlines()
    assert len(lines) == 1 and "no-such-cc" in lines[0] and "gcc or clang" in lines[0], process.stderr
    assert not list(tmp_path.glob("*.rrd"))


def test_a_full_disk_while_compiling_is_one_line_and_exit_code_2(tmp_path):
    """The kernel cache on a file system of 256 kB, nearly full: the command line says so in one
    line naming the cache, exits with 2, and leaves no temporary file and no recording."""
    cache = tmp_path / "cache"
    cache.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(cache)], capture_output=True,
                             check=False)  # fmt: skip
    if mounted.returncode != 0:
        pytest.skip("a small file system needs mount (root): " + mounted.stderr.decode().strip())
    try:
        (cache / "filler").write_bytes(b"\0" * (256 - 24) * 1024)  # room for the C text, not for a library
        process = subprocess.run([sys.executable, "-m", "eplab", "run", "energy-drift", "--t-end", "10", "--out",
                                  str(tmp_path / "out")], capture_output=True, text=True, timeout=300, check=False,
                                 env={**os.environ, "EPLAB_CACHE_DIR": str(cache)})  # fmt: skip
        assert process.returncode == 2, process.stderr
        lines = process.stderr.strip().splitlines()
        assert "no room left in the kernel cache" in lines[-1] and "Traceback" not in process.stderr, process.stderr
        assert not list((cache / "kernels").glob(".*.tmp")) and not list((cache / "kernels").glob("*.so"))
        assert not (tmp_path / "out").exists() or not list((tmp_path / "out").glob("*.rrd"))
    finally:
        subprocess.run(["umount", str(cache)], check=False)


@pytest.mark.slow
def test_zigs_c_compiler_from_pypi_builds_the_same_numbers(tmp_path):
    """eplab[cc]: with CC naming zig's compiler (no gcc needed), a first run compiles, says zig
    did, and gives the energy errors the paper's figure has to 1e-12 of gcc's."""
    pytest.importorskip("ziglang")
    gcc = finish(fresh_run(tmp_path / "gcc"))
    zig = finish(fresh_run(tmp_path / "zig", CC=f"{sys.executable} -m ziglang cc"))
    assert zig["compiled"] == 3 and np.allclose(zig["state"], gcc["state"], rtol=0, atol=1e-12)
    records = [json.loads(p.read_text()) for p in (tmp_path / "zig" / "kernels").glob("*.so.json")]
    assert records and all("clang" in r["compiler"] for r in records)


def test_a_first_run_says_what_it_compiles_and_with_what(caplog, model41):
    """compile_ahead names the methods a run compiles and the compiler before it starts, and
    each library as it is done."""
    fresh = dataclasses.replace(KUTTA3, name="kutta3-fresh", source=f"a fresh copy {os.getpid()} {id(caplog)}")
    with caplog.at_level(logging.INFO, logger="eplab.engine"):
        compile_ahead([Warm(model41.system, fresh)])
    said = [r.getMessage() for r in caplog.records]
    cc = kernels.compiler().name
    assert any(m.startswith("compiling kutta3-fresh for elastic-pendulum-degree-5 with " + cc) for m in said), said
    assert any(m.startswith("compiled eplab_kutta3_fresh_") and f"with {cc}" in m for m in said), said
