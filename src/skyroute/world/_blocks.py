"""The blocks between the streets of a random city (step 3 of `layout.generate_world`):
their types and the ground labels of streets and blocks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skyroute.world._frame import _Frame
from skyroute.world._streets import _Streets
from skyroute.world.grid import BARE, ROAD, VEG, WALK, WATER
from skyroute.world.style import Style


@dataclass
class _Blocks:
    """The blocks between the streets: which block each cell is in and its type."""

    bu: np.ndarray
    bv: np.ndarray
    btype: np.ndarray  # (nu, nv): 0 built, 1 park, 2 parking, 3 bare lot
    bt: np.ndarray  # per cell
    interior: np.ndarray  # per cell: inside a block (not street, sidewalk or gap)

    def extent(self, s: _Streets, i: int, j: int) -> tuple[float, float, float, float]:
        """(u0, u1, v0, v1) of block (i, j) inside its sidewalks."""
        return (s.ru[i] + s.rwu[i] / 2 + s.rsu[i], s.ru[i + 1] - s.rwu[i + 1] / 2 - s.rsu[i + 1],
                s.rv[j] + s.rwv[j] / 2 + s.rsv[j], s.rv[j + 1] - s.rwv[j + 1] / 2 - s.rsv[j + 1])

    def keys(self) -> list[tuple[int, int]]:
        """The blocks that appear in the image, in a fixed order."""
        keys = np.unique(self.bu * 10007 + self.bv)
        return [(int(k // 10007), int(k % 10007)) for k in keys]


def _blocks(rng: np.random.Generator, f: _Frame, s: _Streets, style: Style,
            gl: np.ndarray) -> _Blocks:
    """Step 3: block types and the ground labels of streets and blocks (courtyards, park
    paths, parking lots, bare lots, ponds)."""
    U, V = f.U, f.V
    nu, nv = len(s.ru), len(s.rv)
    bu = np.clip(np.searchsorted(s.ru, U) - 1, 0, nu - 2)
    bv = np.clip(np.searchsorted(s.rv, V) - 1, 0, nv - 2)
    p = style.block_p
    btype = rng.choice(len(p), size=(nu, nv), p=p)  # 0 built, 1 park, 2 parking, 3 bare
    paved = rng.random((nu, nv)) < style.paved_p  # built blocks: paved courtyards vs lawns
    interior = ~s.road & ~s.walk & ~s.gap & ~s.canal
    bt = btype[bu, bv]
    gl[interior & (bt == 0) & paved[bu, bv]] = WALK
    gl[interior & (bt == 2)] = ROAD
    if style.open_ground != VEG:
        gl[interior & (bt == 1)] = VEG  # parks are lawn even where open ground is not
    gl[interior & (bt == 3)] = BARE
    # park paths
    bcu = (s.ru[bu] + s.ru[bu + 1]) / 2
    bcv = (s.rv[bv] + s.rv[bv + 1]) / 2
    path_w = 1.0 + 0.8 * (btype[bu, bv] == 1)
    gl[interior & (bt == 1) & ((np.abs(U - bcu) < path_w) | (np.abs(V - bcv) < path_w))] = WALK
    if style.pond_p > 0:
        pond = rng.random((nu, nv)) < style.pond_p
        shift = rng.uniform(-0.15, 0.15, (2, nu, nv))
        axes = rng.uniform(0.18, 0.36, (2, nu, nv))
        lu = s.ru[bu + 1] - s.ru[bu]
        lv = s.rv[bv + 1] - s.rv[bv]
        eu = (U - bcu - shift[0][bu, bv] * lu) / (axes[0][bu, bv] * lu)
        ev = (V - bcv - shift[1][bu, bv] * lv) / (axes[1][bu, bv] * lv)
        gl[interior & (bt == 1) & pond[bu, bv] & (eu * eu + ev * ev < 1.0)] = WATER
    gl[s.walk] = WALK
    gl[s.road] = ROAD
    gl[s.gap] = style.open_ground
    gl[s.canal] = WATER
    return _Blocks(bu, bv, btype, bt, interior)
