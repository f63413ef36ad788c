"""The render figure: perspective image and labels, ortho image, ground labels, occlusion."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from skyroute.classes import CLASSES, colorize
from skyroute.viz.canvas import new_figure, png_bytes


def styles_figure(scenes: Mapping[str, Any], dpi: int = 100) -> bytes:
    """One scene per style (`{style: scene}`, the same seed): photo above, perspective
    labels below (PNG bytes)."""
    from matplotlib.patches import Patch

    fig = new_figure(4.2 * len(scenes), 8.9, dpi=dpi)
    axes = fig.subplots(2, len(scenes), squeeze=False)
    for k, (style, scene) in enumerate(scenes.items()):
        for ax, img in zip(axes[:, k], (scene.image, colorize(scene.labels)), strict=True):
            ax.imshow(img, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
        axes[0, k].set_title(f"--style {style}", fontsize=11)
    first = next(iter(scenes.values()))
    fig.suptitle(f"seed {first.seed}, {first.image.shape[0]}² px: the same seed in each style "
                 "(photo, perspective labels)", fontsize=11)
    handles = [Patch(facecolor=np.array(c.colour) / 255, edgecolor="0.3", label=c.name)
               for c in CLASSES]
    fig.legend(handles=handles, loc="lower center", ncol=len(CLASSES), fontsize=9,
               frameon=False)
    fig.tight_layout(rect=(0, 0.04, 1, 0.96))
    return png_bytes(fig)


def render_figure(scene, dpi: int = 110) -> bytes:
    """The paper's Fig. 4 with exact ground truth, five panels side by side, as PNG bytes."""
    from matplotlib.patches import Patch

    road = np.isin(scene.ground_labels, [0, 1])
    hidden_road = float((scene.occluded & road).sum() / max(1, road.sum()))
    occ = np.zeros(scene.occluded.shape + (3,), np.uint8)
    occ[scene.occluded] = (255, 255, 255)
    occ[scene.hidden_ground & road] = (255, 80, 40)
    panels = [
        (scene.image, "perspective image (input)"),
        (colorize(scene.labels), "perspective labels"),
        (scene.ortho_image, "orthographic image"),
        (colorize(scene.ground_labels), "ground labels (truth under everything)"),
        (occ, f"occluded (orange: hidden road, {100 * hidden_road:.1f}% of road)"),
    ]
    fig = new_figure(20, 4.6)
    axes = fig.subplots(1, 5)
    for ax, (img, title) in zip(axes, panels, strict=True):
        ax.imshow(img, interpolation="nearest")
        ax.set_title(title, fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
    cam = scene.camera
    fig.suptitle(
        f"seed {scene.seed} ({scene.style}): {cam.size}² px, altitude {cam.altitude_m:.0f} m, "
        f"fov {cam.fov_deg:.1f}°, {cam.metres_per_pixel:.2f} m/px, "
        f"tallest {float(scene.heights.max()):.1f} m", fontsize=11)
    handles = [Patch(facecolor=np.array(c.colour) / 255, edgecolor="0.3", label=c.name)
               for c in CLASSES]
    fig.legend(handles=handles, loc="lower center", ncol=len(CLASSES), fontsize=9,
               frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    return png_bytes(fig, dpi)
