"""The studies' figures as files (PDF, SVG or PNG), drawn with matplotlib from recordings alone.

Sizes fit a journal page: a panel is one column wide (3.4 in, 86 mm), a figure of several
columns of panels a full page (7.0 in, 178 mm); text 7-8 pt. Axis labels are the paper's symbols.
The only module that imports matplotlib (its object API with the Agg canvas: no pyplot state).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib import rc_context
from matplotlib.figure import Figure

import eplab
from eplab import outputs
from eplab.errors import EplabError
from eplab.recorded import Recorded
from eplab.style import ELLIPTIC, GREY, HYPERBOLIC, TRACE_VIEW, colour, orbit_colour

COLUMN_IN, PAGE_IN = 3.4, 7.0  # widths: one journal column, a full page
ROW_IN = 1.35  # height of a row of time panels
FORMATS = ("pdf", "svg", "png")
STYLE = {"font.size": 8, "axes.labelsize": 8, "axes.titlesize": 8, "legend.fontsize": 7, "xtick.labelsize": 7,
         "ytick.labelsize": 7, "lines.linewidth": 0.8, "axes.linewidth": 0.6, "savefig.dpi": 300,
         "axes.formatter.useoffset": False}  # fmt: skip
LABELS = {"energy": "$H - H(0)$", "error": r"$\bar z - z$"}
PALETTE = ((31, 119, 180), (44, 160, 44), (214, 39, 40), (148, 103, 189), (255, 127, 14), (140, 86, 75))


def _root(study: str) -> str:
    return f"/{study.replace('-', '_')}"


def _methods(rec: Recorded) -> list[str]:
    return list(rec.summary.get("methods", {}))


def _series(rec: Recorded, method: str, quantity: str) -> tuple[np.ndarray, np.ndarray] | None:
    found = rec.series.get(f"{_root(rec.study)}/{method}/{quantity}")
    return None if found is None else (found[0] / 1e9, found[1])  # the recording's t is in ns


def _setting(rec: Recorded) -> str:
    p = rec.summary["parameters"]
    return f"{rec.summary['recipe']}: dt = {p['dt']:g}" if "dt" in p else rec.summary["recipe"]


def time_figure(recordings: list[Recorded], observable: str) -> Figure:
    """Fig. 2 and Fig. 3: a column per recording; a row per method, its quantity over the
    recorded window; a last row with the envelope max |.| of every method over the whole run."""
    head = {"energy": "tail", "error": "samples"}[observable]
    methods = list(dict.fromkeys(m for r in recordings for m in _methods(r)))
    rows, cols = len(methods) + 1, len(recordings)
    fig = Figure(figsize=(COLUMN_IN * cols if cols > 1 else COLUMN_IN, ROW_IN * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for j, rec in enumerate(recordings):
        axes[0, j].set_title(_setting(rec))
        for ax in axes[1:-1, j]:
            ax.sharex(axes[0, j])
        for i, m in enumerate(methods):
            ax = axes[i, j]
            found = _series(rec, m, f"{observable}/{head}")
            if found is not None:
                ax.plot(*found, color=np.array(colour(m, i)) / 255, label=m)
            # the method's name above the panel's right corner: a legend inside would cover data
            ax.text(1.0, 1.02, m, transform=ax.transAxes, ha="right", va="bottom", color=np.array(colour(m, i)) / 255)
            ax.set_ylabel(LABELS[observable])
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
        ax = axes[-1, j]
        for i, m in enumerate(methods):
            lo, hi = (_series(rec, m, f"{observable}/envelope/{edge}") for edge in ("min", "max"))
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


def section_figure(recordings: list[Recorded]) -> Figure:
    """Fig. 4 and 5: a column per method; the section in (phi, p_phi), the zoom, and the zoom
    unrolled about the chain's mid-line (where the study could fit one)."""
    (rec,) = recordings
    methods = _methods(rec)
    zoom = rec.summary["parameters"]["zoom"]
    unrolled = rec.summary.get("unrolled", {})
    rows = 3 if "half" in unrolled else 2
    fig = Figure(figsize=(PAGE_IN, PAGE_IN / len(methods) * rows + 0.4), layout="constrained")
    axes = fig.subplots(rows, len(methods), squeeze=False)
    for j, m in enumerate(methods):
        panels = [("section", axes[0, j], None), ("section", axes[1, j], zoom)]
        if rows == 3:
            c, w = unrolled["centre"], unrolled["half"]
            panels.append(("unrolled", axes[2, j], (-math.pi, math.pi, c - w, c + w)))
        for quantity, ax, box in panels:
            xy, orbit = rec.points[f"{_root(rec.study)}/{m}/{quantity}"]
            if quantity == "unrolled":  # recorded as (h - centre) / half
                xy = np.column_stack([xy[:, 0], c + w * xy[:, 1]])
            if box is not None:  # what the panel shows: a zoom holds a small part of a million points
                inside = (xy[:, 0] >= box[0]) & (xy[:, 0] <= box[1]) & (xy[:, 1] >= box[2]) & (xy[:, 1] <= box[3])
                xy, orbit = xy[inside], orbit[inside]
            for k in np.unique(orbit):  # markers of one Line2D per orbit: ten times faster than a scatter
                ax.plot(*xy[orbit == k].T, linestyle="none", marker=".", markersize=0.4, markeredgewidth=0,
                        color=np.array(orbit_colour(int(k))) / 255, rasterized=True)  # fmt: skip
            if quantity == "unrolled":
                ax.set_xlabel(r"$\theta = \arg(\phi + i p_\phi)$")
                ax.set_ylabel(r"$h$ (about the mid-line)")
            else:
                ax.set_xlabel(r"$\phi$")
                ax.set_ylabel(r"$p_\phi$")
            if box is not None:
                ax.set_xlim(box[0], box[1])
                ax.set_ylim(box[2], box[3])
            else:
                ax.set_aspect("equal")
        axes[0, j].set_title(m)
        axes[0, j].indicate_inset((zoom[0], zoom[2], zoom[1] - zoom[0], zoom[3] - zoom[2]), edgecolor="0.4")
    return fig


