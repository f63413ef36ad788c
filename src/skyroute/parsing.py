"""Text to checked values: the numbers and pairs of command-line options and HTTP queries.

Each parser raises a `SkyrouteError` whose message names the option and what is wrong, so
that the command line and the viewer's API report a mistake in one line.
"""

from __future__ import annotations

import math

from skyroute.errors import SkyrouteError
from skyroute.limits import check_range


def parse_pair(text: str, what: str, *, integers: bool = True, form: str | None = None
               ) -> tuple:
    """`"R,C"` → `(R, C)`; one clear line when it is not two numbers."""
    parts = [p.strip() for p in str(text).replace(";", ",").split(",")]
    if len(parts) != 2 or not all(parts):
        form = form or ("row,col" if integers else "x,y")
        raise SkyrouteError(f"{what} must be {form}, e.g. 120,45; got {text!r}")
    try:
        if integers:
            return int(parts[0]), int(parts[1])
        vals = float(parts[0]), float(parts[1])
    except ValueError:
        kind = "whole numbers (pixels)" if integers else "numbers"
        raise SkyrouteError(f"{what} must be two {kind}, got {text!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise SkyrouteError(f"{what} must be finite numbers, got {text!r}")
    return vals



def parse_number(text: str | None, what: str, *, minimum: float | None = None,
                 integer: bool = False, positive: bool = False, maximum: float | None = None):
    """A number option as int/float, checked; `None` stays `None`."""
    if text is None:
        return None
    try:
        value = int(text) if integer else float(text)
    except (TypeError, ValueError):
        kind = "a whole number" if integer else "a number"
        raise SkyrouteError(f"{what} must be {kind}, got {text!r}") from None
    return check_range(value, what, 0 if positive else minimum, maximum, integer=integer,
                       above=positive)


def map_cell(frame, xy: tuple[float, float], shape: tuple[int, int], what: str
             ) -> tuple[int, int]:
    """The `(row, col)` of the raster pixel holding map point `xy`; an error off the raster."""
    cell = frame.xy_to_cell(*xy)
    h, w = shape
    if not (0 <= cell[0] < h and 0 <= cell[1] < w):
        raise SkyrouteError(f"{what} {xy[0]:g},{xy[1]:g} is outside the raster "
                            f"(it falls on pixel row {cell[0]}, col {cell[1]} of {h}x{w})")
    return cell

