"""Dropout noise as a field over the whole image, not over one tile.

At inference every dropout mask element is a counter-based hash of (seed, dropout site,
sample, channel, absolute feature-map row, absolute column), not a draw from a generator
whose stream depends on how the image was cut. A tile whose top-left pixel is at
`(row, col)` of the image therefore gets, cell for cell, the masks the whole image gets
there, so tiles and the untiled pass differ only where the network sees different context.

This holds when the tile's offset is a multiple of the feature map's stride (16 px for the
1/16 features, 8 px for the 1/8 ones): only then do the tile's feature cells cover the same
pixels as the whole image's. `tile_starts` puts every tile start on the 16-grid. An offset
off the grid is floored to the cell it falls in; its cells then straddle two of the whole
image's, and the masks match none of them (the result is as good as independent noise).

The hash is Wellons' `lowbias32` (a 32-bit integer mixer with low bias), applied once per
key part, in numpy `uint32` arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch

M32 = 0xFFFFFFFF


def mix32(x):
    """Wellons' `lowbias32` on a Python int in [0, 2³²) or a numpy `uint32` array (whose
    products wrap; call it under `np.errstate(over="ignore")`).

    Examples
    --------
    >>> mix32(1), int(mix32(np.array([1], np.uint32))[0])
    (1753845952, 1753845952)
    """
    if isinstance(x, int):
        x ^= x >> 16
        x = (x * 0x7FEB352D) & M32
        x ^= x >> 15
        x = (x * 0x846CA68B) & M32
        return x ^ (x >> 16)
    x = x ^ (x >> np.uint32(16))
    x = x * np.uint32(0x7FEB352D)
    x ^= x >> np.uint32(15)
    x = x * np.uint32(0x846CA68B)
    return x ^ (x >> np.uint32(16))


@dataclass(frozen=True)
class NoiseField:
    """Keyed dropout noise of one run (`seed`), seen from an image or tile whose top-left
    pixel is at `(row, col)` of the whole image.

    Examples
    --------
    The whole 128² image and its tile at pixel (64, 32) get the same 1/16 masks there:

    >>> field = NoiseField(seed=7)
    >>> whole = field.keep((2, 3, 8, 8), 0.3, site=0, stride=16)
    >>> tile = field.shifted(64, 32).keep((2, 3, 4, 4), 0.3, site=0, stride=16)
    >>> bool((whole[..., 4:8, 2:6] == tile).all()), bool((whole == tile[..., :1, :1]).all())
    (True, False)
    >>> round(float(NoiseField(1).keep((20, 32, 32, 32), 0.3, 0, 8).float().mean()), 2)
    0.7
    """

    seed: int
    row: int = 0
    col: int = 0

    def shifted(self, rows: int, cols: int) -> NoiseField:
        """The field seen from `rows`, `cols` pixels further down and right (a tile)."""
        return replace(self, row=self.row + int(rows), col=self.col + int(cols))

    def keep(self, shape: tuple[int, ...], p: float, site: int, stride: int) -> torch.Tensor:
        """`keep_array` as a torch tensor (the torch network's dropout)."""
        import torch

        return torch.from_numpy(self.keep_array(shape, p, site, stride))

    def keep_array(self, shape: tuple[int, ...], p: float, site: int, stride: int
                   ) -> np.ndarray:
        """Bool keep-mask `(N,C,h,w)` for dropout of rate `p` at layer `site` on features of
        `stride` pixels: element `(n,c,i,j)` is kept with probability 1 − p, keyed to sample
        n, channel c and the absolute cell `(row // stride + i, col // stride + j)`.

        Computed in `uint32` arithmetic (products wrap, shifts are logical; one thread, so
        no parallel region waits for a busy core): the key parts are mixed in numpy on the
        small `(N,C,h)` and `(w,)` arrays, the full-size step (one xor and two
        multiply-xorshift rounds) is `_moments.keep_cells`."""
        n, c, h, w = (int(v) for v in shape)
        s = int(self.seed) & ((1 << 64) - 1)
        key = np.uint32(mix32(mix32(mix32(int(site) & M32) ^ (s >> 32)) ^ (s & M32)))
        r0, c0 = self.row // stride, self.col // stride
        u32 = np.uint32
        with np.errstate(over="ignore"):
            a = mix32(np.arange(n, dtype=u32).reshape(n, 1, 1) ^ key)
            a = mix32(a ^ np.arange(c, dtype=u32).reshape(1, c, 1))
            a = mix32(a ^ np.arange(r0, r0 + h).astype(u32).reshape(1, 1, h))
            b = mix32(mix32(np.arange(c0, c0 + w).astype(u32)) ^ key)
        threshold = min(int(round(float(p) * 2.0 ** 32)), 1 << 32)
        from skyroute.perception._moments import keep_cells  # lazy: numba

        return keep_cells(a, b, threshold)
