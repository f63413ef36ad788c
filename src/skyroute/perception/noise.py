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
key part; torch computes it on int64 tensors masked to 32 bits (a product's low 32 bits
are exact even where int64 wraps).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch

M32 = 0xFFFFFFFF
SIGN = 1 << 31
#: the multipliers of `mix32` as signed 32-bit numbers (for in-place int32 products)
_C1, _C2 = 0x7FEB352D, 0x846CA68B - (1 << 32)


def mix32(x):
    """Wellons' `lowbias32` on a Python int or an int64 tensor of values in [0, 2³²).

    Examples
    --------
    >>> mix32(1), int(mix32(torch.tensor([1]))[0])
    (1753845952, 1753845952)
    """
    x = x ^ (x >> 16)
    x = (x * 0x7FEB352D) & M32
    x = x ^ (x >> 15)
    x = (x * 0x846CA68B) & M32
    return x ^ (x >> 16)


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
        """Bool keep-mask `(N,C,h,w)` for dropout of rate `p` at layer `site` on features of
        `stride` pixels: element `(n,c,i,j)` is kept with probability 1 − p, keyed to sample
        n, channel c and the absolute cell `(row // stride + i, col // stride + j)`.

        The key parts are mixed on the small `(N,C,h)` and `(w,)` tensors; the full-size
        step is one xor and two multiply-xorshift rounds in int32 (a 512² tile's masks for
        20 samples cost about as much as drawing them with `torch.rand`)."""
        n, c, h, w = (int(v) for v in shape)
        s = int(self.seed) & ((1 << 64) - 1)
        key = mix32(mix32(mix32(int(site) & M32) ^ (s >> 32)) ^ (s & M32))
        r0, c0 = self.row // stride, self.col // stride
        a = mix32(torch.arange(n, dtype=torch.int64).view(n, 1, 1) ^ key)
        a = mix32(a ^ torch.arange(c, dtype=torch.int64).view(1, c, 1))
        a = mix32(a ^ (torch.arange(r0, r0 + h, dtype=torch.int64) & M32).view(1, 1, h))
        b = mix32(mix32(torch.arange(c0, c0 + w, dtype=torch.int64) & M32) ^ key)
        # as int32 (offset by 2³¹, which the xor cancels); products wrap to their low 32 bits
        x = (a - SIGN).to(torch.int32).view(n, c, h, 1) ^ (b - SIGN).to(torch.int32).view(w)
        x.mul_(_C1)
        x.bitwise_xor_((x >> 15) & 0x1FFFF)  # a logical shift: drop the sign's copies
        x.mul_(_C2)
        # x is uniform on [-2³¹, 2³¹): kept with probability 1 − p
        return x >= min(int(round(float(p) * 2.0 ** 32)), 1 << 32) - SIGN
