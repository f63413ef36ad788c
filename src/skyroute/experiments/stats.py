"""Summary statistics of an evaluation's rows: per-group means and spreads, the planning
summary over routes, and the paired Wilcoxon test the findings use."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from skyroute.experiments.common import summarize

MASK_METRICS = ("recall", "precision", "iou", "road_recall", "masked_frac",
                "seg_road_iou_hidden", "seg_road_recall_hidden", "seg_road_iou_image")
FILL_METRICS = ("psnr", "l1", "road_iou", "false_road", "u_in", "u_out", "u_ratio",
                "hole_frac")
ROUTE_METRICS = ("surprise", "surprise_ortho", "true_cost", "regret", "offroad", "u_mean",
                 "length_px")


def _group(rows: Sequence[dict], key: str) -> dict[Any, list[dict]]:
    out: dict[Any, list[dict]] = {}
    for r in rows:
        out.setdefault(r[key], []).append(r)
    return out


def summarize_by(rows: Sequence[dict], key: str, metrics: Sequence[str]) -> list[dict]:
    """Mean and sd over scenes of each metric, one row per value of `key` (first-seen
    order); `n` counts the scenes where the metric is defined (the first metric's)."""
    out = []
    for name, group in _group(rows, key).items():
        row: dict[str, Any] = {key: name, "scenes": len(group)}
        for m in metrics:
            s = summarize(r.get(m) for r in group)
            row[f"{m}_mean"], row[f"{m}_sd"], row[f"{m}_n"] = s["mean"], s["sd"], s["n"]
        out.append(row)
    return out


def planning_summary(routes: Sequence[dict]) -> list[dict]:
    """One row per (risk, parameter, image): mean, sd, median and quartiles over routes."""
    groups: dict[tuple, list[dict]] = {}
    for r in routes:
        groups.setdefault((r["risk"], r["param"], r["image"]), []).append(r)
    out = []
    for (risk, param, image), group in groups.items():
        row: dict[str, Any] = {"risk": risk, "param": param, "image": image,
                               "routes": len(group)}
        for m in ROUTE_METRICS:
            s = summarize(r[m] for r in group)
            row[f"{m}_mean"], row[f"{m}_sd"] = s["mean"], s["sd"]
            if m in ("surprise", "regret"):
                row[f"{m}_median"], row[f"{m}_q1"], row[f"{m}_q3"] = (
                    s["median"], s["q1"], s["q3"])
        row["abs_surprise_mean"] = summarize(abs(r["surprise"]) for r in group)["mean"]
        row["regret_gt_1_share"] = float(np.mean([r["regret"] > 1 + 1e-9 for r in group]))
        out.append(row)
    return out


def wilcoxon_p(diffs: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p-value of paired differences (NaN when all are 0)."""
    d = np.asarray(diffs, dtype=np.float64)
    d = d[np.isfinite(d)]
    if d.size == 0 or not np.any(d != 0):
        return float("nan")
    from scipy.stats import wilcoxon

    try:
        return float(wilcoxon(d, zero_method="wilcox").pvalue)
    except ValueError:
        return float("nan")
