"""Where outputs go, and how they get there: whole, under a name of their own, or not at all.

A file is written under a temporary name beside its target (".<name>.<pid>-<random>.part"),
locked while its writer lives, and published when complete: linked to the first free name of
target, target-2, target-3 ... (a link never replaces a file, so concurrent runs each get their
own), or renamed over an explicitly named target. A failure removes the temporary; one left by a
killed writer (its lock released by the kernel) is removed by the next writer into that folder.
"""

from __future__ import annotations

import errno
import fcntl
import logging
import os
import re
import secrets
import tempfile
import time
from pathlib import Path
from typing import Self

from eplab.errors import EplabError, WriteError

log = logging.getLogger(__name__)
PART = ".part"
STALE_S = 10.0  # a temporary is a killed writer's only if unlocked and untouched this long


def recording_stem(recipe: str, overrides: dict, paths: frozenset = frozenset()) -> str:
    """<recipe>[_<key>=<value>...], in characters every file system takes; the parameters named
    in `paths` (folders a run keeps things in) are left out: a name says what was computed."""
    parts = [recipe] + [f"{k}={'+'.join(map(str, v)) if isinstance(v, list) else v}" for k, v in overrides.items()
                        if k not in paths]  # fmt: skip
    return re.sub(r"[^A-Za-z0-9.=+_-]", "-", "_".join(parts))


def check_writable(out_dir: Path) -> None:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out_dir):
            pass
    except OSError as e:
        raise EplabError(f"--out {out_dir}: cannot write there ({e.strerror})") from None


def cause(folder: Path) -> str:
    """Why writing into folder fails, in the system's words: what a probe write of 1 MiB meets."""
    if not folder.is_dir():
        return "the folder no longer exists"
    try:
        with tempfile.TemporaryFile(dir=folder) as f:
            f.write(bytes(1 << 20))
            f.flush()
            os.fsync(f.fileno())
    except OSError as e:
        return e.strerror or str(e)
    return "the writer failed, though the folder takes a probe write now"


def remove_stale(folder: Path) -> list[Path]:
    """Remove the temporaries in folder that killed writers left (unlocked, untouched for
    STALE_S); say so on the log. Returns what was removed."""
    removed = []
    for part in folder.glob(f".*{PART}"):
        try:
            if time.time() - part.stat().st_mtime < STALE_S:
                continue
            fd = os.open(part, os.O_RDONLY)
        except OSError:
            continue  # gone meanwhile, or not ours to open
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            continue  # its writer is alive
        else:
            part.unlink(missing_ok=True)
            removed.append(part)
            log.info("removed %s, the unfinished output of a killed run", part)
        finally:
            os.close(fd)
    return removed


def numbered(target: Path, n: int) -> Path:
    return target if n == 1 else target.with_name(f"{target.stem}-{n}{target.suffix}")


class Output:
    """A file being written: `with Output(target) as out:` write out.tmp, then out.path is
    where it landed. unique: never replace (target-2, ... when taken); else replace target."""

    def __init__(self, target: Path, unique: bool = True):
        self.target, self.unique = Path(target), unique
        self.path: Path | None = None
        self.tmp = self.target.with_name(f".{self.target.name}.{os.getpid()}-{secrets.token_hex(4)}{PART}")

    def __enter__(self) -> Self:
        folder = self.target.parent
        remove_stale(folder)
        try:
            self._fd = os.open(self.tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except OSError as e:
            raise WriteError(f"{self.target}: cannot write the file: {e.strerror}") from None
        fcntl.flock(self._fd, fcntl.LOCK_EX)
        return self

    def __exit__(self, kind, exc, tb) -> None:
        try:
            if kind is None:
                self.path = self._publish()
        finally:
            self.tmp.unlink(missing_ok=True)
            os.close(self._fd)

    def _publish(self) -> Path:
        try:
            os.fsync(self._fd)  # the writer's data, through its own descriptor, on the disk
            if not self.unique:
                os.replace(self.tmp, self.target)
                return self.target
            n = 1
            while True:
                candidate = numbered(self.target, n)
                try:
                    os.link(self.tmp, candidate)
                    return candidate
                except FileExistsError:
                    n += 1
                except OSError as e:
                    if e.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP):
                        raise
                    # no hard links here (FAT, some network file systems): O_EXCL reserves the name
                    try:
                        os.close(os.open(candidate, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
                    except FileExistsError:
                        n += 1
                        continue
                    os.replace(self.tmp, candidate)
                    return candidate
        except OSError as e:
            raise WriteError(f"{self.target}: cannot write the file: {e.strerror or cause(self.target.parent)}") from None