def deps_fit_figure(recordings: list[Recorded]) -> Figure:
    """Fig. 6: per resonance ln d_eps against ln eps, the fitted curve over its window, the
    analytic slope through its small-eps end, flagged points open; then every local slope
    against ln eps beside (N - 4)/2."""
    (rec,) = recordings
    fits = {name: r for name, r in rec.summary["resonances"].items() if r["points"]}
    if not fits:
        raise EplabError(f"{rec.path}: the fit measured no point: there is nothing to draw")
    cols = min(2 if len(fits) < 4 else 3, len(fits) + 1)
    rows = math.ceil((len(fits) + 1) / cols)
    fig = Figure(figsize=(COLUMN_IN * cols, 2.3 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat[len(fits) + 1:]:
        ax.set_visible(False)
    slopes = axes.flat[len(fits)]
    for k, (ax, (name, r)) in enumerate(zip(axes.flat, fits.items())):
        c = np.array(PALETTE[k % len(PALETTE)]) / 255
        if r["local_slopes"]:  # each between neighbouring eps, drawn at their midpoint
            mid = [np.mean(s["log_eps"]) for s in r["local_slopes"]]
            slopes.plot(mid, [s["slope"] for s in r["local_slopes"]], "-", marker="os^vD<>ph*X"[k % 11], ms=3.5,
                        color=c, label=name)  # fmt: skip
            slopes.axhline(r["analytic"], ls="--", lw=0.8, color=c)
        x = np.log([p["eps"] for p in r["points"]])
        y = np.log([p["d_eps"] for p in r["points"]])
        flagged = np.array([bool(p["flags"]) for p in r["points"]])
        if (~flagged).any():
            ax.plot(x[~flagged], y[~flagged], "o", ms=3.5, color=c, label="measured")
        if flagged.any():
            ax.plot(x[flagged], y[flagged], "o", ms=3.5, mfc="none", color=c, label="flagged")
        if r["exponent"] is not None:
            lo, hi = r["window"]
            k_ = r["coefficients"]
            xf = np.linspace(lo, hi, 64)
            yf = k_["ln_A"] + k_["p"] * xf + k_["c"] * np.exp(2 * xf)
            finite = np.isfinite(r["stderr"]) and r["stderr"] > 0
            digits = max(3, -math.floor(math.log10(r["stderr"]))) if finite else 3  # the error's first digit
            spread = rf" \pm {r['stderr']:.{digits}f}" if finite else ""
            ax.plot(xf, yf, "-", color=c, label=rf"fit: $p = {r['exponent']:.{digits}f}{spread}$")
            ax.plot([x.min(), x.max()], [yf[0], yf[0] + r["analytic"] * (x.max() - lo)], "--", color="0.5",
                    label=f"analytic {r['analytic']:g}")  # fmt: skip
        ax.set_title(f"{name} (${r['resonant_part']}$)")
        ax.set_xlabel(r"$\ln \varepsilon$")
        ax.set_ylabel(r"$\ln d_\varepsilon$")
        ax.legend(loc="upper left", frameon=False)
    slopes.set_title(r"local slopes; dashed: $(N - 4)/2$")
    slopes.set_xlabel(r"$\ln \varepsilon$")
    slopes.set_ylabel(r"$\Delta \ln d_\varepsilon / \Delta \ln \varepsilon$")
    if slopes.get_legend_handles_labels()[0]:  # no slope where no resonance has two eps
        slopes.legend(loc="best", frameon=False, fontsize="x-small", ncol=2)
    return fig


def work_precision_figure(recordings: list[Recorded]) -> Figure:
    """Per orbit a row, per accuracy measure a column: log-log error against cost, a line per
    method with a marker per step or tolerance; the legend beside the panels."""
    (rec,) = recordings
    report = rec.summary
    cost = report["cost"]
    measures = {"final_error": "final-state error", "energy_error": r"max $|H - H(0)|$"}
    orbits = {name: o for name, o in report["orbits"].items() if any("failed" not in r for r in o["runs"])}
    fig = Figure(figsize=(PAGE_IN, 2.6 * len(orbits) + 0.3), layout="constrained")
    axes = fig.subplots(len(orbits), len(measures), squeeze=False)
    methods = rec.summary["parameters"]["methods"]
    for i, (name, orbit) in enumerate(orbits.items()):
        runs = [r for r in orbit["runs"] if "failed" not in r]
        for j, (measure, label) in enumerate(measures.items()):
            ax = axes[i, j]
            for k, m in enumerate(methods):
                mine = [r for r in runs if r["method"] == m]
                if mine:
                    ax.loglog([r[cost] for r in mine], [max(r[measure], 1e-16) for r in mine], "-o", ms=2.5,
                              color=np.array(colour(m, k)) / 255, label=m if i == j == 0 else None)  # fmt: skip
            ax.set_xlabel({"wall_s": "wall s", "evaluations": "force evaluations", "steps": "steps"}[cost])
            ax.set_ylabel(label)
            ax.set_title(f"{name} orbit")
    fig.legend(loc="outside right upper", frameon=False, handlelength=1.5)
    return fig


def sweep_figure(recordings: list[Recorded]) -> Figure:
    """A sweep: each headline metric against the swept parameter (log-log where it is one
    positive number), a line per method, its fitted power in the legend."""
    (rec,) = recordings
    s = rec.summary
    metrics = list(s["metrics"])
    key = s["swept"]  # the one numeric parameter swept, else None: drawn against the points' order
    numeric = key is not None
    if not metrics:
        raise EplabError(f"{rec.path}: a sweep of {s['swept_study']}, which has no headline metrics to draw")
    fig = Figure(figsize=(COLUMN_IN * len(metrics), 2.4), layout="constrained")
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    methods = list(dict.fromkeys(m for p in s["points"] for m in p["methods"]))
    for ax, metric in zip(axes, metrics):
        for k, m in enumerate(methods):
            xy = [(p["parameters"][key] if numeric else i, p["methods"][m].get(metric))
                  for i, p in enumerate(s["points"]) if m in p["methods"]]  # fmt: skip
            xy = [(x, abs(y)) for x, y in xy if isinstance(y, (int, float)) and y]
            fit = s.get("powers", {}).get(m, {}).get(metric)
            label = m if not fit or fit["power"] is None else f"{m}: $p = {fit['power']:.2f}$"
            if xy:
                ax.plot(*np.array(xy).T, "-o", ms=2.5, color=np.array(colour(m, k)) / 255, label=label)
        ax.set_yscale("log")
        if numeric:
            ax.set_xscale("log")
        ax.set_xlabel(_symbol(key) if numeric else "point of the grid")
        ax.set_ylabel(s["metrics"][metric].split(" over ")[0])
        ax.legend(frameon=False)
    return fig


def chaos_map_figure(recordings: list[Recorded]) -> Figure:
    """Per method, <Y> and FLI over Sigma in (phi, p_phi), each with its colour bar, and over
    them the chain (elliptic points green, saddles red, separatrices grey) and the orbits."""
    (rec,) = recordings
    methods = _methods(rec)
    chaos = rec.summary["chaos"]
    x0, x1, y0, y1 = chaos["box"]
    fig = Figure(figsize=(PAGE_IN, PAGE_IN / 2 * len(methods) * 0.9), layout="constrained")
    axes = fig.subplots(len(methods), 2, squeeze=False)
    for i, m in enumerate(methods):
        for ax, (view, quantity, label, top) in zip(axes[i], (("map", "megno", r"$\langle Y \rangle$",
                                                                 2 * chaos["threshold"]), ("fli", "fli", "FLI", None))):  # fmt: skip
            base = f"{_root(rec.study)}/{m}/{view}"
            values = rec.images[f"{base}/{quantity}"].astype(float)
            values[values == 0.0] = np.nan  # off the level H = E0 (a depth image's no value)
            image = ax.imshow(values, origin="lower", extent=(x0, x1, y0, y1), cmap="viridis", vmin=0.0,
                              vmax=top if top is not None else np.nanmax(values), interpolation="nearest")  # fmt: skip
            fig.colorbar(image, ax=ax, label=label, shrink=0.85)
            for strip in rec.strips.get(f"{base}/separatrices", []):
                ax.plot(strip[:, 0], strip[:, 1], color=np.array(GREY) / 255, lw=0.5)
            for key, xy in rec.points.items():
                if key.startswith(f"{base}/orbit_"):
                    ax.scatter(*xy[0].T, s=0.1, color=np.array(orbit_colour(int(key.rsplit("_", 1)[1]))) / 255,
                               linewidths=0, rasterized=True)  # fmt: skip
            for kind, rgb in (("elliptic", ELLIPTIC), ("hyperbolic", HYPERBOLIC)):
                if f"{base}/{kind}" in rec.points:
                    ax.scatter(*rec.points[f"{base}/{kind}"][0].T, s=6, color=np.array(rgb) / 255, zorder=3)
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
            ax.set_aspect("equal")
            ax.set_xlabel(r"$\phi$")
            ax.set_ylabel(r"$p_\phi$")
            ax.set_title(f"{m}: {label}, t = {chaos['t_end']:g}")
    return fig


def continuation_figure(recordings: list[Recorded]) -> Figure:
    """Per resonance, against E0 (log): each branch's mean radius on Sigma and tr DP^q, green
    where elliptic and red where hyperbolic, the bifurcations marked; d_eps (log) with the
    energies where a chaotic layer shows."""
    (rec,) = recordings
    chains = {name: r for name, r in rec.summary["continuation"].items() if "branches" in r}
    if not chains:
        raise EplabError(f"{rec.path}: no branch was followed: there is nothing to draw")
    fig = Figure(figsize=(PAGE_IN, 1.9 * len(chains) + 0.3), layout="constrained")
    axes = fig.subplots(len(chains), 3, squeeze=False)
    for row, (name, r) in zip(axes, chains.items()):
        for ax, key in zip(row[:2], ("radius", "trace")):
            for b in r["branches"]:
                E0 = np.array([p["E0"] for p in b["points"]])
                y = np.array([p[key] for p in b["points"]])
                stable = np.array([p["kind"] == "elliptic" for p in b["points"]])
                for kind, rgb in ((True, ELLIPTIC), (False, HYPERBOLIC)):
                    ax.plot(E0, np.where(stable == kind, y, np.nan), "-", color=np.array(rgb) / 255)
            for f in r["bifurcations"]:
                ax.plot(f["E0"], f["before"][key], "o", ms=3.5, mfc="none", color="k")
            ax.set_xscale("log")
            ax.set_xlabel("$E_0$")
        row[0].set_ylabel(r"mean radius on $\Sigma$")
        row[1].set_ylabel("tr $DP^q$")
        row[1].set_ylim(*TRACE_VIEW)
        row[1].set_title(rf"{name}, $\varepsilon = {rec.summary['parameters']['eps']:g}$")
        measured = [p for p in r["domain"]["points"] if p["error"] is None]
        if measured:
            E0, d = np.array([[p["E0"], p["d_eps"]] for p in measured]).T
            chaotic = np.array([p["layer"] > 0 for p in measured])
            row[2].loglog(E0, d, "-", color=np.array(GREY) / 255)
            row[2].loglog(E0[~chaotic], d[~chaotic], "o", ms=3.5, color=np.array(GREY) / 255, label="regular")
            if chaotic.any():
                row[2].loglog(E0[chaotic], d[chaotic], "o", ms=3.5, color="tab:orange", label="chaotic layer")
            row[2].legend(loc="upper left", frameon=False)
        row[2].set_xlabel("$E_0$")
        row[2].set_ylabel(r"$d_\varepsilon$")
    return fig


def _symbol(key: str) -> str:
    return {"dt": r"$\Delta t$", "eps": r"$\varepsilon$", "t_end": "$t$", "E0": "$E_0$"}.get(key, key)


DRAW = {"energy-drift": lambda recs: time_figure(recs, "energy"), "error-vs-time": lambda recs: time_figure(recs, "error"),
        "poincare-section": section_figure, "deps-fit": deps_fit_figure, "work-precision": work_precision_figure,
        "sweep": sweep_figure, "chaos-map": chaos_map_figure, "continuation": continuation_figure}  # fmt: skip


def check_format(target: Path) -> str:
    kind = target.suffix.lower().lstrip(".")
    if kind not in FORMATS:
        raise EplabError(f"{target}: a figure is .pdf, .svg or .png, not {target.suffix or 'no suffix'}")
    return kind


def draw(recordings: list[Recorded]) -> Figure:
    """The figure of the recordings' study (all of one study; several only for the time figures)."""
    for rec in recordings:
        made_by = rec.summary.get("versions", {}).get("eplab")
        if made_by != eplab.__version__:
            raise EplabError(f"{rec.path}: written by eplab {made_by}, this is {eplab.__version__}: "
                             f"draw it with that version, or replay it (`eplab replay`)")  # fmt: skip
    studies = sorted({r.study for r in recordings})
    if len(studies) != 1:
        raise EplabError(f"one study per figure, got recordings of {', '.join(studies)}")
    if len(recordings) > 1 and studies[0] not in ("energy-drift", "error-vs-time"):
        raise EplabError(f"a {studies[0]} figure is drawn from one recording, got {len(recordings)}")
    with rc_context(STYLE):
        return DRAW[studies[0]](recordings)


def save(fig: Figure, target: Path) -> Path:
    """The figure at target (replaced whole if it exists, never left half-written)."""
    kind = check_format(target)
    with outputs.Output(target, unique=False) as out:
        save_to(fig, out.tmp, kind)
    return out.path


def save_to(fig: Figure, file, kind: str, **options) -> None:
    with rc_context(STYLE):
        fig.savefig(file, format=kind, **options)
