"""Perception's compiled kernels (numba): the MC samples' per-pixel moments in one pass
(fuse, softmax, accumulate), labels and entropy, and the dropout masks' last hash rounds.

Fusing a sample means upsampling its coarse logits ×8 to full resolution and adding the
fine ones; a sample's probabilities are then only needed for the running sums. Done one
array operation at a time (torch, ONNX Runtime) that is a dozen passes over `(K, H, W)`
maps per sample, memory-bound; here each image row is done on one core, its few coarse
rows and its fine logits read once and its moments written once, and the loops over the
row's pixels are SIMD (the exponential is a polynomial, `_exp_into`, so that they vectorize).
"""

from __future__ import annotations

import threading

import numpy as np
from numba import njit, prange

from skyroute.errors import SkyrouteError

#: numba's parallel kernels may not run on two threads at once where its only threading
#: layer is "workqueue" (no OpenMP or TBB: the process aborts); each call holds this.
#: Nothing is lost elsewhere: one call already uses every core.
_PARALLEL = threading.Lock()

#: The coarse logits' stride in pixels (the context branch works at 1/8 resolution).
UP = 8
_LOG2E = np.float32(1.4426950408889634)
_LN2 = np.float32(0.6931471805599453)


@njit(cache=True, fastmath=True, inline="always")
def _exp_into(x, out, bits):  # pragma: no cover (jit)
    """out = e**x for float32 x <= 0 (a softmax's shifted logits): 2**(x log2 e) split into
    an integer power n, written straight into the float's exponent bits, and 2**f, f in
    [-0.5, 0.5], by its degree-7 Taylor polynomial (the probabilities it makes agree with
    torch's float32 softmax to 1e-6: tests/test_perception.py). Branch-free and
    table-free, so the loops
    vectorize (numba has no vector `exp`). x below -87 (-inf included) gives 6e-39 to
    1.2e-38 instead of 0: nothing next to the maximum's 1. `bits` is int32 scratch."""
    for j in range(x.shape[0]):
        t = max(x[j] * _LOG2E, np.float32(-126.0))
        nf = np.floor(t + np.float32(0.5))
        f = (t - nf) * _LN2
        q = np.float32(1.0 / 5040.0)
        q = q * f + np.float32(1.0 / 720.0)
        q = q * f + np.float32(1.0 / 120.0)
        q = q * f + np.float32(1.0 / 24.0)
        q = q * f + np.float32(1.0 / 6.0)
        q = q * f + np.float32(0.5)
        q = q * f + np.float32(1.0)
        out[j] = q * f + np.float32(1.0)
        bits[j] = (np.int32(nf) + np.int32(127)) << np.int32(23)
    scale = bits.view(np.float32)
    for j in range(x.shape[0]):
        out[j] *= scale[j]


@njit(cache=True, parallel=True, fastmath=True)
def _fused_moments(coarse, fine, keep):  # pragma: no cover (jit)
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
        row = np.empty(wc, np.float32)
        z = np.empty((k, w), np.float32)
        e = np.empty((k, w), np.float32)
        bits = np.empty(w, np.int32)
        top = np.empty(w, np.float32)
        total = np.empty(w, np.float32)
        inv = np.empty(w, np.float32)
        p0 = np.empty((k, w), np.float32)
        sp = np.zeros((k, w), np.float64)  # sums over up to MAX_SAMPLES samples
        d2 = np.zeros(w, np.float64)
        plogp = np.zeros(w, np.float64)
        for s in range(n):
            for c in range(k):
                for q in range(wc):
                    row[q] = (np.float32(1.0) - wy) * coarse[s, c, y0, q] \
                        + wy * coarse[s, c, y1, q]
                for j in range(w):
                    z[c, j] = (np.float32(1.0) - wx[j]) * row[x0[j]] + wx[j] * row[x1[j]] \
                        + fine[c, i, j]
            top[:] = z[0]
            for c in range(1, k):
                for j in range(w):
                    top[j] = max(top[j], z[c, j])
            total[:] = 0.0
            for c in range(k):
                for j in range(w):
                    z[c, j] -= top[j]
                _exp_into(z[c], e[c], bits)
                for j in range(w):
                    total[j] += e[c, j]
            for j in range(w):
                inv[j] = np.float32(1.0) / total[j]
                total[j] = np.log(total[j])
            for c in range(k):
                for j in range(w):
                    p = e[c, j] * inv[j]
                    e[c, j] = p
                    plogp[j] += p * (z[c, j] - total[j])
                    sp[c, j] += p
            if s == 0:
                p0[:] = e
            else:
                for c in range(k):
                    for j in range(w):
                        d = e[c, j] - p0[c, j]
                        d2[j] += d * d
            if store:
                for c in range(k):
                    for j in range(w):
                        keep[s, c, i, j] = e[c, j]
        for j in range(w):
            shift = 0.0
            for c in range(k):
                m = sp[c, j] / n
                mean_p[c, i, j] = m
                shift += (m - p0[c, j]) ** 2
            u[i, j] = max((d2[j] / n - shift) / k, 0.0)
            ment[i, j] = -plogp[j] / n
    return mean_p, u, ment


