"""The figures of docs/occlusion.md: one scene's masks against the truth, and its inpaintings."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from skyroute.classes import colorize
from skyroute.occlusion.api import INPAINTERS, inpaint
from skyroute.occlusion.evaluate import NAVIGABLE, hidden_ground
from skyroute.occlusion.masks import auto_mask
from skyroute.viz.canvas import new_figure, png_bytes
from skyroute.viz.pictures import grid_picture, overlay_mask

HIT, FALSE, MISSED = (40, 200, 60), (230, 40, 40), (250, 210, 0)


def mask_tile(image: np.ndarray, mask: np.ndarray, scene: Any) -> np.ndarray:
    """The photo tinted where a mask is right (green: over hidden ground), wrong (red:
    over ground that is not hidden) and where it misses hidden road (yellow)."""
    hidden = hidden_ground(scene)
    road = hidden & NAVIGABLE[np.asarray(scene.ground_labels)]
    out = overlay_mask(image, mask & hidden, HIT)
    out = overlay_mask(out, mask & ~hidden, FALSE)
    return overlay_mask(out, road & ~mask, MISSED)


def mask_figure(scene: Any, masks: dict[str, np.ndarray]) -> np.ndarray:
    """One tile per mask (`mask_tile`) beside the photo, as one RGB picture."""
    image = np.asarray(scene.image)
    tiles = [("photo", image)] + [(name, mask_tile(image, m, scene)) for name, m in masks.items()]
    return grid_picture(tiles, columns=len(tiles), tile_side=320)


def inpaint_figure(
    scene: Any,
    methods: Sequence[str],
    *,
    inpainter: Any = None,
    segmenter: Any = None,
    mask_source: str = "true",
    seed: int = 0,
) -> bytes:
    """Row 1: input, hole, each method's fill, orthographic truth; row 2: segmentations
    (PNG bytes).

    `mask_source="auto"` builds the hole as `evaluate_inpainters` does: from the
    segmenter's probabilities when there is a segmenter, else from the true labels.
    """
    image = np.asarray(scene.image)
    if mask_source == "true":
        hole = hidden_ground(scene)
    else:
        source = (scene.labels if segmenter is None
                  else segmenter.predict(image, samples=8, seed=seed).mean_probs)
        hole = auto_mask(source, camera=scene.camera, trees=True, vehicles=True)
    shown = np.where(hole[..., None], (0.5 * image + [127, 0, 0]).astype(np.uint8), image)
    panels = [("input + hole", shown)]
    for m in methods:
        if m in INPAINTERS:
            panels.append((m, inpaint(image, hole, m, seed=seed, inpainter=inpainter)))
    panels.append(("orthographic truth", np.asarray(scene.ortho_image)))
    rows = 2 if segmenter is not None else 1
    fig = new_figure(2.4 * len(panels), 2.6 * rows)
    axes = fig.subplots(rows, len(panels), squeeze=False)
    for j, (title, img) in enumerate(panels):
        axes[0, j].imshow(img)
        axes[0, j].set_title(title, fontsize=9)
        if segmenter is not None:
            labels = (np.asarray(scene.ground_labels) if j == len(panels) - 1
                      else segmenter.predict(img, samples=4, seed=seed).labels)
            axes[1, j].imshow(colorize(labels))
            axes[1, j].set_title("ground labels" if j == len(panels) - 1 else "segmentation",
                                 fontsize=8)
    for ax in axes.ravel():
        ax.set_axis_off()
    fig.tight_layout()
    return png_bytes(fig, 80)
