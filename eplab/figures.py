"""The studies' figures as files (PDF, SVG or PNG), drawn with matplotlib from recordings alone.

Each study draws its own figure (`Study.figure`, in its module; a sweep's is eplab.sweep.draw)
with the sizes, style and helpers here; `eplab.review.figure` picks the recording's. Sizes fit a
journal page: a panel is one column wide (3.4 in, 86 mm), a figure of several columns of panels
a full page (7.0 in, 178 mm); text 7-8 pt.
Axis labels are the paper's symbols. matplotlib is used through its object API with the Agg
canvas (no pyplot state), and only this module and the studies' drawing functions, when they
draw, import it: computing never does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import rc_context
from matplotlib.figure import Figure

import eplab
from eplab import outputs
from eplab.errors import EplabError
from eplab.recorded import Recorded
from eplab.style import colour

COLUMN_IN, PAGE_IN = 3.4, 7.0  # widths: one journal column, a full page
ROW_IN = 1.35  # height of a row of time panels
FORMATS = ("pdf", "svg", "png")
STYLE = {"font.size": 8, "axes.labelsize": 8, "axes.titlesize": 8, "legend.fontsize": 7, "xtick.labelsize": 7,
         "ytick.labelsize": 7, "lines.linewidth": 0.8, "axes.linewidth": 0.6, "savefig.dpi": 300,
         "axes.formatter.useoffset": False}  # fmt: skip
LABELS = {"energy": "$H - H(0)$", "error": r"$\bar z - z$"}
PALETTE = ((31, 119, 180), (44, 160, 44), (214, 39, 40), (148, 103, 189), (255, 127, 14), (140, 86, 75))


def root_of(study: str) -> str:
    return f"/{study.replace('-', '_')}"


def methods_of(rec: Recorded) -> list[str]:
    return list(rec.summary.get("methods", {}))


def series_of(rec: Recorded, method: str, quantity: str) -> tuple[np.ndarray, np.ndarray] | None:
    found = rec.series.get(f"{root_of(rec.study)}/{method}/{quantity}")
    return None if found is None else (found[0] / 1e9, found[1])  # the recording's t is in ns


def _setting(rec: Recorded) -> str:
    p = rec.summary["parameters"]
    return f"{rec.summary['recipe']}: dt = {p['dt']:g}" if "dt" in p else rec.summary["recipe"]


def time_figure(recordings: list[Recorded], observable: str) -> Figure:
    """Fig. 2 and Fig. 3: a column per recording; a row per method, its quantity over the
    recorded window; a last row with the envelope max |.| of every method over the whole run."""
    head = {"energy": "tail", "error": "samples"}[observable]
    methods = list(dict.fromkeys(m for r in recordings for m in methods_of(r)))
    rows, cols = len(methods) + 1, len(recordings)
    fig = Figure(figsize=(COLUMN_IN * cols if cols > 1 else COLUMN_IN, ROW_IN * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for j, rec in enumerate(recordings):
        axes[0, j].set_title(_setting(rec))
        for ax in axes[1:-1, j]:
            ax.sharex(axes[0, j])
        for i, m in enumerate(methods):
            ax = axes[i, j]
            found = series_of(rec, m, f"{observable}/{head}")
            if found is not None:
                ax.plot(*found, color=np.array(colour(m, i)) / 255, label=m)
            # the method's name above the panel's right corner: a legend inside would cover data
            ax.text(1.0, 1.02, m, transform=ax.transAxes, ha="right", va="bottom", color=np.array(colour(m, i)) / 255)
            ax.set_ylabel(LABELS[observable])
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
        ax = axes[-1, j]
        for i, m in enumerate(methods):
            lo, hi = (series_of(rec, m, f"{observable}/envelope/{edge}") for edge in ("min", "max"))
            if lo is not None and hi is not None:
                ax.semilogy(hi[0], np.maximum(np.abs(lo[1]), np.abs(hi[1])), color=np.array(colour(m, i)) / 255,
                            label=m)  # fmt: skip
        ax.set_ylabel(f"max $|{LABELS[observable][1:-1]}|$")
        ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False, ncol=len(methods), handlelength=1)
        for ax in axes[-2:, j]:
            ax.set_xlabel("$t$")
        for ax in axes[:-2, j]:
            ax.tick_params(labelbottom=False)
    return fig


def symbol(key: str) -> str:
    return {"dt": r"$\Delta t$", "eps": r"$\varepsilon$", "t_end": "$t$", "E0": "$E_0$"}.get(key, key)




def check_format(target: Path) -> str:
    kind = target.suffix.lower().lstrip(".")
    if kind not in FORMATS:
        raise EplabError(f"{target}: a figure is .pdf, .svg or .png, not {target.suffix or 'no suffix'}")
    return kind


def draw(recordings: list[Recorded], drawing, several: bool = False) -> Figure:
    """drawing(recordings), the figure of their study, in the journal's style: recordings of eplab's
    own version, all of one study, several only where it draws them side by side."""
    for rec in recordings:
        made_by = rec.summary.get("versions", {}).get("eplab")
        if made_by != eplab.__version__:
            raise EplabError(f"{rec.path}: written by eplab {made_by}, this is {eplab.__version__}: "
                             f"draw it with that version, or replay it (`eplab replay`)")  # fmt: skip
    studies = sorted({r.study for r in recordings})
    if len(studies) != 1:
        raise EplabError(f"one study per figure, got recordings of {', '.join(studies)}")
    if len(recordings) > 1 and not several:
        raise EplabError(f"a {studies[0]} figure is drawn from one recording, got {len(recordings)}")
    with rc_context(STYLE):
        return drawing(recordings)


def save(fig: Figure, target: Path) -> Path:
    """The figure at target (replaced whole if it exists, never left half-written)."""
    kind = check_format(target)
    with outputs.Output(target, unique=False) as out:
        save_to(fig, out.tmp, kind)
    return out.path


def save_to(fig: Figure, file, kind: str, **options) -> None:
    with rc_context(STYLE):
        fig.savefig(file, format=kind, **options)
