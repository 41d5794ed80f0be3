"""The kernel cache: translation units compiled once by the system's C compiler, loaded after.

Two stages of key:

- a unit's stem (`eplab_si_<system>_<digest>`) is a digest of what its text follows from
  (eplab.codegen: the system's expressions, the method's data, the generating code). It names
  the C text (`<stem>.c`) and what a run needs beside the library (`<stem>.json`: the entry
  points, the coefficients' count, the splitting's parts), so a warm run reads them without
  writing anything again;
- the library (`<stem>-<digest>.so`) is named by a digest of the C text, the compiler's
  identity and version, the flags and the CPU that -march=native resolves to. Beside it,
  `.so.json` records the library's own SHA-256 and that CPU: a library that is truncated or
  corrupt, or built for another CPU, is rebuilt (and said so) and never loaded.

Every file is written privately and linked into place, never replacing a whole one: two
processes that compile the same unit at once both finish, and the cache holds one copy. The
library is loaded with cffi in ABI mode; its calls release the GIL.
"""

from __future__ import annotations

import errno
import hashlib
import importlib.metadata
import json
import logging
import os
import shlex
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from eplab.errors import EplabError

CORE = Path(__file__).parent / "core"  # eplab.h and drivers.c
# FMAs contracted across statements (gcc's ISO mode would leave them
# off, clang's `on` stops at a statement); no errno, so that sqrt loops vectorise; no -ffast-math
FLAGS = ("-std=c99", "-O3", "-march=native", "-ffp-contract=fast", "-fno-math-errno", "-fPIC", "-shared")
log = logging.getLogger("eplab.engine")


def cache_dir() -> Path:
    root = os.environ.get("EPLAB_CACHE_DIR") or Path.home() / ".cache" / "eplab"
    return Path(root) / "kernels"


@cache
def code_digest(generators: tuple[str, ...]) -> str:
    """What every unit's text follows from, besides its own inputs: the generating files of
    eplab (paths within the package) and sympy's version."""
    here = Path(__file__).parent
    parts = [(here / name).read_text() for name in generators]
    return digest(*parts, importlib.metadata.version("sympy"))


def digest(*parts: str) -> str:
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


# ---------------------------------------------------------------- the compiler


@dataclass(frozen=True)
class Compiler:
    """The C compiler: its command, what it says it is, and the CPU -march=native means to it."""

    command: tuple[str, ...]
    version: str
    cpu: str

    @property
    def name(self) -> str:
        """As a log line says it: the program and its version (cc 12.2.0, zig cc 0.15.1)."""
        if "ziglang" in self.command:
            return f"zig cc {importlib.metadata.version('ziglang')}"
        return f"{Path(self.command[0]).name} {self.version.split()[-1]}"


def _candidates() -> list[tuple[str, ...]]:
    """$CC if set (a command line), else cc, gcc or clang on the PATH, else zig's from PyPI."""
    if os.environ.get("CC"):
        return [tuple(shlex.split(os.environ["CC"]))]
    found = [(path,) for name in ("cc", "gcc", "clang") if (path := shutil.which(name))]
    try:
        import ziglang  # noqa: F401 -- eplab[cc]: a C compiler from PyPI

        found.append((sys.executable, "-m", "ziglang", "cc"))
    except ImportError:
        pass
    return found


@cache
def compiler() -> Compiler:
    """The first working compiler of _candidates; EplabError, in one line, if there is none."""
    wanted = os.environ.get("CC")
    for command in _candidates():
        try:
            said = subprocess.run([*command, "--version"], capture_output=True, text=True, timeout=120, check=False)
        except (OSError, subprocess.TimeoutExpired):
            continue
        if said.returncode == 0:
            return Compiler(command, said.stdout.splitlines()[0].strip() if said.stdout else "unknown", _cpu(command))
    if wanted:
        raise EplabError(f"CC = {wanted!r} is not a working C compiler: set CC to one, or unset it to use cc, gcc or clang")
    raise EplabError("no C compiler found, and eplab compiles its kernels with one: install gcc or clang "
                     "(apt-get install gcc), or pip install 'eplab[cc]' for zig's, or set CC")  # fmt: skip


