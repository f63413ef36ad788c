"""The figures of docs/occlusion.md: one scene's masks against the truth, and its inpaintings."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from skyroute.classes import colorize, navigable
from skyroute.ground import hidden_ground
from skyroute.viz.canvas import new_figure, png_bytes
from skyroute.viz.pictures import grid_picture, overlay_mask

HIT, FALSE, MISSED = (40, 200, 60), (230, 40, 40), (250, 210, 0)


def mask_tile(image: np.ndarray, mask: np.ndarray, scene: Any) -> np.ndarray:
    """The photo tinted where a mask is right (green: over hidden ground), wrong (red:
    over ground that is not hidden) and where it misses hidden road (yellow).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> scene = SimpleNamespace(occluded=np.ones((4, 4), bool),
    ...                         ground_labels=np.zeros((4, 4), np.uint8))
    >>> tile = mask_tile(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), bool), scene)
    >>> int(np.argmax(tile[0, 0])) == int(np.argmax(HIT))  # right: tinted green
    True
    """
    hidden = hidden_ground(scene.occluded, scene.ground_labels)
    road = hidden & navigable()[np.asarray(scene.ground_labels)]
    out = overlay_mask(image, mask & hidden, HIT)
    out = overlay_mask(out, mask & ~hidden, FALSE)
    return overlay_mask(out, road & ~mask, MISSED)


def mask_figure(scene: Any, masks: dict[str, np.ndarray]) -> np.ndarray:
    """One tile per mask (`mask_tile`) beside the photo, as one RGB picture.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> scene = SimpleNamespace(image=np.zeros((4, 4, 3), np.uint8),
    ...                         occluded=np.ones((4, 4), bool),
    ...                         ground_labels=np.zeros((4, 4), np.uint8))
    >>> mask_figure(scene, {"mask": np.ones((4, 4), bool)}).dtype
    dtype('uint8')
    """
    image = np.asarray(scene.image)
    tiles = [("photo", image)] + [(name, mask_tile(image, m, scene)) for name, m in masks.items()]
    return grid_picture(tiles, columns=len(tiles), tile_side=320)


def inpaint_figure(panels: Sequence[tuple[str, np.ndarray]],
                   labels: Sequence[np.ndarray] | None = None) -> bytes:
    """Row 1: the titled pictures (input with its hole, each method's fill, the
    orthographic truth); row 2, when given, the label map under each (the last one the
    ground labels): PNG bytes. `experiments.occlusion.inpaint_panels` makes both.

    Examples
    --------
    >>> img = np.zeros((8, 8, 3), np.uint8)
    >>> inpaint_figure([("a", img), ("b", img)])[:4]
    b'\\x89PNG'
    """
    rows = 2 if labels is not None else 1
    fig = new_figure(2.4 * len(panels), 2.6 * rows)
    axes = fig.subplots(rows, len(panels), squeeze=False)
    for j, (title, img) in enumerate(panels):
        axes[0, j].imshow(img)
        axes[0, j].set_title(title, fontsize=9)
        if labels is not None:
            axes[1, j].imshow(colorize(labels[j]))
            axes[1, j].set_title("ground labels" if j == len(panels) - 1 else "segmentation",
                                 fontsize=8)
    for ax in axes.ravel():
        ax.set_axis_off()
    fig.tight_layout()
    return png_bytes(fig, 80)
