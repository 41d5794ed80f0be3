"""The command line as the tests call it, and what a process has compiled.

`eplab(...)` runs the command line's own entry point, `eplab.cli.main`, in this process: its exit
code, stdout and stderr as a process would give them, without the second or two a fresh Python
spends importing numpy and loading the kernels. `eplab_process(...)` and `start(...)` run
`python -m eplab` in a real subprocess, for what only a process shows: signals, concurrent
writers, the console script, a clean exit.
"""

import contextlib
import io
import subprocess
import sys
from unittest import mock

from eplab import cli

EPLAB = [sys.executable, "-m", "eplab"]


def eplab(*args: str) -> subprocess.CompletedProcess:
    """Run `eplab ARGS` through eplab.cli.main in this process, to its exit."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), mock.patch.object(sys, "argv",
                                                                                           ["eplab", *args]):  # fmt: skip
        try:
            cli.main()
            code = 0
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    return subprocess.CompletedProcess(["eplab", *args], code, out.getvalue(), err.getvalue())


def eplab_process(*args, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """Run `python -m eplab ARGS` to its end; stdout and stderr as text."""
    return subprocess.run([*EPLAB, *args], check=False, capture_output=True, text=True, timeout=timeout, **kw)


def start(*args, **kw) -> subprocess.Popen:
    """Start eplab in a subprocess and return at once; stdout and stderr piped as text."""
    return subprocess.Popen([*EPLAB, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def shown_parameters(out: str) -> dict[str, tuple[str, str]]:
    """`eplab show` read back: parameter -> (value, meaning); its first line names the recipe."""
    rows = (line.split(" = ", 1) for line in out.splitlines()[1:])
    return {name.strip(): tuple(part.strip() for part in rest.split(" # ", 1)) for name, rest in rows}


def recorded_figure(path: str, entity: str):
    """The PNG a recording shows at `entity` (its study's figure), decoded: (height, width, 3) floats in [0, 1]."""
    from matplotlib.image import imread
    from rerun.chunk import RrdReader

    store = RrdReader(path).store().stream().collect()
    blob = store.reader(index=None, contents=entity).to_arrow_table()[f"{entity}:EncodedImage:blob"][0].as_py()[0]
    assert bytes(blob[:8]) == b"\x89PNG\r\n\x1a\n"
    return imread(io.BytesIO(bytes(blob)), format="png")[..., :3]


def pixels_of(image, rgb: tuple[int, int, int]) -> int:
    """How many pixels of the image have the colour rgb (to within the PNG's 8 bits)."""
    return int((abs(image * 255 - rgb) <= 1.5).all(axis=-1).sum())


def libraries() -> set:
    """The compiled libraries this process has loaded, by (unit, use): a run that compiles
    nothing new leaves them as they were."""
    from eplab import kernels

    return set(kernels._LOADED)