def _cpu(command: tuple[str, ...]) -> str:
    """What -march=native resolves to: gcc says it with -Q --help=target, clang with -###."""
    said = subprocess.run([*command, "-march=native", "-Q", "--help=target"], capture_output=True, text=True, timeout=120, check=False)
    for line in said.stdout.splitlines():
        words = line.split()
        if len(words) >= 2 and words[0] == "-march=":
            return words[1]
    said = subprocess.run([*command, "-march=native", "-###", "-x", "c", "-c", os.devnull, "-o", os.devnull],
                          capture_output=True, text=True, timeout=120, check=False)  # fmt: skip
    words = shlex.split(said.stderr.replace("\n", " "), posix=True) if said.stderr else []
    if "-target-cpu" in words:
        return words[words.index("-target-cpu") + 1]
    return "unknown"


# ---------------------------------------------------------------- writing and compiling


def _write_once(path: Path, data: bytes) -> None:
    """data at path, written privately and linked into place; a whole file already there stays."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        tmp.write_bytes(data)
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass
    except OSError as e:
        raise _disk_error(e, path) from None
    finally:
        tmp.unlink(missing_ok=True)


def _disk_error(e: OSError, path: Path) -> EplabError:
    if e.errno in (errno.ENOSPC, errno.EDQUOT):
        return EplabError(f"no room left in the kernel cache {path.parent} to write {path.name}: free some space, "
                          "or set EPLAB_CACHE_DIR to a disk with room")  # fmt: skip
    return EplabError(f"the kernel cache {path.parent} cannot be written ({e.strerror}): set EPLAB_CACHE_DIR to a folder "
                      "you can write")  # fmt: skip


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _verdict(path: Path, cc: Compiler) -> str | None:
    """Why the library at path must not be loaded, or None if it is whole and for this CPU."""
    record = path.with_name(path.name + ".json")
    try:
        said = json.loads(record.read_text())
    except (OSError, ValueError):
        return "it has no record of its digest"
    if said.get("cpu") != cc.cpu:
        return f"it was built for the CPU {said.get('cpu')}, not this one ({cc.cpu})"
    if said.get("sha256") != _sha256(path):
        return "its digest differs from the one recorded: it is truncated or corrupt"
    return None


def _compile(source: Path, target: Path, cc: Compiler, use: str | None) -> None:
    """The library at target from the C at source: compiled privately with its record, then
    both moved into place, unless another process has put a whole one there meanwhile (a
    damaged one, which no process loads, is replaced)."""
    tmp = target.with_name(f".{target.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    record = target.with_name(target.name + ".json")
    tmp_record = record.with_name(f".{record.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    command = [*cc.command, *flags(use), f"-I{CORE}", str(source), "-o", str(tmp), "-lm"]
    try:
        done = subprocess.run(command, capture_output=True, text=True, check=False)
    except OSError as e:
        raise EplabError(f"the C compiler {cc.command[0]} cannot be run: {e.strerror}") from None
    try:
        if done.returncode != 0:
            if "No space left" in done.stderr or "Disk quota" in done.stderr:
                raise _disk_error(OSError(errno.ENOSPC, "no space"), target)
            first = next((line for line in done.stderr.splitlines() if "error" in line), done.stderr.strip()[:300])
            raise EplabError(f"{cc.name} failed on {source.name}: {first}")
        said = {"sha256": _sha256(tmp), "cpu": cc.cpu, "compiler": cc.version, "flags": flags(use)}
        tmp_record.write_text(json.dumps(said))
        if not (target.exists() and _verdict(target, cc) is None):
            os.replace(tmp_record, record)
            os.replace(tmp, target)
    except OSError as e:
        raise _disk_error(e, target) from None
    finally:
        tmp.unlink(missing_ok=True)
        tmp_record.unlink(missing_ok=True)


# ---------------------------------------------------------------- loading


class Library:
    """One compiled unit: its entry points as methods (eplab_<name> in the C), what a run
    needs beside them (`data`) and its C text (`source_path`)."""

    def __init__(self, stem: str, use: str | None, path: Path, source_path: Path, data: dict):
        import cffi

        self.stem, self.use, self.path, self.source_path, self.data = stem, use, path, source_path, data
        self.entries = tuple(e for e, u in data["entries"].items() if u is None or u == use)
        self.parts = {name: int(code) for name, code in data["parts"].items()}
        self.ffi = cffi.FFI()
        self.ffi.cdef("\n".join(PROTOTYPES[e] for e in ("coefficients", "layout", *self.entries)))
        self._lib = self.ffi.dlopen(str(path))

    def has(self, entry: str) -> bool:
        return entry in self.entries

    def call(self, entry: str, *arguments) -> None:
        """eplab_<entry>(...): arrays and the mirrors of the header's structs (eplab.orbits) go
        as pointers, numbers as they are."""
        held = [a.struct() if hasattr(a, "struct") else a for a in arguments]  # alive until the call returns
        getattr(self._lib, f"eplab_{entry}")(*(self._pointer(a) for a in held))

    def bind(self, entry: str, *arguments):
        """eplab_<entry> with every argument after its first two (lo, hi: the orbits) fixed, as
        call() passes them: a function of (lo, hi), for blocks of orbits on threads."""
        held = [a.struct() if hasattr(a, "struct") else a for a in arguments]
        pointers = [self._pointer(a) for a in held]
        function = getattr(self._lib, f"eplab_{entry}")

        def orbits(lo: int, hi: int, _held=held) -> None:  # _held: the records, alive as long as this
            function(lo, hi, *pointers)

        return orbits

    def _pointer(self, a):
        if isinstance(a, np.ndarray):
            if not a.flags.c_contiguous:
                raise ValueError("the compiled kernels take C-contiguous arrays")
            return self.ffi.cast("void *", a.ctypes.data)
        return a

    def coefficients(self, values) -> np.ndarray:
        """c: the parameters' values, then the constants derived from them."""
        p = np.ascontiguousarray(values, dtype=float)
        c = np.zeros(max(self.data["coefficients"], 1))
        self.call("coefficients", p if p.size else np.zeros(1), c)
        return c

    def layout(self) -> np.ndarray:
        """The C structs' sizes and offsets (eplab.orbits.LAYOUT's order), to check the mirrors."""
        out = np.zeros(32, dtype=np.int64)
        self.call("layout", out)
        return out


