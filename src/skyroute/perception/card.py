"""The fields of a segmenter's model card that `Segmenter` reads, checked (a card is a
file: untrusted)."""

from __future__ import annotations

import numpy as np

from skyroute.errors import SkyrouteError

#: Ground sampling distance of the synthetic city's default camera (`world.scene`), m/px.
SYNTHETIC_GSD_M = 0.25


def check_card(card: dict) -> None:
    """Refuse a card whose fields `Segmenter` reads later are of the wrong kind (a card is
    a file: untrusted).

    Examples
    --------
    >>> check_card({"classes": ["road", "sidewalk"], "gsd_range_m": [0.1, 0.4]})
    >>> check_card({"classes": "road"})
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: model card: classes must be a list of class names, got 'road'
    """
    classes = card.get("classes")
    if classes is not None and not (isinstance(classes, list)
                                    and all(isinstance(c, str) for c in classes)):
        raise SkyrouteError(f"model card: classes must be a list of class names, got {classes!r}")
    training = card.get("training")
    if training is not None and not isinstance(training, dict):
        raise SkyrouteError(f"model card: training must be an object, got {training!r}")
    card_gsd_range(card)


def card_gsd_range(card: dict) -> tuple[float, float]:
    """`Segmenter.gsd_range` from a card: its `gsd_range_m`, else the synthetic camera's
    GSD spread by the training's scale augmentation (0.75-1.33 unless the card says);
    a pair that is not two numbers 0 < low <= high is refused.

    Examples
    --------
    >>> card_gsd_range({"gsd_range_m": [0.1, 0.4]})
    (0.1, 0.4)
    >>> [round(v, 3) for v in card_gsd_range({"training": {"scale_min": 0.5, "scale_max": 2}})]
    [0.125, 0.5]
    """
    name, pair = "gsd_range_m", card.get("gsd_range_m")
    if pair is None:
        t = card.get("training") or {}
        name, pair = "training.scale_min/max", [t.get("scale_min", 0.75),
                                                t.get("scale_max", 1.33)]
    ok = (isinstance(pair, list) and len(pair) == 2
          and all(isinstance(v, int | float) and not isinstance(v, bool) for v in pair))
    if not (ok and all(np.isfinite(v) and v > 0 for v in pair) and pair[0] <= pair[1]):
        raise SkyrouteError(f"model card: {name} must be two numbers 0 < low <= high, "
                            f"got {pair!r}")
    lo, hi = float(pair[0]), float(pair[1])
    return (lo, hi) if name == "gsd_range_m" else (SYNTHETIC_GSD_M / hi, SYNTHETIC_GSD_M / lo)
