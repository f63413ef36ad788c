"""The out-of-domain check of a perception, the same for the in-memory and the tiled path:
the segmenter's feature score of the photo as it is, and the sanity checks on the mask and
the labels planned on (`perception.ood.check_domain`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from skyroute.perception import ood
from skyroute.pipeline.modes.registry import get_mode
from skyroute.pipeline.modes.stage import Stage

__all__ = ["domain_check", "photo_score"]


def photo_score(st: Stage, score: Any) -> Any:
    """The segmenter's out-of-domain score of the photo: `score` when the mode's own pass
    over the photo gave one, else one trunk pass here (timed as "ood"); None for a
    segmenter without statistics."""
    seg = st.models.segmenter
    if score is None and getattr(seg, "ood", None) is not None:
        nadir = {"nadir": st.nadir} if getattr(seg, "reads_nadir", False) else {}
        score = st.timed("ood", lambda: seg.ood.score(seg.features(st.image, **nadir)))
    return score


def domain_check(score: Any, mode: str, labels: np.ndarray, mask: np.ndarray | None,
                 masker: str = "none") -> Any:
    """The `perception.ood.DomainCheck` of a perception that ran `mode`: `score` (the
    photo's, `photo_score`), the labels planned on and the mode's mask, held to the bound
    of its kind (the hidden-ground estimate of amodal, an automated inpainting mask;
    `masker` "manual": a hand-drawn mask, not checked; raw has none).

    Examples
    --------
    >>> labels = np.zeros((4, 4), np.uint8)
    >>> domain_check(None, "raw", labels, None).in_domain is None
    True
    """

    kind = get_mode(mode)
    if kind.mask_name is None or masker == "manual":  # no mask, or a hand-drawn one
        return ood.check_domain(score, labels, None)
    bound = {} if kind.max_mask is None else {"max_mask": kind.max_mask}
    return ood.check_domain(score, labels, mask, what_mask=kind.mask_name, **bound)
