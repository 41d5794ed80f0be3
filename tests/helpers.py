"""The command line as the tests call it: `python -m eplab` in a real subprocess; and what numba
has compiled in a process."""

import subprocess
import sys

import numba

EPLAB = [sys.executable, "-m", "eplab"]


def eplab(*args, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """Run eplab to its end; stdout and stderr as text."""
    return subprocess.run([*EPLAB, *args], check=False, capture_output=True, text=True, timeout=timeout, **kw)


def start(*args, **kw) -> subprocess.Popen:
    """Start eplab and return at once; stdout and stderr piped as text."""
    return subprocess.Popen([*EPLAB, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def signatures(*modules) -> dict:
    """Each numba dispatcher's compiled signatures in these modules, by (module, name): a run that
    compiles nothing leaves them as they were."""
    return {(m.__name__, name): set(f.overloads) for m in modules for name, f in vars(m).items()
            if isinstance(f, numba.core.registry.CPUDispatcher)}  # fmt: skip
