"""Pictures of simulated drives (`skyroute.experiments.drive`): the photo with the blind
plan, the route the robot drove, and where it replanned. Pure: arrays in, `uint8` RGB out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from skyroute.viz.pictures import draw_points, draw_routes, grid_picture

PLANNED = (0, 130, 200)  # blue: the blind plan on the photo's map
DRIVEN = (230, 25, 75)  # red: what the robot drove
REPLAN = (255, 225, 25)  # yellow: where it replanned


def drive_picture(image: np.ndarray, drives: Sequence[Any]) -> np.ndarray:
    """The image with each drive's blind plan (blue), driven route (red) and replanning
    points (yellow dots).

    Examples
    --------
    >>> from skyroute.experiments.drive import Drive
    >>> cells = np.array([[2, c] for c in range(10)])
    >>> d = Drive(planned=cells, cells=cells, replan_cells=np.array([[2, 5]]))
    >>> drive_picture(np.zeros((5, 12, 3), np.uint8), [d]).shape
    (5, 12, 3)
    """
    h, w = image.shape[:2]
    lw = max(2, round(max(h, w) / 170))
    out = draw_routes(image, [d.planned for d in drives], [PLANNED], width=max(1, lw - 1),
                      markers=False)
    out = draw_routes(out, [d.cells for d in drives], [DRIVEN], width=lw)
    img = Image.fromarray(out)
    draw = ImageDraw.Draw(img)
    rad = lw + 1
    for d in drives:
        for r, c in np.asarray(d.replan_cells).reshape(-1, 2):
            x, y = float(c) + 0.5, float(r) + 0.5
            draw.ellipse((x - rad, y - rad, x + rad, y + rad), fill=REPLAN,
                         outline=(20, 20, 20), width=1)
    return np.asarray(img, dtype=np.uint8)


def scene_drives_figure(image: np.ndarray, points: Sequence[tuple[int, int]],
                        drives: Mapping[str, Sequence[Any]],
                        titles: Mapping[str, str] | None = None) -> np.ndarray:
    """One scene's figure: the photo with the route end points, then one tile per entry
    of `drives` (e.g. a perception and risk setting) with its drives drawn on the photo.

    Examples
    --------
    >>> from skyroute.experiments.drive import Drive
    >>> cells = np.array([[2, c] for c in range(10)])
    >>> d = Drive(planned=cells, cells=cells, replan_cells=np.zeros((0, 2), int))
    >>> pic = scene_drives_figure(np.zeros((16, 16, 3), np.uint8), [(2, 0)], {"raw": [d]})
    >>> pic.ndim, pic.dtype
    (3, dtype('uint8'))
    """
    titles = dict(titles or {})
    tiles = [("photo; blue: blind plan, red: driven, yellow: replans",
              draw_points(np.asarray(image), points))]
    for name, ds in drives.items():
        tiles.append((titles.get(name, name), drive_picture(np.asarray(image), ds)))
    return grid_picture(tiles, columns=3)

