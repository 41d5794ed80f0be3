"""The terminal's tables (and the manifest's), made from a run's summary: the studies return
numbers, this layer writes them out."""

from __future__ import annotations

from typing import Any

import numpy as np

from eplab.studies.work_precision import COSTS, MEASURES
from eplab.sweep import SLOPE_SPREAD, short


def columns(rows) -> str:
    """Rows of strings as left-aligned columns, two spaces apart."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows)


def _number(v) -> str:
    return "-" if v is None else str(v) if isinstance(v, int) else f"{v:.3e}"


def methods(summary: dict[str, Any], metrics: list[str]) -> str:
    """A row per method: status, steps, step range, CPU seconds and the study's headline metrics."""
    rows = [("method", "status", "steps", "step range", "CPU s", *metrics)]
    for m, row in summary["methods"].items():
        lo, hi = row["step_min"], row["step_max"]
        steps = "-" if lo is None else f"{lo:.4g}" if lo == hi else f"{lo:.4g}..{hi:.4g}"
        rows.append((m, row["status"], str(row["steps"]), steps, f"{row['cpu_s']:.2f}",
                     *(_number(row[h]) for h in metrics)))  # fmt: skip
    return columns(rows)


def deps_fit(report: dict[str, Any]) -> str:
    """Table 1 of the paper beside eplab's fit, then d_eps per eps."""
    head = ("resonance", "part", "analytic", "paper", "eplab", "+-", "eplab - analytic", "window ln eps",
            "power law there", "whole grid")  # fmt: skip
    rows = [head]
    reasons = []
    for name, r in report["resonances"].items():
        if r["exponent"] is None:
            rows.append((name, r["resonant_part"], f"{r['analytic']:g}", _fixed(r["paper"]), *["-"] * 6))
            reasons.append(f"{name}: not fitted: {r['reason']}")
            continue
        rows.append((name, r["resonant_part"], f"{r['analytic']:g}", _fixed(r["paper"]), _fixed(r["exponent"]),
                     _fixed(r["stderr"]), f"{r['exponent'] - r['analytic']:+.4f}",
                     f"{r['window'][0]:.2f}..{r['window'][1]:.2f}", _fixed(r["power_law"]["exponent"]),
                     _fixed(r["whole_grid"]["exponent"])))  # fmt: skip
    lines = [columns(rows), *reasons, ""]
    detail = [("resonance", "eps", "d_eps", "pendulum", "d at dt/2", "local slope", "layer/d", "k", "s", "flags")]
    for name, r in report["resonances"].items():
        slopes = [s["slope"] for s in r["local_slopes"]] + [None]
        for p, s in zip(r["points"], slopes):
            detail.append((name, f"{p['eps']:.5g}", f"{p['d_eps']:.6g}", f"{p['d_eps_check']:.6g}",
                           f"{p['d_eps_half_dt']:.6g}", "" if s is None else f"{s:.3f}", f"{p['layer']['fraction']:.2g}",
                           str(p["k"]), f"{p['wall_s']:.0f}", "; ".join(p["flags"])))  # fmt: skip
        for f in r["failures"]:
            detail.append((name, f"{f['eps']:.5g}", "failed", "", "", "", "", "", "", f["error"]))
    lines.append(columns(detail))
    if "truncation" in report:
        title = "truncated against full: d_eps, (full - truncated) / truncated, and the power q of eps it grows with"
        lines += ["", title]
        rows = [("resonance", "eps", "truncated", "full", "relative")]
        powers = [("resonance", "p truncated", "p full", "|relative| ~ eps^q: q", "+-")]
        for name, r in report["truncation"].items():
            rows += [(name, f"{p['eps']:.5g}", f"{p['truncated']:.6g}", f"{p['full']:.6g}", f"{p['relative']:+.3e}")
                     for p in r["points"]]  # fmt: skip
            powers.append((name, _fixed(r["exponents"]["truncated"]), _fixed(r["exponents"]["full"]),
                           _fixed(r["power"]), _fixed(r["stderr"])))  # fmt: skip
        lines += [columns(rows), "", columns(powers), ""]
    lines.append(f"layer/d: how far the chaotic points (<Y> > {report['layer']['threshold']:g} at t = "
                 f"{report['layer']['t']:g}) reach in and out from a saddle on its radial line, in units of d_eps "
                 "(resolved from 1.5e-4)")  # fmt: skip
    return "\n".join(lines)


