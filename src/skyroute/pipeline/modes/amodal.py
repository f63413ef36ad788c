"""Perception "amodal", skyroute's own: one network labels the ground under everything;
what the camera sees beside it gives the hidden-ground estimate."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from skyroute.classes import NUM_CLASSES
from skyroute.perception import ood
from skyroute.perception.prediction import fill_classes
from skyroute.pipeline.modes.registry import register_perception
from skyroute.pipeline.modes.stage import ModeResult, Stage, visible_pass

__all__ = ["amodal_beside", "amodal_learnt", "describe_amodal", "perceive_amodal",
           "trained_classes"]


def describe_amodal(perception: Any) -> str:
    """The viewer's line for an amodal perception."""
    share = f"{100 * float(np.mean(perception.mask)):.1f}% of pixels"
    return f"amodal: the ground under everything; hidden-ground estimate {share}"


@register_perception("amodal", ("amodal", "segmenter"), mask_name="hidden-ground estimate",
                     max_mask=ood.MAX_HIDDEN_FRACTION, describe=describe_amodal)
def perceive_amodal(st: Stage) -> ModeResult:
    """The ground under everything from one network, and what the camera sees from its
    second head (a few segmenter samples for a network without one): where the two differ
    is the hidden-ground estimate. The segmenter's few samples, tile by tile, also score
    the photo (out of domain?) and give the classes the amodal network never learnt."""
    visible = visible_pass(st)
    return amodal_beside(st, visible, visible.ood)


def amodal_beside(st: Stage, segmenter_view: Any, photo_ood: Any) -> ModeResult:
    """The amodal network's ground, and what the camera sees beside it: the network's own
    visible head, else the segmenter's few samples (`segmenter_view`); `photo_ood` is the
    segmenter's out-of-domain score of the photo."""
    amodal = st.models.amodal
    st.say(f"segmenting the ground under the occluders ({st.samples} MC samples)")
    pred = st.timed("segment", lambda: amodal.predict(
        st.image, samples=st.samples, seed=st.seed, keep_samples=st.keep_samples,
        **st.options(amodal)))
    seen = segmenter_view
    own = getattr(pred, "visible", None)  # a stand-in's prediction may have no such field
    if own is not None:  # the same network's view of the photo
        seen = replace(own, ood=photo_ood)
        pred = replace(pred, visible=None)
    known = amodal_learnt(st)
    if known is not None:
        # an amodal network from an older class table: water and bare ground are flat
        # ground the camera sees, so the segmenter's word on them stands
        pred = fill_classes(pred, segmenter_view, known)
        if seen is not segmenter_view:
            seen = fill_classes(seen, segmenter_view, known)
    return ModeResult(prediction=pred, mask=pred.labels != seen.labels, inpainted=st.image,
                      visible=seen, photo_ood=photo_ood)


def amodal_learnt(st: Stage) -> int | None:
    """How many classes the amodal network learnt, when fewer than the segmenter (whose
    word then stands on the others: `fill_classes`); None when it knows them all."""
    known = trained_classes(st.models.amodal)
    return known if known < trained_classes(st.models.segmenter) else None


def trained_classes(model: Any) -> int:
    """Classes a model learnt (the first ones of the table): its card's classes less the
    trailing ones its training never saw (`unseen_classes`); a model without a card (a
    user's own) is taken to know them all.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> trained_classes(SimpleNamespace(card={"classes": ["road", "water", "bare"],
    ...                                        "unseen_classes": ["bare"]}))
    2
    """

    card = getattr(model, "card", None)
    if not isinstance(card, dict) or not card.get("classes"):
        return NUM_CLASSES
    classes, unseen = list(card["classes"]), set(card.get("unseen_classes") or ())
    while classes and classes[-1] in unseen:
        classes.pop()
    return len(classes)
