"""Segmentation quality measures: IoU from a confusion matrix, calibration error, AUROC.

Accumulators take one image at a time so that a whole test set never sits in memory.
"""

from __future__ import annotations

import numpy as np

from skyroute.classes import NUM_CLASSES


def confusion(truth: np.ndarray, pred: np.ndarray, k: int = NUM_CLASSES) -> np.ndarray:
    """`(k,k)` int64 counts, rows = true class, columns = predicted class."""
    t = np.asarray(truth, dtype=np.int64).ravel()
    p = np.asarray(pred, dtype=np.int64).ravel()
    return np.bincount(t * k + p, minlength=k * k).reshape(k, k)


def iou_from_confusion(cm: np.ndarray) -> np.ndarray:
    """Per-class IoU; NaN for a class absent from both truth and prediction."""
    tp = np.diag(cm).astype(np.float64)
    union = cm.sum(0) + cm.sum(1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, tp / np.maximum(union, 1), np.nan)


def mean_iou(cm: np.ndarray) -> float:
    """Mean IoU over the classes that occur (in truth or prediction)."""
    iou = iou_from_confusion(cm)
    return float(np.nanmean(iou)) if np.any(~np.isnan(iou)) else float("nan")


def mean_iou_of_truth_classes(cm: np.ndarray) -> float:
    """Mean IoU over the classes the truth holds (rows with pixels).

    The measure for a split that cannot hold some classes (the classic synthetic city has
    no water or bare ground): a false prediction of such a class still lowers the IoU of
    the class it replaced, but it does not add a class whose IoU is 0 by construction.

    Examples
    --------
    >>> cm = np.array([[8, 0, 2], [0, 10, 0], [0, 0, 0]])  # class 2 never true
    >>> round(mean_iou_of_truth_classes(cm), 3), round(mean_iou(cm), 3)
    (0.9, 0.6)
    """
    iou = iou_from_confusion(cm)
    present = np.asarray(cm).sum(axis=1) > 0
    return float(np.mean(iou[present])) if present.any() else float("nan")


class CalibrationBins:
    """Top-label expected calibration error, equal-width confidence bins (Guo et al. 2017)."""

    def __init__(self, bins: int = 15) -> None:
        self.bins = bins
        self.count = np.zeros(bins, np.int64)
        self.conf = np.zeros(bins, np.float64)
        self.correct = np.zeros(bins, np.float64)

    def add(self, probs: np.ndarray, truth: np.ndarray) -> None:
        """`probs (K,H,W)`, `truth (H,W)`."""
        conf = probs.max(axis=0).ravel().astype(np.float64)
        hit = (probs.argmax(axis=0).ravel() == truth.ravel()).astype(np.float64)
        idx = np.minimum((conf * self.bins).astype(np.int64), self.bins - 1)
        self.count += np.bincount(idx, minlength=self.bins)
        self.conf += np.bincount(idx, weights=conf, minlength=self.bins)
        self.correct += np.bincount(idx, weights=hit, minlength=self.bins)

    def sums(self) -> list[list[float]]:
        """Per bin: pixel counts, summed confidences, hits (lists: JSON-ready)."""
        return [self.count.tolist(), self.conf.tolist(), self.correct.tolist()]

    @classmethod
    def from_sums(cls, sums) -> CalibrationBins:
        """The bins `sums()` gave, or the element-wise total of several scenes' `sums()`.

        Examples
        --------
        >>> b = CalibrationBins(2)
        >>> b.add(np.array([[[0.9]], [[0.1]]]), np.array([[1]]))  # 0.9 sure, wrong
        >>> round(CalibrationBins.from_sums(b.sums()).ece(), 3)
        0.9
        """
        count, conf, correct = (np.asarray(v, np.float64) for v in sums)
        out = cls(len(count))
        out.count, out.conf, out.correct = count.astype(np.int64), conf, correct
        return out

    def ece(self) -> float:
        n = self.count.sum()
        if n == 0:
            return float("nan")
        return float(np.abs(self.conf - self.correct).sum() / n)


def auroc(scores: np.ndarray, positive: np.ndarray) -> float:
    """Area under the ROC curve of `scores` for finding `positive` (ties count one half).

    The Mann–Whitney U statistic with mid-ranks; NaN when either class is empty.
    """
    s = np.asarray(scores, dtype=np.float64).ravel()
    y = np.asarray(positive, dtype=bool).ravel()
    n_pos = int(y.sum())
    n_neg = y.size - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(s, kind="stable")
    s_sorted = s[order]
    # mid-ranks for ties: each run of equal values gets the mean of its ranks
    starts = np.flatnonzero(np.r_[True, s_sorted[1:] != s_sorted[:-1]])
    ends = np.r_[starts[1:], s.size]
    mid = (starts + ends + 1) / 2.0  # ranks are 1-based
    ranks = np.repeat(mid, ends - starts)
    pos_rank_sum = ranks[y[order]].sum()
    return float((pos_rank_sum - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))
