"""How an image is cut into tiles and blended back, for the in-memory tiles of
`Segmenter.predict` and the tiled path (`skyroute.tiled`, Dask tasks) alike."""

from __future__ import annotations

import numpy as np

from skyroute.perception.netconfig import STRIDE

#: Tiles of at most this side are segmented at once (larger images are tiled with overlap).
TILE = 1024


def tile_starts(size: int, tile: int, overlap: int) -> list[int]:
    """Start offsets of tiles of `tile` pixels covering `size` with at least `overlap`.

    Shared by `Segmenter.predict` (tiles in memory) and `skyroute.tiled` (tiles as Dask
    tasks), so both cut and blend an image the same way. Every start is a multiple of the
    network stride, so a tile's feature cells are the whole image's and its dropout masks
    (keyed to absolute cells, `noise.NoiseField`) are the same; the last tile therefore
    ends at the image's end up to `STRIDE` − 1 pixels short of `tile` (padded as the
    image's end is).

    Examples
    --------
    >>> tile_starts(1000, 512, 128)
    [0, 384, 496]
    """
    if size <= tile:
        return [0]
    step = max(STRIDE, (tile - overlap) // STRIDE * STRIDE)
    last = -(-(size - tile) // STRIDE) * STRIDE
    return sorted(set(range(0, last, step)) | {last})


#: Overlap of neighbouring tiles and the pixels at each inner tile edge left out of the
#: blend (weight `MARGIN_WEIGHT`: there the network saw the tile's border instead of the
#: image), for the in-memory tiles and the tiled path alike. Chosen on validation scenes
#: 100000-100004 with the shipped networks (benchmarks/bench_tiled.py --parts seams,
#: docs/pipeline.md): 192 and 64 kept all 40 routes within 0.16 % (128 and 32: 5.1 %).
OVERLAP = 192
MARGIN = 64


def blend_margin(overlap: int) -> int:
    """The margin blended away at each inner tile edge for an `overlap`: `MARGIN`, at most
    half the overlap (a user's smaller `--overlap` keeps a hard cut at its middle).

    Examples
    --------
    >>> blend_margin(192), blend_margin(16)
    (64, 8)
    """
    return min(MARGIN, overlap // 2)


#: Blend weight of a tile's discarded margin: not 0, so that the image's own borders
#: (which only one tile covers) still normalise.
MARGIN_WEIGHT = 1e-6


def blend_ramp(n: int, overlap: int, margin: int = 0) -> np.ndarray:
    """1-D blending weight: 1 inside, rising linearly over `overlap` − 2·`margin` pixels
    after a `margin` at each end that is all but discarded (weight `MARGIN_WEIGHT`: there
    the tile saw its own border, not the image). A tile's weight is the outer product of
    its row and column ramps.

    Examples
    --------
    >>> [round(float(v), 2) for v in blend_ramp(6, 4)]
    [0.12, 0.38, 0.62, 0.62, 0.38, 0.12]
    """
    i = np.arange(n, dtype=np.float32)
    r = max(overlap - 2 * margin, 1)
    ramp = np.minimum(1.0, np.minimum((i + 0.5 - margin) / r, (n - i - 0.5 - margin) / r))
    return np.maximum(ramp, MARGIN_WEIGHT).astype(np.float32)


def blend_tiles(shape: tuple[int, int], parts, overlap: int) -> tuple[tuple, ...]:
    """The whole image's moments, per head, from `(tile, heads' moments)` pairs (tiles as
    `(r0, c0, r1, c1)`, each head's moments a tuple of `(..., h, w)` arrays or None): one
    tile is taken as it is; several are blended with overlap ramps (`blend_ramp`, with
    `blend_margin(overlap)`).

    Examples
    --------
    >>> one = (np.ones((1, 4), np.float32), None)
    >>> three = (np.full((1, 4), 3.0, np.float32), None)
    >>> parts = [((0, 0, 1, 4), (one,)), ((0, 2, 1, 6), (three,))]
    >>> [round(float(v), 2) for v in blend_tiles((1, 6), parts, overlap=2)[0][0][0]]
    [1.0, 1.0, 1.0, 3.0, 3.0, 3.0]
    """
    h, w = shape
    sums = norm = None
    for tile, heads in parts:
        if tile == (0, 0, h, w):
            return heads
        if sums is None:  # per head: p, U, mean entropy, and any kept samples
            sums = [[None if a is None else np.zeros(a.shape[:-2] + (h, w), np.float32)
                     for a in moments] for moments in heads]
            norm = np.zeros((h, w), np.float32)
        r0, c0, r1, c1 = tile
        margin = blend_margin(overlap)
        wt = np.outer(blend_ramp(r1 - r0, overlap, margin),
                      blend_ramp(c1 - c0, overlap, margin))
        for into, moments in zip(sums, heads, strict=True):
            for acc, a in zip(into, moments, strict=True):
                if acc is not None:
                    acc[..., r0:r1, c0:c1] += a * wt
        norm[r0:r1, c0:c1] += wt
    for into in sums:
        for acc in into:
            if acc is not None:
                acc /= norm
    return tuple(tuple(into) for into in sums)
