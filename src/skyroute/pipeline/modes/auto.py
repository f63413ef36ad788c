"""Perception "auto", the default, and its policy (`auto_choice`): the amodal network on a
photo like the synthetic city it learnt from, the segmenter on the photo as it is (raw) on
one the out-of-domain score finds far from it. The in-memory path scores the photo, the
tiled path a few windows of it; both decide with `auto_choice`."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from skyroute.pipeline.modes.amodal import amodal_beside, amodal_learnt
from skyroute.pipeline.modes.registry import get_mode, register_perception
from skyroute.pipeline.modes.stage import MASK_SAMPLES, ModeResult, Stage, visible_pass

__all__ = ["AUTO_RAW_FACTOR", "auto_choice", "chosen_by_text", "perceive_auto"]

#: "auto" runs raw when the out-of-domain score is over this many times its threshold.
#: Chosen on validation photos with the segmenter shipped on 2026-12-24: synthetic scenes
#: (seeds 100000-100039 at 128², 100000-100019 at 256² and 512², 100000-100007 at 1024²)
#: score at most 1.12 times it (at 128²; 1.00 at 256², 0.95 at 1024²), the HOT drone tiles
#: of Banepa 1.22 times it and more (median 2.6), the Dubai tiles 1 and 5 4.5 and more; so
#: every validation photo gets the mode meant for it (docs/pipeline.md).
AUTO_RAW_FACTOR = 1.2


def auto_choice(score: Any, what: str = "the photo") -> tuple[str, str, tuple[str, ...]]:
    """What "auto" runs for an out-of-domain score (`perception.ood.OODScore`, None when
    the segmenter has no statistics): `(mode, why, notes for the user)`. The one rule of
    the in-memory path (the photo's score) and the tiled path (a few windows' score): raw
    when the score is over `AUTO_RAW_FACTOR` times its threshold, else amodal.

    Examples
    --------
    >>> from skyroute.perception.ood import OODScore
    >>> auto_choice(OODScore(score=0.55, threshold=0.5, windows=16))[0]  # just flagged
    'amodal'
    >>> mode, why, notes = auto_choice(OODScore(score=1.5, threshold=0.5, windows=16))
    >>> mode, why.endswith("(out-of-domain score 1.500 > 1.2 x 0.500)"), len(notes)
    ('raw', True, 1)
    """
    if score is None:
        return "amodal", "no out-of-domain statistics to tell", ()
    limit = AUTO_RAW_FACTOR * score.threshold
    if score.score <= limit:
        return "amodal", f"{what} looks enough like the synthetic city", ()
    why = (f"{what} looks unlike the synthetic city the amodal network learnt from "
           f"(out-of-domain score {score.score:.3f} > {AUTO_RAW_FACTOR:g} x "
           f"{score.threshold:.3f})")
    return "raw", why, (f"perception auto ran raw: {why}; the segmenter has seen real "
                        "photos, the amodal network none (perception amodal forces it)",)


def chosen_by_text(asked: str, ran: str, why: str) -> str:
    """`PerceptionResult.chosen_by`: which mode a deciding mode ran, and why.

    Examples
    --------
    >>> chosen_by_text("auto", "raw", "it is a real photo")
    'auto: raw, because it is a real photo'
    """
    return f"{asked}: {ran}, because {why}"


@register_perception("auto", ("amodal", "segmenter"), on_demand=("amodal",))
def perceive_auto(st: Stage) -> ModeResult:
    """The amodal network on a photo like the synthetic city it learnt from; on one far
    from it (`auto_choice`: the segmenter's out-of-domain score over `AUTO_RAW_FACTOR`
    times its threshold) the segmenter on the photo as it is (raw): the segmenter has also
    learnt real photos, the amodal network none.

    The segmenter's trunk runs once (`Segmenter.trunk_pass`): its score decides, then
    `samples` drawn from it give the raw mode's answer, exactly as `perception="raw"`
    would. A segmenter-like object without `trunk_pass` is run twice.
    """
    seg = st.models.segmenter
    once = visible = None
    if hasattr(seg, "trunk_pass"):
        once = st.timed("segment_visible", lambda: seg.trunk_pass(st.image,
                                                                  **st.options(seg)))
        photo_ood = once.ood
    else:  # a segmenter-like object with `predict` only
        visible = visible_pass(st)
        photo_ood = visible.ood
    ran, why, notes = auto_choice(photo_ood)
    decided = {"ran": ran, "why": why, "notes": notes}
    if ran == "amodal":
        st.load("amodal")
        visible = segmenter_view(st, once, visible)
        del once  # the segmenter's trunk outputs, before the amodal network runs
        return replace(amodal_beside(st, visible, photo_ood), **decided)
    st.say(f"{why}: segmenting it as it is ({st.samples} MC samples)")
    if once is None:
        return replace(get_mode("raw").run(st), **decided)
    pred = st.timed("segment", lambda: once.predict(samples=st.samples, seed=st.seed,
                                                    keep_samples=st.keep_samples))
    st.timings["segment"] += st.timings.pop("segment_visible")  # the trunk was raw's
    return ModeResult(prediction=pred, mask=np.zeros(st.image.shape[:2], bool),
                      inpainted=st.image, photo_ood=photo_ood, **decided)


def segmenter_view(st: Stage, once: Any, visible: Any) -> Any:
    """The segmenter's few-sample labels of the photo, drawn from its trunk pass `once`,
    where the amodal network needs them: it has no visible head of its own, or it is from
    an older class table (`amodal_learnt`); else None. `visible` when already drawn."""
    own = bool(getattr(getattr(st.models.amodal, "config", None), "visible_head", False))
    if visible is None and (not own or amodal_learnt(st) is not None):
        visible = st.timed("segment_visible", lambda: once.predict(
            samples=min(st.samples, MASK_SAMPLES), seed=st.seed))
    return visible