# the C prototypes of every entry point, for cffi (structs as void pointers: eplab.orbits mirrors them)
_RUN, _TANGENTS = "const void *run, void *buf", "const void *run, void *buf, void *tangents"
PROTOTYPES = {
    "coefficients": "void eplab_coefficients(const double *p, double *c);",
    "layout": "void eplab_layout(int64_t *out);",
    "energies": "void eplab_energies(const double *X, int64_t n, const double *c, double *out);",
    "fields": "void eplab_fields(const double *X, int64_t n, const double *c, double *out);",
    "watched_rows": f"void eplab_watched_rows(const double *t, const double *X, int64_t n, {_RUN});",
    "flow_table": "void eplab_flow_table(void *table, const void *flows, int64_t rows, double h, const double *c);",
    "flowed": "void eplab_flowed(double *X, int64_t n, const void *table, int64_t rows, double h, const double *c);",
    "step": "void eplab_step(double *s, double h, const void *table, int64_t rows, const double *c);",
    "run_fixed": f"void eplab_run_fixed(int64_t lo, int64_t hi, int64_t n1, {_RUN});",
    "run_blocks": f"void eplab_run_blocks(int64_t lo, int64_t hi, int64_t n1, {_RUN});",
    "run_returns": f"void eplab_run_returns(int64_t lo, int64_t hi, int64_t n_returns, int64_t stride, int64_t patience, {_RUN});",
    "run_block_returns": "void eplab_run_block_returns(int64_t lo, int64_t hi, int64_t n_returns, int64_t stride, "
                         f"int64_t patience, {_RUN});",
    "run_tangents": f"void eplab_run_tangents(int64_t lo, int64_t hi, int64_t n1, {_TANGENTS});",
    "run_tangent_blocks": f"void eplab_run_tangent_blocks(int64_t lo, int64_t hi, int64_t n1, {_TANGENTS});",
    "run_adaptive": f"void eplab_run_adaptive(int64_t lo, int64_t hi, double t_stop, double t_end, {_RUN});",
    "run_adaptive_tangents": f"void eplab_run_adaptive_tangents(int64_t lo, int64_t hi, double t_stop, double t_end, {_TANGENTS});",
    "run_taylor": f"void eplab_run_taylor(int64_t lo, int64_t hi, double t_stop, double t_end, {_RUN});",
    "run_taylor_blocks": f"void eplab_run_taylor_blocks(int64_t lo, int64_t hi, double t_stop, double t_end, {_RUN});",
    "run_taylor_tangents": f"void eplab_run_taylor_tangents(int64_t lo, int64_t hi, double t_stop, double t_end, {_TANGENTS});",
}  # fmt: skip