def _fixed(v) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.4f}"


def work_precision(report: dict[str, Any]) -> str:
    """Per orbit its reference, a row per run, and the cheapest run to reach each accuracy."""
    cost = report["cost"]
    lines = []
    for name, orbit in report["orbits"].items():
        ref = orbit["reference"]
        lines.append(f"{name}: x0 = {np.round(orbit['x0'], 6).tolist()}; reference {ref['how']}, "
                     f"its error {ref['error']:.1e}"
                     + (f" ({ref['error_how']}; {ref['rk78_difference']:.1e} {ref['rk78_how']})"
                        if "error_how" in ref else ""))  # fmt: skip
        rows = [("method", "setting", "steps", "evals", "wall ms", "final error", "max |dH|")]
        for r in orbit["runs"]:
            if "failed" in r:
                rows.append((r["method"], f"{r['value']:g}", "-", "-", "-", r["failed"], ""))
                continue
            rows.append((r["method"], f"{r['setting']}={r['value']:g}", str(r["steps"]), str(r["evaluations"]),
                         f"{1e3 * r['wall_s']:.3g}", f"{r['final_error']:.2e}", f"{r['energy_error']:.2e}"))  # fmt: skip
        lines += [columns(rows), ""]
        for measure_, title in MEASURES.items():
            for entry in orbit[f"cheapest_by_{cost}"][measure_]:
                ranking = entry["ranking"]
                if not ranking:
                    lines.append(f"  {title} <= {entry['target']:g}: no run reached it")
                    continue
                first = ranking[0]
                text = f"  {title} <= {entry['target']:g}: {first['method']} ({first['setting']}, {first[cost]:.3g} {COSTS[cost]})"
                if len(ranking) > 1:
                    second = ranking[1]
                    text += f"; next {second['method']} at {second[cost] / first[cost]:.2g}x"
                lines.append(text)
        lines.append("")
    return "\n".join(lines).rstrip()


def sweep(summary: dict[str, Any]) -> str:
    """One row per point: the swept values, its status, each method's first headline metric;
    then the fitted powers."""
    metric = next(iter(summary["metrics"]), None)
    swept = summary["swept"]
    methods = list(dict.fromkeys(m for p in summary["points"] for m in p["methods"])) if metric else []
    rows = [(*summary["grid"], "status", *(f"{m} {metric}" for m in methods))]
    for p in summary["points"]:
        cells = [_short_number(p["methods"].get(m, {}).get(metric)) for m in methods]
        rows.append((*(short(v) for v in p["parameters"].values()), p["status"] + (" (cached)" if p.get("cached")
                                                                                    else ""), *cells))  # fmt: skip
    lines = [columns(rows)]
    if summary["powers"]:
        lines += ["", (f"{metric} ~ C {swept}^p over each method's asymptotic range "
                       f"(local slopes within {SLOPE_SPREAD} of each other)")]  # fmt: skip
        rows = [("method", "p", "+-", f"{swept} range", "local slopes")]
        for m, fits in summary["powers"].items():
            f = fits.get(metric)
            if f is not None:
                where = "-" if f["range"] is None else f"{f['range'][0]:g}..{f['range'][1]:g}"
                rows.append((m, _short_number(f["power"]), _short_number(f["stderr"]), where,
                             " ".join(f"{v:.2f}" for v in f["local_slopes"])))  # fmt: skip
        lines.append(columns(rows))
    return "\n".join(lines)


def _short_number(v) -> str:
    return "-" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)


