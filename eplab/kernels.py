"""The kernel cache: where generated modules are written once, and imported from after.

eplab.codegen writes each system's module and each method's from their expressions and data.
A module's file name is a digest of all its text follows from, so a warm start finds it
without running sympy; numba compiles each entry point at its first call and caches the
machine code beside the module (or under NUMBA_CACHE_DIR), keyed there by the CPU.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import os
import sys
import threading
from functools import cache
from pathlib import Path


def cache_dir() -> Path:
    root = os.environ.get("EPLAB_CACHE_DIR") or Path.home() / ".cache" / "eplab"
    return Path(root) / "kernels"


@cache
def code_digest(generators: tuple[str, ...]) -> str:
    """What every generated text follows from, besides its own inputs: the generating files of
    eplab (paths within the package) and the versions of sympy, numba and llvmlite."""
    here = Path(__file__).parent
    parts = [(here / name).read_text() for name in generators]
    parts += [importlib.metadata.version(p) for p in ("sympy", "numba", "llvmlite")]
    return digest(*parts)


def digest(*parts: str) -> str:
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


def load(name: str, source):
    """Import the module `name` from the cache, writing it first from source() if absent.

    The text is written to a private file (of this process and thread) and linked into place,
    never replacing one that is there: concurrent first runs each write their own and one wins,
    whole.
    """
    path = cache_dir() / f"{name}.py"
    if not path.exists():
        text = source()
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{name}.{os.getpid()}.{threading.get_ident()}.tmp")  # a writer of its own
        tmp.write_text(text)
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass
        finally:
            tmp.unlink()
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def is_compiled(module) -> bool:
    """Whether numba's cache holds machine code of an entry point of this module."""
    entry = next(v for k, v in vars(module).items() if k.startswith("run_"))
    locator = getattr(getattr(entry, "_cache", None), "_cache_path", None)
    return locator is not None and any(Path(locator).glob(f"{module.__name__}.run_*.nbi"))
