"""The command line as the tests call it: `python -m eplab` in a real subprocess."""

import subprocess
import sys

EPLAB = [sys.executable, "-m", "eplab"]


def eplab(*args, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """Run eplab to its end; stdout and stderr as text."""
    return subprocess.run([*EPLAB, *args], check=False, capture_output=True, text=True, timeout=timeout, **kw)


def start(*args, **kw) -> subprocess.Popen:
    """Start eplab and return at once; stdout and stderr piped as text."""
    return subprocess.Popen([*EPLAB, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
