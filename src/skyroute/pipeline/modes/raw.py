"""Perception "raw", the paper's baseline: segment the photo as it is."""

from __future__ import annotations

import numpy as np

from skyroute.pipeline.modes.registry import register_perception
from skyroute.pipeline.modes.stage import ModeResult, Stage, segment

__all__ = ["perceive_raw"]


@register_perception("raw", ("segmenter",),
                     describe=lambda _perception: "raw photo, no inpainting")
def perceive_raw(st: Stage) -> ModeResult:
    """The segmenter's `samples`-sample prediction of the photo; no mask."""
    pred = segment(st, st.image)
    return ModeResult(prediction=pred, mask=np.zeros(st.image.shape[:2], bool),
                      inpainted=st.image, photo_ood=pred.ood)
