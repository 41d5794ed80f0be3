"""The command line as a user meets it: real subprocesses, real recordings, real signals."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import eplab, shown_parameters, start

from eplab import recipes

RERUN = str(Path(sys.executable).parent / "rerun")
SHORT = ["--t-end", "200", "--dt", "0.05"]


def listed(out: str) -> dict[str, tuple[str, str]]:
    """`eplab list` read back: recipe -> (study, title)."""
    return {name: (study, title) for name, study, title in (line.split(maxsplit=2) for line in out.splitlines())}


def test_list_names_every_shipped_recipe_with_its_study_and_title():
    p = eplab("list")
    assert p.returncode == 0 and p.stderr == ""
    expected = {}
    for name, path in recipes.available().items():
        r = recipes.load(str(path))
        expected[name] = (r.study.name, r.title)
    assert listed(p.stdout) == expected and "energy-drift" in expected and len(expected) >= 14


def test_show_gives_every_resolved_parameter_with_its_meaning():
    p = eplab("show", "error-vs-time")
    assert p.returncode == 0
    r = recipes.load("error-vs-time")
    assert shown_parameters(p.stdout) == {k: (",".join(map(str, v)) if isinstance(v, list) else str(v),
                                              r.study.parameters[k].help) for k, v in recipes.resolve(r).items()}  # fmt: skip
    assert shown_parameters(p.stdout)["degree"][0] == "5"  # degree 0 resolved to the resonance's order N


def test_console_script_runs():
    script = Path(sys.executable).parent / "eplab"
    p = subprocess.run([str(script), "list"], check=False, capture_output=True, text=True)
    assert p.returncode == 0 and listed(p.stdout) == listed(eplab("list").stdout)


def test_run_prints_json_and_writes_the_recording(tmp_path):
    r = eplab("run", "energy-drift", *SHORT, "--set", "bins=20", "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["recipe"] == "energy-drift" and summary["status"] == "complete"
    assert summary["parameters"]["dt"] == 0.05 and summary["parameters"]["bins"] == 20
    for name in ("si", "rk4", "rk78"):
        row = summary["methods"][name]
        assert row["steps"] > 0 and 0 <= row["cpu_s"] <= summary["wall_s"]  # its own thread's CPU time
        assert row["max_abs_energy_error"] >= abs(row["final_energy_error"])
    assert Path(summary["recording"]).is_file()
    again = json.loads(eplab("run", "energy-drift", *SHORT, "--set", "bins=20", "--out", str(tmp_path), "--json").stdout)
    assert again["recording"] != summary["recording"] and Path(summary["recording"]).is_file()


def test_run_prints_a_table_by_default(tmp_path):
    r = eplab("run", "error-vs-time", "--t-end", "100", "--methods", "si,rk78", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "max_abs_error" in r.stdout and "recording:" in r.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["run", "nope"], "unknown recipe"),
        (["run", "energy-drift", "--methods", "si,leapfrog"], "unknown method"),
        (["run", "energy-drift", "--set", "colour=red"], "unknown parameter"),
        (["run", "energy-drift", "--dt", "0"], "must be positive"),
        (["run", "energy-drift", "--t-end", "-5"], "must be positive"),
        (["run", "energy-drift", "--eps", "1.2"], "(0, 1)"),
        (["run", "energy-drift", "--set", "phi0=4.0"], "off the energy surface"),
        (["run", "energy-drift", "--set", "resonance=4:2"], "coprime"),
        (["run", "energy-drift", "--set", "resonance=four"], "coprime"),
        (["run", "energy-drift", "--set", "methods=dop853"], "short runs"),
        (["run", "energy-drift", "--dt", "0.03"], "whole number of steps"),
        (["run", "energy-drift", "--set", "h_max=1e-12"], "h_max = 1e-12 allows t_end / h_max = 1e+17 steps"),
        (["run", "energy-drift", "--set", "dt"], "key=value"),
        (["run", "energy-drift", "--out", "/proc/eplab"], "cannot write"),
        (["run", "energy-drift", "--frobnicate"], "No such option"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message, tmp_path):
    if "--out" not in args:
        args = [*args, "--out", str(tmp_path)]
    r = eplab(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("eplab: error:") and message in lines[0], r.stderr
    assert list(tmp_path.glob("*.rrd")) == []


def test_malformed_recipe_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('study = "energy-drift"\n[parameters\n')
    r = eplab("run", str(bad), "--out", str(tmp_path))
    assert r.returncode == 2 and "malformed TOML" in r.stderr


@pytest.mark.slow
def test_a_diverging_method_stops_and_the_others_go_on(tmp_path):
    # RK4 is unstable at w_z dt = 4; SI's exact rotations are not
    r = eplab("run", "energy-drift", "--t-end", "1000", "--dt", "1.0", "--methods", "rk4,si", "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    methods = json.loads(r.stdout)["methods"]
    assert methods["rk4"]["status"] == "nonfinite" and 0 < methods["rk4"]["failed_at"] < 1000
    assert methods["si"]["status"] == "complete"
    assert "rk4: state became non-finite at t =" in r.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_run_keeps_a_valid_partial_recording(sig, tmp_path):
    args = ["run", "energy-drift", "--t-end", "1e7", "--methods", "si", "--out", str(tmp_path), "--json"]
    p = start(*args)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # wait until it integrates
        line = p.stderr.readline()
        if line.startswith("si:"):
            break
    time.sleep(0.5)
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 128 + sig, err
    assert "interrupted" in err and "Traceback" not in err
    summary = json.loads(out)
    assert summary["status"] == "partial" and summary["methods"]["si"]["status"] == "interrupted"
    assert 0 < summary["methods"]["si"]["t_reached"] < 1e7
    path = Path(summary["recording"])
    verify = subprocess.run([RERUN, "rrd", "verify", str(path)], check=False, capture_output=True, env={**os.environ, "CI": "true"})
    assert verify.returncode == 0
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind


@pytest.mark.slow
def test_json_is_strict_json(tmp_path):
    r = eplab("run", "energy-drift", *SHORT, "--out", str(tmp_path), "--json")

    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")

    summary = json.loads(r.stdout, parse_constant=refuse)
    assert summary["parameters"]["h_max"] == "inf"


@pytest.mark.slow
def test_the_wheel_ships_the_recipes_and_the_driver_source(tmp_path):
    root = Path(__file__).parent.parent
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp_path),
                    str(root)], check=True, capture_output=True)  # fmt: skip
    import zipfile

    names = zipfile.ZipFile(next(tmp_path.glob("*.whl"))).namelist()
    assert {"eplab/recipes/energy-drift.toml", "eplab/recipes/error-vs-time.toml", "eplab/orbits.py"} <= set(names)


def test_every_shipped_recipe_resolves():
    from eplab import models, recipes

    names = recipes.available()
    assert {"energy-drift", "error-vs-time", "section-4-1", "section-6-1", "section-4-3", "section-3-1",
            "deps-fit"} <= set(names)  # fmt: skip
    from eplab.pendulum import Resonance

    systems = 0
    for name in names:
        params = recipes.resolve(recipes.load(name))
        if "resonance" not in params and "resonances" not in params:  # a system of eplab.models: no degree
            assert params["model"] in models.MODELS and "degree" not in params and "eps" not in params
            systems += 1
            continue
        for r in params.get("resonances", [params.get("resonance")]):
            # each truncated at its resonant degree (deps-fit: degree 0 means each one's own)
            assert params["degree"] in (0, Resonance.parse(r).order)
    assert systems == 8  # Henon-Heiles: section, chaos map, work-precision, energy drift; the swinging spring: the
    # first three and precession
