"""The comparison figure of docs/occlusion.md: one scene, its hole, every inpainter."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from skyroute.classes import colorize
from skyroute.occlusion.api import INPAINTERS, inpaint
from skyroute.occlusion.evaluate import hidden_ground
from skyroute.occlusion.masks import auto_mask


def inpaint_figure(
    scene: Any,
    methods: Sequence[str],
    path: str | os.PathLike,
    *,
    inpainter: Any = None,
    segmenter: Any = None,
    mask_source: str = "true",
    seed: int = 0,
) -> None:
    """Row 1: input, hole, each method's fill, orthographic truth; row 2: segmentations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    image = np.asarray(scene.image)
    hole = hidden_ground(scene) if mask_source == "true" else auto_mask(
        scene.labels, camera=scene.camera, trees=True, vehicles=True)
    shown = np.where(hole[..., None], (0.5 * image + [127, 0, 0]).astype(np.uint8), image)
    panels = [("input + hole", shown)]
    for m in methods:
        if m in INPAINTERS:
            panels.append((m, inpaint(image, hole, m, seed=seed, inpainter=inpainter)))
    panels.append(("orthographic truth", np.asarray(scene.ortho_image)))
    rows = 2 if segmenter is not None else 1
    fig, axes = plt.subplots(rows, len(panels), figsize=(2.4 * len(panels), 2.6 * rows),
                             squeeze=False)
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
    fig.savefig(path, dpi=80)
    plt.close(fig)
