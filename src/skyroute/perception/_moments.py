"""The MC samples' per-pixel moments in one pass: fuse, softmax, accumulate (numba).

Fusing a sample means upsampling its coarse logits ×8 to full resolution and adding the
fine ones; a sample's probabilities are then only needed for the running sums. Done one
array operation at a time (torch, ONNX Runtime) that is a dozen passes over `(K, H, W)`
maps per sample, memory-bound; here each pixel reads its few coarse cells (they stay in
cache) and its fine logits once and writes its moments once, on every core.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

#: The coarse logits' stride in pixels (the context branch works at 1/8 resolution).
UP = 8


@njit(cache=True, parallel=True)
def fused_moments(coarse: np.ndarray, fine: np.ndarray, keep: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover (jit)
    """Moments of n MC samples: `coarse (n, K, hc, wc)` logits upsampled ×8 (bilinear,
    torch's `align_corners=False`: source `(i + 0.5) / 8 - 0.5`, clamped to the edges),
    cropped to `fine (K, h, w)` and added to it; `log p = log_softmax`, `p = exp(log p)`.

    Returns `mean_p (K, h, w)`, U `(h, w)` (the variance over samples, ddof=0, averaged
    over classes, taken about the first sample so that tiny variances survive) and the mean
    per-sample entropy `(h, w)`, float32, sums in float64. `keep (n, K, h, w)` receives the
    samples' p; give it zero rows to keep none.
    """
    n, k, hc, wc = coarse.shape
    h, w = fine.shape[1], fine.shape[2]
    mean_p = np.empty((k, h, w), np.float32)
    u = np.empty((h, w), np.float32)
    ment = np.empty((h, w), np.float32)
    x0 = np.empty(w, np.int64)
    x1 = np.empty(w, np.int64)
    wx = np.empty(w, np.float32)
    for j in range(w):
        x = max((j + np.float32(0.5)) / np.float32(UP) - np.float32(0.5), np.float32(0.0))
        a = int(x)
        x0[j] = a
        x1[j] = min(a + 1, wc - 1)
        wx[j] = x - a
    store = keep.shape[0] == n
    for i in prange(h):
        y = max((i + np.float32(0.5)) / np.float32(UP) - np.float32(0.5), np.float32(0.0))
        y0 = int(y)
        y1 = min(y0 + 1, hc - 1)
        wy = np.float32(y - y0)
        logit = np.empty(k, np.float32)
        ex = np.empty(k, np.float32)
        p0 = np.empty(k, np.float64)
        sp = np.empty(k, np.float64)
        for j in range(w):
            a0, a1, b = x0[j], x1[j], wx[j]
            sp[:] = 0.0
            d2 = 0.0
            plogp = 0.0
            for s in range(n):
                top = np.float32(-np.inf)
                for c in range(k):
                    v = (np.float32(1.0) - wy) * ((np.float32(1.0) - b) * coarse[s, c, y0, a0]
                                                 + b * coarse[s, c, y0, a1]) \
                        + wy * ((np.float32(1.0) - b) * coarse[s, c, y1, a0]
                                + b * coarse[s, c, y1, a1]) + fine[c, i, j]
                    logit[c] = v
                    top = max(top, v)
                total = np.float32(0.0)
                for c in range(k):
                    logit[c] -= top
                    e = np.exp(logit[c])
                    ex[c] = e
                    total += e
                log_total = np.log(total)
                inv_total = np.float32(1.0) / total
                for c in range(k):
                    p = np.float64(ex[c] * inv_total)
                    plogp += p * (logit[c] - log_total)
                    sp[c] += p
                    if s == 0:
                        p0[c] = p
                    else:
                        d2 += (p - p0[c]) ** 2
                    if store:
                        keep[s, c, i, j] = p
            shift = 0.0
            for c in range(k):
                m = sp[c] / n
                mean_p[c, i, j] = m
                shift += (m - p0[c]) ** 2
            u[i, j] = max((d2 / n - shift) / k, 0.0)
            ment[i, j] = -plogp / n
    return mean_p, u, ment
