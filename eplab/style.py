"""Colours and views shared by the layers that draw (recordings and figures): a method keeps its
colour everywhere, neighbouring orbits get well-separated hues."""

from __future__ import annotations

import colorsys

# a method's colour in every recording; the rest of the methods take the remaining tab20 hues
COLOURS = {
    "si": (31, 119, 180),
    "rk78": (44, 160, 44),
    "rk4": (255, 127, 14),
    "strang": (148, 103, 189),
    "dop853": (214, 39, 40),
}
FALLBACK = ((140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207), (174, 199, 232),
            (255, 187, 120), (152, 223, 138), (255, 152, 150), (197, 176, 213), (196, 156, 148), (247, 182, 210),
            (199, 199, 199), (219, 219, 141), (158, 218, 229))  # fmt: skip


ELLIPTIC, HYPERBOLIC, GREY = (44, 160, 44), (214, 39, 40), (150, 150, 150)  # periodic points, separatrices
CHAOTIC = (255, 127, 14)  # points whose MEGNO <Y> exceeds the threshold
TRACE_VIEW = (-4.0, 6.0)  # a continuation's tr DP^q panel: the bifurcations at 2 and -2 in view


def colour(method: str, index: int) -> tuple[int, int, int]:
    return COLOURS.get(method, FALLBACK[index % len(FALLBACK)])


def orbit_colour(k: int) -> tuple[int, int, int]:
    """Well-separated hues for neighbouring orbits (golden-angle steps around the wheel)."""
    r, g, b = colorsys.hsv_to_rgb((k * 0.618034) % 1.0, 0.75, 0.95)
    return int(255 * r), int(255 * g), int(255 * b)
