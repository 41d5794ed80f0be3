"""Nothing lost: concurrent runs, full disks, killed writers, and files that are not what they say."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rerun as rr
from helpers import eplab, start
from hypothesis import event, given, settings
from hypothesis import strategies as st

from eplab import cli, outputs, recipes, review

QUICK = ["--t-end", "10", "--dt", "0.05", "--methods", "si"]


def one_error_line(stderr: str, needle: str) -> None:
    """The run said what went wrong in one line of its own, and nothing like a traceback."""
    assert "Traceback" not in stderr, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("eplab: error:")]
    assert len(errors) == 1 and needle in errors[0], stderr


def integrating(p: subprocess.Popen) -> None:
    """Wait until the run reports progress: past its checks, computing."""
    while not p.stderr.readline().startswith("si:"):
        assert p.poll() is None, p.stderr.read()


@pytest.mark.slow
def test_concurrent_runs_into_one_folder_each_get_their_own_recording(tmp_path):
    runs = [start("run", "energy-drift", *QUICK, "--out", str(tmp_path), "--json") for _ in range(4)]
    results = [p.communicate(timeout=300) for p in runs]
    assert [p.returncode for p in runs] == [0] * 4, [err for _, err in results]
    paths = {json.loads(out)["recording"] for out, _ in results}
    assert len(paths) == 4
    assert {str(p) for p in tmp_path.iterdir()} == paths  # and no temporary left
    for p in paths:
        assert review.read(p).summary["recipe"] == "energy-drift"


@pytest.fixture
def small_disk(tmp_path):
    """A real 64 kB file system (tmpfs), where the test may mount one (as root)."""
    where = tmp_path / "small"
    where.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(where)], check=False, capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small file system here: {mounted.stderr.decode().strip()}")
    yield where
    subprocess.run(["umount", str(where)], check=True)


def test_a_full_disk_keeps_the_numbers_and_leaves_no_file(small_disk):
    r = eplab("run", "energy-drift", "--t-end", "2000", "--out", str(small_disk), "--json")
    assert r.returncode == cli.WRITE_FAILED
    one_error_line(r.stderr, "No space left on device")
    summary = json.loads(r.stdout)
    assert summary["recording"] is None and summary["methods"]["si"]["steps"] == 200_000
    assert list(small_disk.iterdir()) == []


def test_a_folder_made_read_only_during_the_run(small_disk):
    p = start("run", "energy-drift", "--t-end", "5e5", "--methods", "si", "--dt", "0.05", "--out", str(small_disk))
    integrating(p)  # the folder was writable at the start
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    out, err = p.communicate(timeout=300)
    assert p.returncode == cli.WRITE_FAILED
    one_error_line(err, "Read-only file system")
    assert "max_abs_energy_error" in out  # the table
    assert list(small_disk.iterdir()) == []


def test_a_folder_removed_during_the_run(tmp_path):
    out_dir = tmp_path / "gone"
    p = start("run", "energy-drift", "--t-end", "5e5", "--methods", "si", "--dt", "0.05", "--out", str(out_dir), "--json")
    integrating(p)
    shutil.rmtree(out_dir)
    out, err = p.communicate(timeout=300)
    assert p.returncode == cli.WRITE_FAILED
    one_error_line(err, "No such file or directory")
    assert json.loads(out)["methods"]["si"]["steps"] == 10_000_000


def test_a_write_failure_inside_rerun_is_one_line(tmp_path, monkeypatch, capsys):
    """Injected where no small file system can be mounted: rerun's writer stops as on a full disk."""

    def stopped(self, *args, **kw):
        raise RuntimeError("File-writer thread shut down prematurely")

    monkeypatch.setattr(rr.RecordingStream, "flush", stopped)
    r = eplab("run", "energy-drift", *QUICK, "--out", str(tmp_path))
    code, out, err = r.returncode, r.stdout, r.stderr
    assert code == cli.WRITE_FAILED
    one_error_line(err, "cannot write the recording")
    assert "max_abs_energy_error" in out
    assert list(tmp_path.iterdir()) == []


HOLD = """
import sys, time
from pathlib import Path
from eplab.outputs import Output
out = Output(Path(sys.argv[1])).__enter__()
out.tmp.write_bytes(b"half a recording")
print(out.tmp, flush=True)
time.sleep(300)
"""


