"""The one check of a grid cell: a `(row, col)` pair of whole numbers inside a grid.

The planner checks its start, goal and observed cells with it, and the pipeline, the CLI
and the viewer check a route's ends with it, so a cell is refused in the same words
wherever it comes from.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from skyroute.errors import SkyrouteError

__all__ = ["check_cell", "check_cells"]


def check_cell(cell: Sequence[int], shape: tuple[int, int], what: str,
               of: str = "image") -> tuple[int, int]:
    """`(row, col)` as ints inside a grid of `shape`, else a `SkyrouteError` saying where.

    Booleans, non-whole numbers and infinities are refused; `of` names the grid in the
    message ("image", "cost map").

    Examples
    --------
    >>> check_cell((3, 4.0), (8, 8), "start")
    (3, 4)
    >>> check_cell((9, 0), (8, 8), "goal")
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: goal (9, 0) is outside the image: rows 0..7, columns 0..7
    """
    if (type(cell) is tuple and len(cell) == 2
            and all(type(x) is int or isinstance(x, np.integer) for x in cell)):
        r, c = int(cell[0]), int(cell[1])  # fast path for the common case
        if 0 <= r < shape[0] and 0 <= c < shape[1]:
            return r, c
    try:
        r, c = (int(v) for v in cell)
        if any(isinstance(v, bool | np.bool_) or float(v) != int(v) for v in cell):
            raise ValueError
    except (TypeError, ValueError, OverflowError):  # OverflowError: int(inf)
        raise SkyrouteError(f"{what} must be a (row, col) pair of integers, got {cell!r}") from None
    h, w = shape
    if not (0 <= r < h and 0 <= c < w):
        raise SkyrouteError(
            f"{what} ({r}, {c}) is outside the {of}: rows 0..{h - 1}, columns 0..{w - 1}")
    return r, c


def check_cells(cells, shape: tuple[int, int], what: str, of: str = "image") -> np.ndarray:
    """An `(N, 2)` int64 array of cells, each checked by `check_cell`; one `(2,)` cell is
    taken as `N = 1`.

    Examples
    --------
    >>> check_cells([[0, 1], [2, 3]], (4, 4), "goals").tolist()
    [[0, 1], [2, 3]]
    """
    arr = np.asarray(cells)
    if arr.ndim == 1 and arr.shape == (2,):
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise SkyrouteError(f"{what} must be a (N, 2) array of (row, col), got shape {arr.shape}")
    return np.array([check_cell(tuple(p.tolist()), shape, what, of) for p in arr],
                    dtype=np.int64).reshape(-1, 2)
