"""Where a run came from: versions, git commit, and the manifest a recording carries."""

from __future__ import annotations

import hashlib
import platform
import subprocess
from functools import lru_cache
from importlib.metadata import version
from pathlib import Path

import eplab
from eplab import kernels


@lru_cache(maxsize=1)
def git_commit() -> str:
    """HEAD of the checkout eplab runs from, '+dirty' if it has local changes; 'unknown' outside git."""
    here = Path(eplab.__file__).parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, check=False, capture_output=True, text=True, timeout=5)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               check=False, capture_output=True, text=True, timeout=5).stdout.strip()  # fmt: skip
        return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


@lru_cache(maxsize=1)
def code_digest() -> str:
    """A hash of eplab's own source files: results cached under it go stale with any change of the code."""
    root = Path(eplab.__file__).parent
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".h", ".c")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def provenance() -> dict[str, str]:
    """The versions that determine a run's numbers (read from the installed metadata: no imports)."""
    return {
        "eplab": eplab.__version__,
        "python": platform.python_version(),
        **{name: version(name) for name in ("numpy", "scipy", "sympy", "cffi")},
        "compiler": kernels.compiler().name,  # the kernels' machine code: eplab.kernels
        "rerun": version("rerun-sdk"),
        "git_commit": git_commit(),
        "machine": f"{platform.machine()} {platform.system()}",
    }


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return ", ".join(map(str, v))
    return "-" if v is None else str(v)


def manifest_markdown(summary: dict, info: dict[str, str], command: str, table: str | None = None) -> str:
    lines = [
        f"# {summary['recipe']}: {summary['status']}",
        "",
        f"`{command}`",
        "",
        "| parameter | value |",
        "|---|---|",
        *(f"| {k} | {_fmt(v)} |" for k, v in summary["parameters"].items()),
        "",
    ]
    methods = summary["methods"]
    if methods:
        columns = list(next(iter(methods.values())).keys())
        lines += ["| method | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
        lines += [f"| {m} | " + " | ".join(_fmt(row[c]) for c in columns) + " |" for m, row in methods.items()]
    if table:
        lines += ["```", table, "```"]
    lines += ["", "| provenance | |", "|---|---|", *(f"| {k} | {v} |" for k, v in info.items())]
    return "\n".join(lines)
