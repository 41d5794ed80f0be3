"""Where a run's recording goes: the --out folder and a name no other recording has."""

from __future__ import annotations

import os
import re
from pathlib import Path

from eplab.errors import EplabError


def output_path(out_dir: Path, recipe: str, overrides: dict) -> Path:
    """recordings/<recipe>[_<key>=<value>...].rrd, with -2, -3 ... instead of overwriting."""
    parts = [recipe] + [f"{k}={'+'.join(map(str, v)) if isinstance(v, list) else v}" for k, v in overrides.items()]
    stem = re.sub(r"[^A-Za-z0-9.=+_-]", "-", "_".join(parts))
    path, n = out_dir / f"{stem}.rrd", 1
    while path.exists():
        n += 1
        path = out_dir / f"{stem}-{n}.rrd"
    return path


def check_writable(out_dir: Path) -> None:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / f".eplab-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise EplabError(f"--out {out_dir}: cannot write there ({e.strerror})") from None