def fused_moments(coarse: np.ndarray, fine: np.ndarray, keep: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moments of n MC samples: `coarse (n, K, hc, wc)` logits upsampled ×8 (bilinear,
    torch's `align_corners=False`: source `(i + 0.5) / 8 - 0.5`, clamped to the edges),
    cropped to `fine (K, h, w)` (h ≤ 8 hc, w ≤ 8 wc) and added to it; the softmax
    `p = e / Σ e` of the logits less their maximum, `log p = z − log Σ e`.

    Returns `mean_p (K, h, w)`, U `(h, w)` (the variance over samples, ddof=0, averaged
    over classes, taken about the first sample so that tiny variances survive) and the mean
    per-sample entropy `(h, w)`, float32 (sums over samples in float64). `keep`, float32
    `(n, K, h, w)`, receives the samples' p; give it zero rows to keep none.

    Examples
    --------
    >>> coarse = np.zeros((3, 2, 1, 1), np.float32)
    >>> mean_p, u, ment = fused_moments(coarse, np.zeros((2, 4, 4), np.float32),
    ...                                 np.empty((0, 2, 4, 4), np.float32))
    >>> round(float(mean_p[0, 0, 0]), 6), float(u.max()), round(float(ment[0, 0]), 4)
    (0.5, 0.0, 0.6931)
    """
    coarse = np.require(coarse, np.float32, ["C", "W"])  # one compiled type: C, writeable
    fine = np.require(fine, np.float32, ["C", "W"])
    if coarse.ndim != 4 or 0 in coarse.shape:
        raise SkyrouteError(f"fused_moments: coarse logits must be (n, K, hc, wc), got "
                            f"{coarse.shape}")
    n, k, hc, wc = coarse.shape
    if fine.ndim != 3 or fine.shape[0] != k or not (0 < fine.shape[1] <= 8 * hc) \
            or not (0 < fine.shape[2] <= 8 * wc) or n < 1:
        raise SkyrouteError(f"fused_moments: fine logits {fine.shape} do not fit coarse "
                            f"logits {coarse.shape}")
    if keep.dtype != np.float32 or not keep.flags.c_contiguous or not keep.flags.writeable \
            or keep.shape not in ((n,) + fine.shape, (0,) + fine.shape):
        raise SkyrouteError(f"fused_moments: keep must be writeable float32 {(n,) + fine.shape}"
                            f" or {(0,) + fine.shape}, got {keep.dtype} {keep.shape}")
    with _PARALLEL:
        return _fused_moments(coarse, fine, keep)


@njit(cache=True)
def _keep_cells(a, b, threshold):  # pragma: no cover (jit)
    n, c, h = a.shape
    w = b.shape[0]
    out = np.empty((n, c, h, w), np.bool_)
    m32 = np.uint64(0xFFFFFFFF)
    for i in range(n):
        for j in range(c):
            for r in range(h):
                x0 = np.uint64(a[i, j, r])
                for q in range(w):
                    x = x0 ^ np.uint64(b[q])
                    x = (x * np.uint64(0x7FEB352D)) & m32
                    x ^= x >> np.uint64(15)
                    x = (x * np.uint64(0x846CA68B)) & m32
                    out[i, j, r, q] = x >= threshold
    return out


def keep_cells(a: np.ndarray, b: np.ndarray, threshold: int) -> np.ndarray:
    """`(N, C, h, w)` bool: `mix(a[n, c, i] ^ b[j]) >= threshold`, where mix is two of
    `noise.mix32`'s multiply-xorshift rounds in uint32 arithmetic (the full-size step of
    `NoiseField.keep_array`; one thread, like the numpy it replaces, at a fifth of its time).

    Examples
    --------
    >>> keep_cells(np.zeros((1, 1, 2), np.uint32), np.arange(3, dtype=np.uint32), 0).shape
    (1, 1, 2, 3)
    """
    return _keep_cells(np.require(a, np.uint32, ["C", "W"]), np.require(b, np.uint32,
                       ["C", "W"]), np.uint64(threshold))


def warmup() -> None:
    """Load the compiled kernels from numba's cache (about 0.5 s in a fresh process; the
    first compile takes seconds) on a tiny input of the real call's types, so that a
    command can pay it on a thread while it reads its photo and loads its networks.

    Examples
    --------
    >>> warmup()
    """
    keep_cells(np.zeros((1, 1, 1), np.uint32), np.zeros(1, np.uint32), 1)  # needed first
    mean_p, _, _ = fused_moments(np.zeros((1, 2, 1, 1), np.float32),
                                 np.zeros((2, 2, 2), np.float32),
                                 np.empty((0, 2, 2, 2), np.float32))
    labels_and_entropy(mean_p)


@njit(cache=True, parallel=True)
def _labels_entropy(mp):  # pragma: no cover (jit)
    k, h, w = mp.shape
    labels = np.empty((h, w), np.uint8)
    ent = np.empty((h, w), np.float32)
    for i in prange(h):
        for j in range(w):
            best, arg, total = mp[0, i, j], 0, 0.0
            for c in range(k):
                p = mp[c, i, j]
                if p > best:
                    best, arg = p, c
                if p > 0:
                    total -= p * np.log(np.float64(p))
            labels[i, j] = arg
            ent[i, j] = total
    return labels, ent


def labels_and_entropy(mean_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arg-max labels `(H, W)` uint8 (the first class on ties, as `np.argmax`; a NaN is
    passed over, where `np.argmax` would pick it) and the predictive entropy `(H, W)`
    float32 in nats (0 log 0 = 0) of `mean_p (K, H, W)`, in one pass on every core.

    Examples
    --------
    >>> labels, ent = labels_and_entropy(np.array([[[0.5, 1.0]], [[0.5, 0.0]]], np.float32))
    >>> labels.tolist(), [round(float(v), 4) for v in ent[0]]
    ([[0, 0]], [0.6931, 0.0])
    """
    mean_p = np.require(mean_p, np.float32, ["C", "W"])
    if mean_p.ndim != 3 or mean_p.shape[0] < 1:
        raise SkyrouteError(f"labels_and_entropy: need (K, H, W) probabilities, got "
                            f"{mean_p.shape}")
    with _PARALLEL:
        return _labels_entropy(mean_p)
