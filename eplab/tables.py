"""The terminal's tables (and the manifest's), made from a run's summary: the studies return
numbers, this layer writes them out."""

from __future__ import annotations

from typing import Any

import numpy as np


def columns(rows) -> str:
    """Rows of strings as left-aligned columns, two spaces apart."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows)


def number(v) -> str:
    return "-" if v is None else str(v) if isinstance(v, int) else f"{v:.3e}"


def methods(summary: dict[str, Any], metrics: list[str]) -> str:
    """A row per method: status, steps, step range, CPU seconds and the study's headline metrics."""
    rows = [("method", "status", "steps", "step range", "CPU s", *metrics)]
    for m, row in summary["methods"].items():
        lo, hi = row["step_min"], row["step_max"]
        steps = "-" if lo is None else f"{lo:.4g}" if lo == hi else f"{lo:.4g}..{hi:.4g}"
        rows.append((m, row["status"], str(row["steps"]), steps, f"{row['cpu_s']:.2f}",
                     *(number(row[h]) for h in metrics)))  # fmt: skip
    return columns(rows)


def fixed(v) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.4f}"


def short_number(v) -> str:
    return "-" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)


def percent(v) -> str:
    return "-" if v is None else f"{100 * v:.2f}%"




