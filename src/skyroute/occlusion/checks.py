"""The inputs every inpainter takes: an RGB image and a hole mask, checked once."""

from __future__ import annotations

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.io.images import check_image_array


def check_inputs(image: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate an RGB image and a hole mask; return them as `uint8 (H,W,3)` and bool.

    The mask may be bool or integers holding only 0/1 (or 0/255, as a PNG would). Anything
    else (floats, other values, other sizes) is refused: guessing would fill wrong pixels.

    Examples
    --------
    >>> image, mask = check_inputs(np.zeros((4, 6, 3), np.uint8), np.full((4, 6), 255))
    >>> mask.dtype, bool(mask.all())
    (dtype('bool'), True)
    >>> check_inputs(np.zeros((4, 6, 3), np.uint8), np.zeros((6, 4), bool))
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: mask is 4x6 pixels but the image is 6x4
    """
    image = check_image_array(np.asarray(image), min_side=1)
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise SkyrouteError(f"mask must have shape (H,W), got {mask.shape}")
    if mask.shape != image.shape[:2]:
        raise SkyrouteError(
            f"mask is {mask.shape[1]}x{mask.shape[0]} pixels but the image is "
            f"{image.shape[1]}x{image.shape[0]}"
        )
    if mask.dtype != bool:
        if not np.issubdtype(mask.dtype, np.integer):
            raise SkyrouteError(f"mask must be bool (or 0/1 integers), got dtype {mask.dtype}")
        values = np.unique(mask)
        if not (set(values.tolist()) <= {0, 1} or set(values.tolist()) <= {0, 255}):
            raise SkyrouteError(f"integer mask must hold only 0 and 1 (or 0 and 255): {values[:5]}")
        mask = mask > 0
    return image, mask
