"""Experiment 1, masking: which mask finds the hidden ground, and what does it do downstream?

The paper (Sec. IV) compared a manual mask with its automated mask at two kernel sizes
(121 and 151 pixels) by eye on one scene. Here every mask is scored against the exact hidden
ground of each held-out scene:

* `true`: the hidden ground itself (occluded and not a building footprint), the ideal
  manual mask;
* `paper-121`, `paper-151`: the automated mask (`skyroute.occlusion.auto_mask`) with the
  paper's kernels scaled to the camera (`paper_kernel`);
* `default`: the automated mask with the geometry-derived kernel (the pipeline's mask);
* `default+trees`: the same, with tree canopy counted as an occluder.

Recall, precision and IoU are against the hidden ground; `road_recall` is the share of
hidden *navigable* ground (road, lane marking) covered, the part that matters for routes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from skyroute.classes import id_of, navigable
from skyroute.experiments.occlusion import MaskScore, hidden_ground
from skyroute.occlusion import auto_mask, kernel_from_camera

#: The paper's dilation kernels, pixels (small, large).
PAPER_KERNELS = (121, 151)
#: Ground sampling distance (m/pixel) at which the paper's kernels are taken literally. The
#: paper states neither its image size nor its altitude; skyroute's default drone camera
#: (100 m, 512 px, 0.25 m/px) is assumed, so the kernels cover the same ground (30.25 m and
#: 37.75 m) at any altitude or image size.
REFERENCE_GSD_M = 0.25

LANE = id_of("lane_marking")
BUILDING = id_of("building")


def paper_kernel(side: int, camera: Any) -> int:
    """The paper's kernel `side` scaled to a camera: same ground width, odd, ≥ 1 pixel.

    `side · REFERENCE_GSD_M / metres_per_pixel`, rounded to the nearest odd integer, so
    flying twice as high halves the kernel, as the paper says it should ("the size of the
    dilation kernel depends on the UAV altitude").
    """
    px = side * REFERENCE_GSD_M / float(camera.metres_per_pixel)
    k = int(round((px - 1) / 2)) * 2 + 1
    return max(1, k)


def mask_variants(
    labels: np.ndarray, scene: Any, probs: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """Every mask of the experiment for one scene, in report order.

    `labels` are the segmenter's labels of the perspective image, from which the paper's
    masks are built (its rule: whole buildings near markings); `probs`, its mean class
    probabilities, from which skyroute's default masks are built, as in the pipeline
    (labels when not given). `scene` gives the camera and the truth.
    """
    cam = scene.camera
    out = {"true": hidden_ground(scene)}
    for side in PAPER_KERNELS:
        out[f"paper-{side}"] = auto_mask(labels, kernel=paper_kernel(side, cam))
    source = labels if probs is None else probs
    out["default"] = auto_mask(source, camera=cam)
    out["default+trees"] = auto_mask(source, camera=cam, trees=True)
    return out


def kernels_used(camera: Any) -> dict[str, int]:
    """Kernel side (pixels) behind each automated mask, for the report."""
    k = kernel_from_camera(camera)
    return {**{f"paper-{s}": paper_kernel(s, camera) for s in PAPER_KERNELS},
            "default": k, "default+trees": k}


def mask_stages(labels: np.ndarray, kernel: int) -> dict[str, np.ndarray]:
    """The paper's Fig. 3 stages: lane markings, buildings, dilated markings, final mask.

    The dilated markings are `auto_mask` of a map where every non-marking pixel is an
    occluder (plus the markings themselves), so the figure shows exactly the dilation the
    mask uses.
    """
    lab = np.asarray(labels)
    lanes = lab == LANE
    everything_occludes = np.where(lanes, LANE, BUILDING).astype(np.uint8)
    return {
        "lane markings": lanes,
        "buildings": lab == BUILDING,
        "dilated markings": auto_mask(everything_occludes, kernel=kernel) | lanes,
        "final mask": auto_mask(lab, kernel=kernel),
    }


def mask_scores(mask: np.ndarray, scene: Any) -> dict[str, float]:
    """Recall, precision and IoU of a mask against the scene's hidden ground, plus the share
    of hidden navigable ground it covers (`road_recall`) and of the image it masks.

    Precision of an empty mask and recall against no hidden ground are undefined (NaN).
    """
    m = np.asarray(mask, dtype=bool)
    hidden = hidden_ground(scene)
    score = MaskScore("mask")
    score.add(m, scene)  # the occlusion part's pooled counts: road recall, precision
    inter = int((m & hidden).sum())
    union = int((m | hidden).sum())
    nan = float("nan")
    return {
        "recall": inter / int(hidden.sum()) if hidden.any() else nan,
        "precision": score.true_masked / score.masked if score.masked else nan,
        "iou": inter / union if union else nan,
        "road_recall": score.hits / score.targets if score.targets else nan,
        "masked_frac": float(m.mean()),
    }


def segmentation_scores(pred_labels: np.ndarray, scene: Any) -> dict[str, float]:
    """How well a segmentation finds the navigable ground: IoU of predicted-navigable against
    truly navigable inside the hidden ground and over the whole image.

    This is what a mask buys downstream: hidden road that the planner can now see.
    """
    nav = navigable()
    pred = nav[np.asarray(pred_labels)]
    true = nav[np.asarray(scene.ground_labels)]
    hidden = hidden_ground(scene)
    nan = float("nan")

    def iou(region: np.ndarray) -> float:
        union = int(((pred | true) & region).sum())
        return int((pred & true & region).sum()) / union if union else nan

    hidden_road = true & hidden
    return {
        "seg_road_iou_hidden": iou(hidden),
        "seg_road_recall_hidden": (int((pred & hidden_road).sum()) / int(hidden_road.sum())
                                   if hidden_road.any() else nan),
        "seg_road_iou_image": iou(np.ones_like(pred)),
    }
