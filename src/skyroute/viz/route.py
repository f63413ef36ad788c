"""The two pictures of a planned route: route.png (the route on the photo) and panels.png
(every stage side by side, the paper's Fig. 2), as PNG bytes."""

from __future__ import annotations

from collections.abc import Collection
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
    """The pictures of `result` (a `RouteResult`) that `names` asks for, as PNG bytes."""
    perception = result.perception
    cells = np.asarray(result.path.cells)
    out: dict[str, bytes] = {}
    if "route.png" in names:
        out["route.png"] = encode_png(route_picture(perception.image, cells))
    if "panels.png" in names:
        pred = result.prediction
        suffix = f" ({perception.inpainter})" if perception.inpainter != "none" else ""
        ood = getattr(perception, "ood", None)
        out["panels.png"] = encode_png(panels_picture(
            perception.image, perception.mask, perception.inpainted, pred.labels,
            pred.uncertainty, result.cost, cells, title_suffix=suffix,
            mode=perception.perception, visible_labels=getattr(perception.visible, "labels", None),
            title=panels_title(result), warning=ood.headline() if ood is not None else None))
    return out