def test_a_killed_writers_temporary_is_removed_by_the_next_run(tmp_path):
    writer = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path / "x.rrd")], stdout=subprocess.PIPE, text=True)
    part = Path(writer.stdout.readline().strip())
    old = time.time() - 2 * outputs.STALE_S
    os.utime(part, (old, old))
    assert outputs.remove_stale(tmp_path) == [] and part.exists()  # its writer lives: locked
    writer.send_signal(signal.SIGKILL)
    writer.wait()
    assert part.exists() and part.name.startswith(".x.rrd.") and part.name.endswith(outputs.PART)
    r = eplab("run", "energy-drift", *QUICK, "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    assert f"removed {part}, the unfinished output of a killed run" in r.stderr
    assert [p.name for p in tmp_path.iterdir()] == [Path(json.loads(r.stdout)["recording"]).name]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("recording")
    r = eplab("run", "energy-drift", *QUICK, "--out", str(folder), "--json")
    assert r.returncode == 0, r.stderr
    return Path(json.loads(r.stdout)["recording"])


@pytest.fixture(scope="module")
def impostors(recording, tmp_path_factory):
    """Files that claim to be recordings: the bad one, and what eplab must say about it."""
    folder = tmp_path_factory.mktemp("impostors")
    text, noise, half, other = (folder / name for name in ("text.rrd", "noise.rrd", "half.rrd", "other.rrd"))
    text.write_text("not a recording\n")
    noise.write_bytes(os.urandom(4096))
    half.write_bytes(recording.read_bytes()[: recording.stat().st_size // 2])  # as a writer killed mid-write
    rec = rr.RecordingStream("someone-else", recording_id="other")
    rec.save(str(other))
    rec.log("/x", rr.Scalars(1.0))
    rec.flush()
    rec.disconnect()
    return {"text": (text, "not an .rrd recording"), "noise": (noise, "not an .rrd recording"),
            "truncated": (half, "a truncated recording"), "another program's": (other, "not an eplab recording"),
            "a directory": (folder, "a directory, not a recording"),
            "missing": (folder / "none.rrd", "no such recording")}  # fmt: skip


# every command with one impostor, every impostor with one command: they share one check
READERS = [(c, "truncated") for c in ("view", "snapshot", "compare", "replay")] + [
    ("snapshot", k) for k in ("text", "noise", "another program's", "a directory", "missing")]  # fmt: skip


@pytest.mark.parametrize("command, kind", READERS)
def test_every_reader_checks_its_recording_first(command, kind, impostors, recording, tmp_path):
    bad, message = impostors[kind]
    args = {"view": [str(bad)], "snapshot": [str(bad), "-o", str(tmp_path / "x.png")],
            "compare": [str(recording), str(bad), "-o", str(tmp_path / "c.rrd")], "replay": [str(bad)]}[command]  # fmt: skip
    r = eplab(command, *args)
    assert r.returncode == 2
    one_error_line(r.stderr, message)
    if kind == "truncated":
        assert f"rerun rrd optimize {bad}" in r.stderr
    assert list(tmp_path.iterdir()) == []


RECIPE_FILES = {
    "missing": (None, "No such file or directory"),
    "a directory": ("dir", "a directory, not a recipe file"),
    "not UTF-8": (b"\xff\xfe\x00study = 1", "not UTF-8 text"),
    "not TOML": ("study = energy-drift", "malformed TOML"),
    "an unknown key": ('study = "energy-drift"\nparams = {}', "unknown key 'params'"),
    "parameters not a table": ('study = "energy-drift"\nparameters = 3', "[parameters] must be a table"),
    "an unknown study": ('study = "chaos"', "'study' must be one of"),
    "an unknown parameter": ('study = "energy-drift"\n[parameters]\ncolour = 1', "unknown parameter 'colour'"),
    "a value of the wrong type": (("shipped", r"(?m)^dt = .*$", 'dt = "fast"'), "dt must be float"),
    # sizes: a 5 MB value is quoted in a line, a deep nesting refused before it recurses
    "a huge bad value": ('study = "energy-drift"\n[parameters]\nresonance = "' + "9" * 5_000_000 + '"',
                         "more than a recipe's 1048576"),
    "a huge bad value that fits": (("shipped", r"(?m)^model = .*$", 'model = "' + "x" * 500_000 + '"'),
                                   "must be one of"),
    "a value nested too deeply": ('study = "energy-drift"\n[parameters]\nmethods = ' + "[" * 100_000 + "]" * 100_000,
                                  "nested too deeply"),
    "a value nested deeper than a parameter": ('study = "energy-drift"\n[parameters]\nmethods = [[[["si"]]]]',
                                               "nested more than 3 deep"),
}


@pytest.mark.parametrize("kind", RECIPE_FILES)
def test_a_bad_recipe_file_is_one_line(kind, tmp_path):
    content, message = RECIPE_FILES[kind]
    path = tmp_path / "recipe.toml"
    if content == "dir":
        path.mkdir()
    elif isinstance(content, tuple):  # energy-drift's recipe with one bad value
        _, line, bad = content
        path.write_text(re.sub(line, lambda _: bad, recipes.available()["energy-drift"].read_text()))
    elif isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    r = eplab("run", str(path), "--out", str(tmp_path / "out"))
    code, _, err = r.returncode, r.stdout, r.stderr
    assert code == 2
    one_error_line(err, message)
    assert len(err) < 400  # the bad value quoted on one short line


# ---------------------------------------------------------------- the command line, at random


# every other key: dt and t_end are drawn below, where they are kept short
KEYS = ["eps", "methods", "resonance", "degree", "model", "bins", "phi0", "E0", "orbits", "rtol", "atol", "h0",
        "w_z", "w_phi", "tail", "colour", ""]  # fmt: skip
NUMBERS = st.sampled_from(["nan", "inf", "-inf", "-1", "0", "1e308", "1e-320", "1e400", "99999999999999999999999", "3"])
VALUES = st.one_of(
    NUMBERS,
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.text(max_size=12),
    st.lists(NUMBERS, max_size=3).map(lambda v: "[" + ", ".join(v) + "]"),
    st.sampled_from(["", "[]", "true", '"4:1"', "4:1", "si,rk4", "[1, [2]]", "{a = 1}", "résonance", "Φ"]),
)


@st.composite
def command_lines(draw):
    recipe = draw(st.sampled_from(["energy-drift", "error-vs-time", "section-4-1"]))
    # a short run always: t_end at most 5 with steps of at least 1e-3 (no case can hang)
    argv = ["run", recipe, "--t-end", draw(st.sampled_from(["1", "2.5", "5"]))]
    dt = st.one_of(st.sampled_from(["0.05", "0.001", "0.25", "0.3"]), NUMBERS.filter(lambda v: not 1e-3 <= float(v) < 1e300))
    if draw(st.booleans()):
        argv += ["--dt", draw(dt)]
    if draw(st.booleans()):
        argv += ["--methods", draw(st.sampled_from(["si", "rk4,rk78", "strang,si", "nope", "", "si,,rk4", "dop853"]))]
    if draw(st.booleans()):  # the adaptive methods' largest step, as short as dt (below 2^-53 t_end: refused)
        argv += ["--set", f"h_max={draw(dt)}"]
    for _ in range(draw(st.sampled_from([0, 0, 0, 1, 1, 2, 3]))):  # half the cases with no --set: more of them run
        argv += ["--set", f"{draw(st.sampled_from(KEYS))}={draw(VALUES)}"]
    return argv + (["--json"] if draw(st.booleans()) else [])


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(argv=command_lines())
def test_any_command_line_ends_in_a_verified_recording_or_one_line(argv, tmp_path_factory):
    """Exit 0 and a recording that reads back, or exit 2 and one line: never a traceback."""
    out_dir = tmp_path_factory.mktemp("random")
    r = eplab(*argv, "--out", str(out_dir))
    code, _, err = r.returncode, r.stdout, r.stderr
    assert code in (0, 2), (argv, code, err)
    event(f"exit {code}")
    if code == 2:
        one_error_line(err, "")
        assert list(out_dir.iterdir()) == []
        return
    assert "Traceback" not in err
    (path,) = out_dir.iterdir()
    assert review.read(path).summary["recipe"] == argv[1]


@pytest.fixture(scope="module")
def a_short_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("recorded")
    p = eplab("run", "energy-drift", "--t-end", "1000", "--dt", "0.05", "--out", str(out), "--json")
    assert p.returncode == 0, p.stderr
    return Path(json.loads(p.stdout)["recording"])


def descendants(pid: int) -> set[int]:
    """The process's children, theirs, and so on, as the kernel lists them now."""
    found, todo = set(), [pid]
    while todo:
        parent = todo.pop()
        path = Path(f"/proc/{parent}/task/{parent}/children")
        kids = {int(k) for k in path.read_text().split()} if path.exists() else set()
        todo += list(kids - found)
        found |= kids
    return found


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] not in "ZX"  # a zombie is gone
    except (FileNotFoundError, IndexError):
        return False


COMMANDS = {  # each command, with what it writes into the output folder `out`
    "run": lambda rec, out: ["run", "energy-drift", "--dt", "0.05", "--out", str(out)],
    "sweep": lambda rec, out: ["sweep", "energy-drift", "--grid", "dt=0.1,0.05", "--set", "t_end=2000.0", "--out", str(out)],
    "deps-fit": lambda rec, out: ["run", "deps-fit", "--set", "resonances=4:1", "--set", "eps=[0.04, 0.05, 0.06]",
                                  "--set", "fit_points=3", "--set", f"cache={out / 'cache'}", "--out", str(out)],
    "figure": lambda rec, out: ["figure", str(rec), "-o", str(out / "f.pdf")],
    "report": lambda rec, out: ["report", str(rec), "-o", str(out / "bundle"), "--snapshot-size", "320x180"],
    "snapshot": lambda rec, out: ["snapshot", str(rec), "-o", str(out / "s.png"), "--size", "320x180"],
    "compare": lambda rec, out: ["compare", str(rec), str(rec), "-o", str(out / "c.rrd")],
    "replay": lambda rec, out: ["replay", str(rec)],
}


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.3, 1.5, 4.0], ids=["importing", "starting", "working"])
@pytest.mark.parametrize("command", list(COMMANDS))
def test_sigterm_keeps_what_was_computed_and_leaves_nothing_behind(command, delay, a_short_run, tmp_path):
    # SIGTERM (a batch system's, or timeout's) at three moments: while Python imports, while the
    # command sets up (a cluster, the viewer), while it works. The command ends with one line and
    # 143, or finishes first with 0; either way no temporary file or folder is left in its
    # folder, and no process it started outlives it.
    if command == "snapshot" and shutil.which("xvfb-run") is None:
        pytest.skip(f"needs xvfb-run and Mesa ({review.SNAPSHOT_PACKAGES}); CI installs them")
    out = tmp_path / "out"
    out.mkdir()
    p = start(*COMMANDS[command](a_short_run, out))
    seen: set[int] = set()
    deadline = time.monotonic() + delay
    while time.monotonic() < deadline and p.poll() is None:
        seen |= descendants(p.pid)
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    # -15: the signal's default action, before Python ran eplab's first line or after the command
    # had finished and the interpreter was shutting down: nothing half-done either way
    assert p.returncode in (0, 143, -signal.SIGTERM) and "Traceback" not in err, err
    if p.returncode == 143:
        assert err.strip().splitlines()[-1].startswith("eplab: interrupted by SIGTERM"), err
    left = [f.name for f in out.rglob("*") if f.name.startswith(".") and ".cache" not in f.parts[:-1]
            and f.name != ".cache"]  # the sweep's cache of finished points is kept on purpose
    assert left == [], left
    time.sleep(0.5)  # what it killed, the kernel reaps
    assert [pid for pid in seen if alive(pid)] == []
    for f in out.glob("*.rrd"):  # what was written is whole: a complete or a partial run, or a comparison
        if command == "compare":
            assert review.check_recording(f).recordings()
        else:
            assert review.read(f).summary["status"] in ("complete", "partial")


SWALLOWING_CALLBACK = """
import os, signal, weakref
import eplab.__main__ as entry
received = []
entry.handle_signals(received)
class Held:
    pass
def callback(ref):  # a weakref callback, as importlib's module locks have: CPython swallows what it raises
    os.kill(os.getpid(), signal.SIGTERM)
    for _ in range(100000):
        pass
held = Held()
ref = weakref.ref(held, callback)
try:
    del held
    for _ in range(10**8):
        pass
    print("not interrupted")
except entry.Interrupted:
    print("interrupted", received[0])
"""


def test_a_signal_inside_a_callback_that_swallows_it_still_interrupts():
    """CI met it once in 24 SIGTERMs: the signal landed in importlib's module-lock callback,
    whose exception CPython prints as "Exception ignored" with a traceback, and goes on."""
    p = subprocess.run([sys.executable, "-c", SWALLOWING_CALLBACK], check=False, capture_output=True, text=True,
                       timeout=60)
    assert p.stdout.strip() == f"interrupted {int(signal.SIGTERM)}" and p.stderr == "", (p.stdout, p.stderr)
