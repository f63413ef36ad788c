"""Perception "inpaint", the paper's method: mask what may hide road, fill it, segment the
fill."""

from __future__ import annotations

from typing import Any

import numpy as np

from skyroute.pipeline.modes.registry import register_perception
from skyroute.pipeline.modes.stage import ModeResult, Stage, mask_pass, segment

__all__ = ["describe_inpaint", "perceive_inpaint"]


def describe_inpaint(perception: Any) -> str:
    """The viewer's line for an inpainted perception."""
    share = f"{100 * float(np.mean(perception.mask)):.1f}% of pixels"
    return (f"inpainted with {perception.inpainter} over the {perception.masker} mask "
            f"({share})")


@register_perception("inpaint", ("segmenter", "inpainter"), mask_name="inpainting mask",
                     describe=describe_inpaint)
def perceive_inpaint(st: Stage) -> ModeResult:
    """An automated mask from a few-sample segmentation (or the hand-drawn one given as
    `masker`), the inpainter's fill of it, and the segmentation of the fill."""
    from skyroute.occlusion import auto_mask, check_inputs, inpaint  # lazy: cv2

    photo_ood = None
    if isinstance(st.masker, str):
        st.say("segmenting for the mask")
        pre = st.timed("segment_for_mask", lambda: mask_pass(
            st.models.segmenter, st.image, samples=st.samples, seed=st.seed,
            resolution=st.resolution, offset=st.offset, nadir=st.nadir))
        photo_ood = pre.ood
        mask = st.timed("mask", lambda: auto_mask(
            pre.mean_probs, kernel=st.kernel, camera=st.camera,
            trees="trees" in st.masker, vehicles="vehicles" in st.masker))
        masker_name = st.masker
    else:
        mask = st.timed("mask", lambda: check_inputs(st.image, st.masker)[1])
        masker_name = "manual"
    inpainted = st.image
    if mask.any():
        st.say(f"inpainting {100 * mask.mean():.1f}% of the image ({st.inpainter})")
        inpainted = st.timed("inpaint", lambda: inpaint(
            st.image, mask, st.inpainter, seed=st.seed, inpainter=st.models.inpainter))
    return ModeResult(prediction=segment(st, inpainted), mask=mask, inpainted=inpainted,
                      masker=masker_name, photo_ood=photo_ood)