_LOCK = threading.Lock()  # guards _LOCKS
_LOCKS: dict[tuple, threading.Lock] = {}  # one compile and one load of a unit a process, whichever thread asks first
_LOADED: dict[tuple, Library] = {}


def flags(use: str | None) -> tuple[str, ...]:
    return (*FLAGS, f"-DEPLAB_USE_{use.upper()}") if use else FLAGS


def paths(stem: str, text: str | None = None, use: str | None = None) -> tuple[Path, Path, Path | None]:
    """The unit's C text, its data, and (given the text) its library of one use for this compiler."""
    root = cache_dir()
    target = None
    if text is not None:
        cc = compiler()
        key = digest(text, cc.version, " ".join(cc.command), " ".join(flags(use)), cc.cpu)
        target = root / f"{stem}-{use or 'kernels'}-{key}.so"
    return root / f"{stem}.c", root / f"{stem}.json", target


def is_cached(stem: str, use: str | None) -> bool:
    """Whether the unit's library of this use is loaded, or in the cache, whole and for this CPU."""
    if (stem, use) in _LOADED:
        return True
    source, data, _ = paths(stem)
    if not (source.exists() and data.exists()):
        return False
    _, _, target = paths(stem, source.read_text(), use)
    return target.exists() and _verdict(target, compiler()) is None


def written(stem: str, unit) -> tuple[str, dict]:
    """The unit's C text and data, from the cache, or written there from unit() (an
    eplab.codegen.Unit) if it lacks them: nothing is compiled."""
    source, data_path, _ = paths(stem)
    try:
        return source.read_text(), json.loads(data_path.read_text())
    except (OSError, ValueError):
        pass
    text = unit()
    try:
        cache_dir().mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _disk_error(e, source) from None
    _write_once(source, text.text.encode())
    _write_once(data_path, json.dumps(text.data()).encode())
    return source.read_text(), json.loads(data_path.read_text())


def library(stem: str, unit, use: str | None = None) -> Library:
    """The unit `stem`'s library of one use (None: the kernels, for energies and fields),
    loaded once a process: written from unit() (an eplab.codegen.Unit) and compiled if the
    cache lacks it."""
    key = (stem, use)
    if key in _LOADED:
        return _LOADED[key]
    with _LOCK:
        lock = _LOCKS.setdefault(key, threading.Lock())
    with lock:  # units compile on threads at once, each once
        if key in _LOADED:
            return _LOADED[key]
        source, _, _ = paths(stem)
        text, data = written(stem, unit)
        cc = compiler()
        _, _, target = paths(stem, text, use)
        why = _verdict(target, cc) if target.exists() else "absent"
        if why is not None:
            if why != "absent":
                log.warning("kernel library %s: %s; compiling it again", target.name, why)
            start = time.perf_counter()
            for _ in range(3):  # another process may have moved its own copy in between: compile again
                _compile(source, target, cc, use)
                why = _verdict(target, cc)
                if why is None:
                    break
            else:
                raise EplabError(f"kernel library {target.name}: {why}, just after compiling it")
            log.info("compiled %s (%s) with %s (%.2f s)", stem, use or "kernels", cc.name, time.perf_counter() - start)
        _LOADED[key] = Library(stem, use, target, source, data)
        return _LOADED[key]
