"""Experiment 2, inpainting: which filler gives the planner the ground that is really there?

All methods fill the same hole, the pipeline's automated mask (`masking.mask_variants`
`"default"`), as in the paper's Fig. 6. Scored inside the part of the hole whose ground is
really hidden (hole ∩ hidden ground), per scene:

* `l1`, `psnr`: the fill against the orthographic image (pixel values in [0, 1]);
* `road_iou`: navigable-vs-navigable IoU of the segmentation of the filled image against
  the ground labels, and `false_road`: the share of truly non-navigable pixels in the hole
  that the segmentation calls navigable (the paper's "over-inpainting");
* `u_in`, `u_out`, `u_ratio`: the segmenter's mean uncertainty U inside versus outside
  the hole (the paper expects a good filler to be *more* uncertain inside).

The per-scene sums come from `skyroute.experiments.occlusion.FillScore`; `false_road` and
`u_ratio` are added here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from skyroute.classes import navigable
from skyroute.experiments.occlusion import FillScore, hidden_ground
from skyroute.occlusion.api import classical_inpainters

#: The classical fillers, the paper's baselines first (pconv networks follow).
CLASSICAL = classical_inpainters()


def fill_scores(method: str, inpainted: np.ndarray, prediction: Any, scene: Any,
                hole: np.ndarray) -> dict[str, Any]:
    """One method's scores on one scene (see the module docstring); NaN where undefined."""
    hole = np.asarray(hole, dtype=bool)
    region = hole & hidden_ground(scene)
    nan = float("nan")
    row: dict[str, Any] = {"method": method}
    score = FillScore(method)
    if region.any():
        score.add_fill(np.asarray(inpainted), np.asarray(scene.ortho_image), region)
    score.add_segmentation(np.asarray(prediction.labels), np.asarray(prediction.uncertainty),
                           scene, hole, region)
    r = score.row()
    row["l1"] = r["l1"] if region.any() else nan
    row["psnr"] = r["psnr"] if region.any() else nan
    row["road_iou"] = nan if r["road_iou"] is None else r["road_iou"]
    nav = navigable()
    pred_nav = nav[np.asarray(prediction.labels)]
    not_road = hole & ~nav[np.asarray(scene.ground_labels)]
    row["false_road"] = float(pred_nav[not_road].mean()) if not_road.any() else nan
    row["u_in"] = nan if r["u_in"] is None else r["u_in"]
    row["u_out"] = nan if r["u_out"] is None else r["u_out"]
    row["u_ratio"] = (row["u_in"] / row["u_out"]
                      if np.isfinite(row["u_in"]) and row["u_out"] > 0 else nan)
    row["hole_frac"] = float(hole.mean())
    return row
