"""Classical inpainters, the paper's baselines: mean colour, a road patch, OpenCV's two.

Each takes a checked `uint8 (H,W,3)` image and a bool `(H,W)` hole (True = fill) with
at least one visible pixel, and returns a new image; pixels outside the hole are kept.
"""

from __future__ import annotations

import cv2
import numpy as np

from skyroute.classes import id_of

#: Asphalt grey used when no road pixel can be seen to take a colour or a patch from.
ASPHALT_RGB = (96, 96, 100)


def _road_pixels(image: np.ndarray, mask: np.ndarray, labels: np.ndarray | None) -> np.ndarray:
    """Visible pixels that show road: by label when labels are given, else asphalt-like ones.

    Without labels, "road-like" means low saturation and mid brightness, the look of asphalt.
    """
    visible = ~mask
    if labels is not None:
        road = visible & np.isin(labels, (id_of("road"),))
    else:
        hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
        road = visible & (hsv[..., 1] < 40) & (hsv[..., 2] > 50) & (hsv[..., 2] < 160)
    return road


def mean_fill(image: np.ndarray, mask: np.ndarray, labels: np.ndarray | None = None) -> np.ndarray:
    """Fill the hole with the mean colour of the visible road (the paper's mean-replacement)."""
    road = _road_pixels(image, mask, labels)
    colour = image[road].mean(axis=0) if road.any() else np.array(ASPHALT_RGB, float)
    out = image.copy()
    out[mask] = np.round(colour).astype(np.uint8)
    return out


def _largest_square(inside: np.ndarray) -> tuple[int, int, int]:
    """(row, col, side) of the largest all-True square in a bool map (dynamic programming)."""
    h, w = inside.shape
    side = np.zeros((h + 1, w + 1), np.int32)
    best = (0, 0, 0)
    for r in range(h):
        row = inside[r]
        prev, cur = side[r], side[r + 1]
        for c in np.flatnonzero(row):
            cur[c + 1] = 1 + min(prev[c], prev[c + 1], cur[c])
            if cur[c + 1] > best[2]:
                best = (r - cur[c + 1] + 1, c - cur[c + 1] + 1, int(cur[c + 1]))
    return best


def patch_fill(
    image: np.ndarray,
    mask: np.ndarray,
    labels: np.ndarray | None = None,
    *,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Tile a road-like patch over the hole (the paper's patch-replacement).

    The patch is the largest square of visible road (searched on a 4x-reduced map for
    speed); with none at least 4 px wide, a synthetic asphalt patch with mild noise is used.
    Everything under the hole becomes road: this over-inpaints by design, as in the paper.
    """
    road = _road_pixels(image, mask, labels)
    step = 4
    small = road[: road.shape[0] // step * step, : road.shape[1] // step * step]
    small = small.reshape(small.shape[0] // step, step, small.shape[1] // step, step).all((1, 3))
    r, c, side = _largest_square(small) if small.size else (0, 0, 0)
    if side >= 1:
        r, c, s = r * step, c * step, side * step
        patch = image[r : r + s, c : c + s]
    else:
        rng = rng if rng is not None else np.random.default_rng(0)
        noise = rng.normal(0, 6, size=(32, 32, 1))
        patch = np.clip(np.array(ASPHALT_RGB, float) + noise, 0, 255).astype(np.uint8)
    h, w = mask.shape
    reps = (-(-h // patch.shape[0]), -(-w // patch.shape[1]), 1)
    tiled = np.tile(patch, reps)[:h, :w]
    out = image.copy()
    out[mask] = tiled[mask]
    return out


def opencv_fill(image: np.ndarray, mask: np.ndarray, *, flags: int, radius: int = 5) -> np.ndarray:
    """OpenCV's diffusion inpainting (`cv2.INPAINT_NS` Navier-Stokes or `cv2.INPAINT_TELEA`)."""
    out = cv2.inpaint(image, mask.astype(np.uint8), radius, flags)
    out[~mask] = image[~mask]
    return out
