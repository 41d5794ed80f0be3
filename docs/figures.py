"""Draw the documentation's figures again, each from a fresh run: `python docs/figures.py NAME ...`.

With no NAME it lists them, with the time each takes on a 2-core machine. Every figure is the
study's own `eplab figure` (or, for energy-drift.png, the viewer's snapshot) of recordings made
here, in a temporary folder, by the same calls as the command line's.
"""

import sys
import tempfile
from pathlib import Path

import eplab
from eplab import figures, review

DOCS = Path(__file__).resolve().parent
DEEP_EPS = [0.0301974, 0.0497871, 0.0820850, 0.1224564]  # e^-3.5 .. e^-2.1: the deep table's fit


def recorded(folder: Path, recipe: str, **overrides) -> Path:
    print(f"running {recipe} {overrides or ''}", flush=True)
    return eplab.run(recipe, **overrides).save(folder)


def drawn(target: str, *paths: Path) -> None:
    figures.save(review.figure([review.read(p) for p in paths]), DOCS / target)
    print(f"wrote docs/{target}", flush=True)


FIGURES = {  # name -> (what it takes, how it is made)
    "fig3-energy-drift.png": ("2 runs, a minute", lambda d: drawn(
        "fig3-energy-drift.png", recorded(d, "energy-drift"), recorded(d, "energy-drift", dt=0.05))),
    "energy-drift.png": ("a run and the viewer, a minute", lambda d: review.snapshot(
        recorded(d, "energy-drift"), DOCS / "energy-drift.png")),
    "fig4-section-4-1.png": ("seconds", lambda d: drawn("fig4-section-4-1.png", recorded(d, "section-4-1"))),
    "fig5-section-3-1.png": ("a minute", lambda d: drawn("fig5-section-3-1.png", recorded(d, "section-3-1"))),
    "work-precision.png": ("seconds", lambda d: drawn("work-precision.png", recorded(d, "work-precision"))),
    "chaos-map.png": ("a minute", lambda d: drawn("chaos-map.png", recorded(d, "chaos-map"))),
    "continuation.png": ("2 minutes", lambda d: drawn("continuation.png", recorded(d, "continuation"))),
    "deps-fit.png": ("5 minutes", lambda d: drawn("deps-fit.png", recorded(d, "deps-fit"))),
    "deps-fit-deep.png": ("20 minutes", lambda d: drawn("deps-fit-deep.png",
                                                        recorded(d, "deps-fit-deep", eps=DEEP_EPS))),
    "deps-law.png": ("45 minutes", lambda d: drawn("deps-law.png", recorded(d, "deps-law"))),
}


def main(names: list[str]) -> int:
    unknown = [n for n in names if n not in FIGURES]
    if unknown or not names:
        print(f"unknown figure {unknown[0]!r}" if unknown else "python docs/figures.py NAME ...", file=sys.stderr)
        for name, (cost, _) in FIGURES.items():
            print(f"  {name:<24} {cost}", file=sys.stderr)
        return 2 if unknown else 0
    with tempfile.TemporaryDirectory() as folder:
        for name in names:
            FIGURES[name][1](Path(folder))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
