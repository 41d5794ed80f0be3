"""A review bundle: one folder with everything a reviewer needs of some runs, made from their
recordings alone: README.md (each run's command, its table, parameters and versions, its
figure; the comparison of runs of one recipe; `eplab replay`'s verdict when asked), the
figures as PNG and PDF, the recordings, and a snapshot of each from the real viewer where the
machine can render one (a line saying why not where it cannot).

The bundle is built in a temporary folder beside its target and renamed into place when
whole: a folder named like the target is either a complete bundle or absent.
"""

from __future__ import annotations

import os
import secrets
import shutil
from datetime import UTC, datetime
from pathlib import Path

from eplab import figures, review
from eplab.errors import EplabError
from eplab.provenance import provenance


def _demoted(markdown: str) -> str:
    """The recording's manifest under a bundle's heading: its headings two levels down."""
    out, code = [], False
    for line in markdown.splitlines():
        code ^= line.startswith("```")
        out.append(f"##{line}" if line.startswith("#") and not code else line)
    return "\n".join(out)


def _groups(recordings: list[review.Recorded]) -> list[list[review.Recorded]]:
    """One figure per recording, except runs of one time study's recipe: side by side (Fig. 3's two panels)."""
    groups: dict[tuple, list] = {}
    for rec in recordings:
        side_by_side = rec.study in ("energy-drift", "error-vs-time")
        key = (rec.study, rec.summary["recipe"]) if side_by_side else (str(rec.path),)
        groups.setdefault(key, []).append(rec)
    return list(groups.values())


def make(files: list[Path], target: Path, replay: bool = False, progress=None,
         snapshot_size: str | None = review.SNAPSHOT_SIZE) -> Path:
    """The bundle at target, which must not exist yet (or be an empty folder), with snapshots
    of the viewer's window at snapshot_size (None: none). progress(line) says what is made."""
    progress = progress or (lambda line: None)
    if snapshot_size is not None:
        review.window_size(snapshot_size)  # a bad size is refused before anything is made
    recordings = [review.read(f) for f in files]  # each checked: an eplab recording, whole
    stems = [f.stem for f in files]
    if len(set(stems)) < len(stems):
        raise EplabError("two recordings share a file name; a bundle holds each under its own")
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise EplabError(f"{target}: exists and is not an empty folder; a bundle is written into a new one")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{target.name}.{os.getpid()}-{secrets.token_hex(4)}.part")
        tmp.mkdir()
    except OSError as e:
        raise EplabError(f"{target}: cannot write there ({e.strerror})") from None
    try:
        text = _bundle(recordings, files, tmp, replay, progress, snapshot_size)
        (tmp / "README.md").write_text(text, encoding="utf-8")
        if target.exists():
            target.rmdir()  # empty, checked above
        tmp.rename(target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


def _bundle(recordings, files, folder: Path, replay: bool, progress, snapshot_size: str | None) -> str:
    for sub in ("recordings", "figures", "snapshots"):
        (folder / sub).mkdir()
    info = provenance()
    names = ", ".join(dict.fromkeys(r.summary["recipe"] for r in recordings))
    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [f"# Review bundle: {names}", "",
             (f"Made by `eplab report` on {when} with eplab {info['eplab']} (commit {info['git_commit']}) from "
              f"{len(recordings)} recording(s). Open a recording with `eplab view recordings/FILE.rrd`; "
              "replay one with `eplab replay recordings/FILE.rrd`."), ""]  # fmt: skip
    figure_of = {}
    for group in _groups(recordings):
        stem = group[0].path.stem if len(group) == 1 else f"{group[0].summary['recipe']}_side_by_side"
        progress(f"figure {stem}")
        try:
            fig = review.figure(group)
            for kind in ("png", "pdf"):
                figures.save(fig, folder / "figures" / f"{stem}.{kind}")
            note = f"![{stem}](figures/{stem}.png)\n\n[PDF](figures/{stem}.pdf)"
        except EplabError as e:
            note = f"No figure: {e}"
        for rec in group:
            figure_of[rec.path] = note
    for rec, file in zip(recordings, files):
        shutil.copy2(file, folder / "recordings" / file.name)
        lines += [f"## {file.stem}", "", (f"Recording: [recordings/{file.name}](recordings/{file.name}). "
                                          f"It replays with `eplab replay recordings/{file.name}`; it was made by"), "",
                  f"    {rec.command or '(no command recorded)'}", "", figure_of[rec.path], ""]  # fmt: skip
        if snapshot_size is not None:
            progress(f"snapshot {file.stem}")
            try:
                review.snapshot(file, folder / "snapshots" / f"{file.stem}.png", snapshot_size)
                lines += [f"The viewer, as the recording opens: ![snapshot](snapshots/{file.stem}.png)", ""]
            except EplabError as e:
                lines += [f"No snapshot from the viewer on this machine: {e}.", ""]
        if replay:
            progress(f"replay {file.stem}")
            try:
                verdict = review.replay(file)
                said = "identical" if verdict.identical else (
                    f"{len(verdict.differences)} of {verdict.compared} series differ: " + "; ".join(
                        f"{name} by {d:.3e} at t = {at:.6g}" for name, d, at in verdict.differences))  # fmt: skip
                versions = "; ".join(f"{k} recorded {a}, now {b}" for k, (a, b) in verdict.versions_differ.items())
                lines += [f"Replayed: {said}" + (f" (versions: {versions})" if versions else "") + ".", ""]
            except EplabError as e:
                lines += [f"Not replayed: {e}.", ""]
        lines += [_demoted(rec.manifest), ""]
    lines += _comparisons(recordings, files, folder, progress)
    return "\n".join(lines)


def _comparisons(recordings, files, folder: Path, progress) -> list[str]:
    """Runs of one recipe overlaid in one recording, and how their series differ."""
    by_recipe: dict[str, list[Path]] = {}
    for rec, file in zip(recordings, files):
        by_recipe.setdefault(rec.summary["recipe"], []).append(file)
    lines = []
    for recipe, group in by_recipe.items():
        if len(group) < 2:
            continue
        progress(f"comparison of the {recipe} runs")
        path, differences, differ = review.compare(group, folder / "recordings" / f"compare_{recipe}.rrd")
        lines += [f"## Comparison of the {recipe} runs", "",
                  f"Overlaid in [recordings/{path.name}](recordings/{path.name}). Their parameters differ in: "
                  + ("; ".join(f"{k} = {' vs '.join(map(str, v))}" for k, v in differ.items()) or "nothing") + ".",
                  "", "| series | run | max \\|difference\\| | at t |", "|---|---|---|---|"]  # fmt: skip
        lines += [f"| {d.series} | {d.run} | {d.max_abs:.3e} | {d.at_t:.6g}{' (interpolated)' if d.interpolated else ''} |"
                  for d in differences]  # fmt: skip
        lines.append("")
    return lines