def chaos_map(summary: dict[str, Any]) -> str:
    """Per method: the share of chaotic points, the median <Y>, and the chain drawn on the map."""
    chaos = summary["chaos"]
    rows = [("method", "status", "t", "chaotic", "median <Y>", "escaped", "orbit-steps/s", "chain")]
    for m, row in summary["methods"].items():
        chain = chaos["chains"].get(m)
        drawn = ("-" if chain is None else f"d_eps = {chain['d_eps']:.4g}" + "".join(f"; {f}" for f in chain["flags"])
                 if chain["found"] else f"not found: {chain['reason']}")  # fmt: skip
        rows.append((m, row["status"], f"{row['t_reached']:g}", _percent(row["chaotic_fraction"]),
                     _short_number(row["median_megno"]),
                     _percent(row["escaped"]), _number(row["orbit_steps_per_s"]), drawn))  # fmt: skip
    nx, ny = chaos["grid"]
    settings = (f"chaotic: <Y> > {chaos['threshold']:g} at t (of t_end = {chaos['t_end']:g}, dt = {chaos['dt']:g}), "
                f"{nx} x {ny} grid; tangent vectors start along {chaos['direction']} with their component along "
                "grad H removed")
    return "\n".join([columns(rows), "", settings])


def continuation(summary: dict[str, Any]) -> str:
    """Per resonance: each branch, where and why it ends; then every bifurcation."""
    branches = [("resonance", "branch", "starts", "orbits", "E0 from", "to", "end")]
    found = [("resonance", "bifurcation", "E0", "bracket", "E0 at dt/2", "tr before", "tr after", "multipliers after",
              "flags")]  # fmt: skip
    for name, r in summary["continuation"].items():
        if "error" in r:
            branches.append((name, "-", "-", "-", "-", "-", r["error"]))
            continue
        for i, b in enumerate(r["branches"]):
            branches.append((name, f"{i} ({b['family']})", b["starts"], str(len(b["points"])), f"{b['E0'][0]:.6g}",
                             f"{b['E0'][1]:.7g}", b["end"]))  # fmt: skip
        for f in r["bifurcations"]:
            mult = ", ".join(f"{re:.6f}{im:+.2g}i" if im else f"{re:.6f}" for re, im in f["after"]["multipliers"])
            half = "-" if f["E0_half_dt"] is None else f"{f['E0_half_dt']:.7g}"
            found.append((name, f"{f['type']} (branch {f['branch']})", f"{f['E0']:.7g}",
                          f"{f['bracket'][1] - f['bracket'][0]:.1e}", half, f"{f['before']['trace']:.7f}",
                          f"{f['after']['trace']:.7f}", mult, "; ".join(f["flags"]) or "-"))  # fmt: skip
    domain = [("resonance", "E0", "d_eps", "chaotic layer", "flags or why not measured")]
    onsets = []
    for name, r in summary["continuation"].items():
        for p in r.get("domain", {}).get("points", []):
            domain.append((name, f"{p['E0']:.6g}", *(("-", "-", p["error"]) if p["error"] else (
                f"{p['d_eps']:.5g}", _percent(p["layer"]), "; ".join(p["flags"]) or "-"))))  # fmt: skip
        onset = r.get("domain", {}).get("chaotic_onset")
        if onset:
            onsets.append(f"{name}: a chaotic layer first at E0 = {onset['E0']:.6g}"
                          + (f", none at {onset['after']:.6g}" if onset["after"] else ""))  # fmt: skip
    return "\n".join([columns(branches), "", columns(found) if len(found) > 1 else "no bifurcation found",
                      *(["", columns(domain), *onsets] if len(domain) > 1 else [])])  # fmt: skip


def _percent(v) -> str:
    return "-" if v is None else f"{100 * v:.2f}%"


REPORTS = {"deps-fit": deps_fit, "work-precision": work_precision, "chaos-map": chaos_map, "continuation": continuation}


def report(summary: dict[str, Any]) -> str | None:
    """The table of a study whose results are not per method (deps-fit, work-precision) or not
    per orbit (chaos-map), else None."""
    table = REPORTS.get(summary["study"])
    return None if table is None else table(summary)
