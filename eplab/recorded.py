"""What a recording holds, read back (eplab.review.read): the layers that draw take it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Recorded:
    """What a recording holds: its manifest (the run's summary) and every time series."""

    path: Path
    summary: dict
    series: dict[str, tuple[np.ndarray, np.ndarray]]  # entity -> (t in ns, values)
    points: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # entity -> (xy, class ids)
    manifest: str = ""  # the markdown the viewer shows: command, parameters, table, provenance
    command: str = ""  # what replays the run
    strips: dict[str, list[np.ndarray]] = field(default_factory=dict)  # entity -> line strips (n, 2)
    images: dict[str, np.ndarray] = field(default_factory=dict)  # entity -> a depth image's values (rows, columns)

    @property
    def study(self) -> str:
        return self.summary["study"]
