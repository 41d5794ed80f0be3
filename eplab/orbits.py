"""The Python side of the compiled core's contract: eplab/core/eplab.h's structs as numpy dtypes.

The header is the contract; this file mirrors it, field for field, and every library's
`eplab_layout` lets a test check the two agree. A run hands the drivers (eplab/core/drivers.c)
three records: a Run (how it steps: the coefficients, the flow tables, the step or the
controller, the watch), Buffers (what it observes: the states, one ORBIT record an orbit, the
samples, the section's crossings, the watch's envelope and tail) and, for tangent vectors,
Tangents.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

import numpy as np

# an orbit's status
RUNNING, NONFINITE, STEP_UNDERFLOW = 0, 1, 2
# what a run watches at every step: nothing, H - H(0), or q[0] against its degree of freedom's
# linear oscillation mode_cos cos(omega t) + mode_sin sin(omega t) (the error on a normal mode)
UNWATCHED, ENERGY, MODE = 0, 1, 2
LANES = 8  # orbits in a block of Taylor's method (EPLAB_LANES)

FLOW = np.dtype([("part", np.int64), ("fraction", np.float64)])  # eplab_flow
ORBIT = np.dtype([
    ("status", np.int64), ("accepted", np.int64), ("rejected", np.int64), ("samples", np.int64),
    ("crossings", np.int64), ("returns", np.int64), ("tail", np.int64),  # counters
    ("t", np.float64), ("compensation", np.float64), ("h", np.float64),  # an adaptive orbit's clock
    ("h_min", np.float64), ("h_max", np.float64), ("failed_at", np.float64),
    ("h0", np.float64), ("bin_width", np.float64), ("tail_from", np.float64),  # the watch
    ("mode_cos", np.float64), ("mode_sin", np.float64),  # q[0]'s linear oscillation, for MODE
])  # fmt: skip
CONTROL = np.dtype([(name, np.float64) for name in ["rtol", "atol", "h_min", "h_max", "safety", "factor_min", "factor_max", "exponent"]])
GROWTH = np.dtype([(name, np.float64) for name in ("log_growth", "weighted", "megno_sum", "fli")])
_POINTER = np.uintp
RUN = np.dtype([
    ("c", _POINTER), ("flows", _POINTER), ("n_flows", np.int64), ("table", _POINTER), ("n_table", np.int64),
    ("post", _POINTER), ("n_post", np.int64), ("h", np.float64), ("control", CONTROL), ("watch", np.int64),
    ("omega", np.float64), ("order", np.int64),
])  # fmt: skip
BUFFERS = np.dtype([
    ("X", _POINTER), ("orbit", _POINTER), ("sample_t", _POINTER), ("n_samples", np.int64), ("sampled", _POINTER),
    ("crossings", _POINTER), ("capacity", np.int64), ("envelope", _POINTER), ("bins", np.int64), ("tail", _POINTER),
    ("tail_rows", np.int64),
])  # fmt: skip
TANGENTS = np.dtype([("V", _POINTER), ("growth", _POINTER)])


def table_row(degrees: int) -> np.dtype:
    """eplab_row: a row of a flow table at step h, the part, its time, and for a rotation the
    shears of each degree of freedom's turn (eplab_shears)."""
    d = (degrees,)
    return np.dtype([("part", np.int64), ("time", np.float64), ("tan_half", np.float64, d), ("sine", np.float64, d),
                     ("sign", np.float64, d)])  # fmt: skip


def crossing_row(dimension: int) -> np.dtype:
    return np.dtype([("t", np.float64), ("state", np.float64, (dimension,))])


def layout(degrees: int) -> list[int]:
    """What eplab_layout reports, from the mirrors: sizes, then a few offsets."""
    row = table_row(degrees)
    sizes = [FLOW.itemsize, row.itemsize, ORBIT.itemsize, CONTROL.itemsize, GROWTH.itemsize, RUN.itemsize,
             BUFFERS.itemsize, TANGENTS.itemsize]  # fmt: skip
    offsets = [row.fields["sign"][1], ORBIT.fields["mode_sin"][1], RUN.fields["control"][1], RUN.fields["order"][1],
               BUFFERS.fields["tail_rows"][1]]  # fmt: skip
    return sizes + offsets


def _address(a: np.ndarray) -> int:
    if not a.flags.c_contiguous:
        raise ValueError("the compiled drivers take C-contiguous arrays")
    return a.ctypes.data


@dataclass
class Run:
    """eplab_run: a run's constants. flows are the method's FLOW rows (for partial steps),
    table its flow table at h, post the table states pass through as they are read (a
    processed method's P^-1), control an adaptive method's controller (CONTROL fields)."""

    c: np.ndarray
    flows: np.ndarray
    table: np.ndarray
    post: np.ndarray
    h: float = 0.0
    control: dict | None = None
    watch: int = UNWATCHED
    omega: float = 0.0
    order: int = 0

    def struct(self) -> np.ndarray:
        r = np.zeros((), dtype=RUN)
        for name in ("c", "flows", "table", "post"):
            r[name] = _address(getattr(self, name))
        r["n_flows"], r["n_table"], r["n_post"] = len(self.flows), len(self.table), len(self.post)
        r["h"], r["watch"], r["omega"], r["order"] = self.h, self.watch, self.omega, self.order
        for name, value in (self.control or {}).items():
            r["control"][name] = value
        return r


class Buffers(namedtuple("Buffers", "X orbit sample_t sampled crossings envelope tail")):
    """eplab_buffers: the orbits' states (n, 2 d), one ORBIT record an orbit, the output times
    and the states there (n, times, 2 d), the section's crossing rows (n, capacity), the
    envelope (n, bins, 2) and the tail (n, rows, 2 d + 2)."""

    def struct(self) -> np.ndarray:
        b = np.zeros((), dtype=BUFFERS)
        for name in ("X", "orbit", "sample_t", "sampled", "crossings", "envelope", "tail"):
            b[name] = _address(getattr(self, name))
        b["n_samples"], b["capacity"] = self.sample_t.size, self.crossings.shape[1]
        b["bins"], b["tail_rows"] = self.envelope.shape[1], self.tail.shape[1]
        return b


class Tangents(namedtuple("Tangents", "V growth")):
    """eplab_tangents: tangent vectors (n, 2 d) and their GROWTH records."""

    def struct(self) -> np.ndarray:
        t = np.zeros((), dtype=TANGENTS)
        t["V"], t["growth"] = _address(self.V), _address(self.growth)
        return t
