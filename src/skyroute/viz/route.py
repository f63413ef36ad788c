"""The two pictures of a planned route: route.png (the route on the photo) and panels.png
(every stage side by side, the paper's Fig. 2), as PNG bytes."""

from __future__ import annotations

from collections.abc import Collection
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from skyroute.io.images import encode_png
from skyroute.viz.pictures import panels_picture, route_picture

PICTURES = ("route.png", "panels.png")


def panels_title(result: Any) -> str:
    """panels.png's title: perception, risk measure and lambda, start and goal."""
    perception = result.perception
    fill = f" ({perception.inpainter})" if perception.inpainter != "none" else ""
    if getattr(perception, "chosen_by", None):  # a deciding mode ran this one
        fill += f" ({perception.asked}'s choice)"
    risk = ("risk cvar (lambda not used)" if result.risk == "cvar" else
            f"risk {result.risk}, lambda = {result.lam:g}")
    (r0, c0), (r1, c1) = result.start, result.goal
    return (f"perception {perception.perception}{fill}, {risk}, {perception.samples} MC "
            f"samples; start row,col {r0},{c0} (x,y {c0},{r0}), goal row,col {r1},{c1} "
            f"(x,y {c1},{r1})")


def route_pictures(result: Any, names: Collection[str] = PICTURES) -> dict[str, bytes]:
    """The pictures of `result` (a `RouteResult`) that `names` asks for, as PNG bytes.

    route.png is compressed on a thread while panels.png is drawn (zlib releases the GIL):
    the two encodings are a tenth of `skyroute plan`'s 3 s on a 512² photo."""
    perception = result.perception
    cells = np.asarray(result.path.cells)
    with ThreadPoolExecutor(max_workers=1) as pool:
        route = (pool.submit(encode_png, route_picture(perception.image, cells))
                 if "route.png" in names else None)
        out = {"panels.png": encode_png(_panels(result, cells))} if "panels.png" in names else {}
        if route is not None:
            out = {"route.png": route.result(), **out}
    return out


def _panels(result: Any, cells: np.ndarray) -> np.ndarray:
    """panels.png's picture of `result`, its route `cells` drawn."""
    perception, pred = result.perception, result.prediction
    suffix = f" ({perception.inpainter})" if perception.inpainter != "none" else ""
    ood = getattr(perception, "ood", None)
    return panels_picture(
        perception.image, perception.mask, perception.inpainted, pred.labels,
        pred.uncertainty, result.cost, cells, title_suffix=suffix,
        mode=perception.perception, visible_labels=getattr(perception.visible, "labels", None),
        title=panels_title(result), warning=ood.headline() if ood is not None else None)
