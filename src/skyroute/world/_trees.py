"""Trees of a random city (step 9 of `layout.generate_world`): street trees overhanging
the roads, and trees in parks, gaps and gardens."""

from __future__ import annotations

import math

import numpy as np

from skyroute.world._blocks import _Blocks
from skyroute.world._frame import _Frame, _noise
from skyroute.world._streets import _Streets
from skyroute.world.grid import VEG, World, _paint_tree, _sun_horizontal
from skyroute.world.style import Style


def _trees(rng: np.random.Generator, w: World, f: _Frame, s: _Streets, b: _Blocks,
           style: Style, opts: dict) -> list[tuple]:
    """Step 9: street trees along some sidewalks (overhanging the road), and trees in
    parks, gaps and gardens on open ground away from buildings."""
    tree_k = float(opts["tree_density"]) * style.tree_k
    n, mpp = f.n, f.mpp
    U, V = f.U, f.V
    gl = w.ground_labels
    leaf = _noise(rng, n, 0.9 / mpp) * 0.6 + 0.4 * _noise(rng, n, 0.45 / mpp)
    sun_h = _sun_horizontal(f.azim)
    trees: list[tuple] = []  # (u, v, radius_m, height, bottom)

    def tree_at(tu: float, tv: float, rad: float) -> None:
        hgt = rng.uniform(6.0, 14.0) * min(1.0, 0.6 + rad / 8)
        trees.append((tu, tv, rad, hgt, hgt * rng.uniform(0.3, 0.5)))

    vmin, vmax, umin, umax = V.min(), V.max(), U.min(), U.max()
    for lines, others, lo, hi, along_u in (
        ((s.ru, s.rwu, s.rsu), (s.rv, s.rwv, s.rsv), vmin, vmax, False),
        ((s.rv, s.rwv, s.rsv), (s.ru, s.rwu, s.rsu), umin, umax, True),
    ):
        cen_l, wid_l, sw_l = lines
        cen_o, wid_o, sw_o = others
        pres = s.pres_v if along_u else s.pres_u
        for i in range(len(cen_l)):
            for side in (-1.0, 1.0):
                if rng.random() > 0.4 * min(tree_k, 2.0):
                    continue
                spacing = rng.uniform(6.5, 12.0) / max(tree_k, 0.3)
                rad0 = rng.uniform(2.3, 4.2)
                for t in np.arange(lo - 5 + rng.uniform(0, spacing), hi + 5, spacing):
                    seg = int(np.searchsorted(cen_o, t))
                    if not pres[i, min(seg, pres.shape[1] - 1)]:
                        continue
                    j = int(np.argmin(np.abs(cen_o - t)))
                    if abs(t - cen_o[j]) < wid_o[j] / 2 + sw_o[j] + 3:
                        continue
                    o = cen_l[i] + side * (wid_l[i] / 2 + sw_l[i] * rng.uniform(0.45, 0.8))
                    rad = rad0 * rng.uniform(0.8, 1.2)
                    tree_at(t, o, rad) if along_u else tree_at(o, t, rad)
    # parks, gaps and gardens: random points on open ground, away from buildings
    n_try = int(n * n * mpp * mpp / 45.0 * tree_k)
    if n_try:
        rr = rng.integers(0, n, n_try)
        cc = rng.integers(0, n, n_try)
        keep = rng.random(n_try)
        for r_, c_, k_ in zip(rr, cc, keep, strict=True):
            lab = gl[r_, c_]
            parkish = b.bt[r_, c_] == 1 or s.gap[r_, c_]
            if (lab != VEG and lab != style.open_ground) or w.low_h[r_, c_] > 0:
                continue
            if k_ > (0.45 if parkish else 0.08):
                continue
            trees.append((U[r_, c_], V[r_, c_], rng.uniform(2.0, 5.5), 0, 0))
    for (tu, tv, rad, hgt, bot) in trees:
        if hgt == 0:
            hgt = rng.uniform(5.0, 15.0)
            bot = hgt * rng.uniform(0.25, 0.5)
        r, c = f.to_px(np.array(tu), np.array(tv))
        col = np.array([rng.uniform(*rg) for rg in style.leaves], np.float32)
        _paint_tree(w, float(r), float(c), rad / mpp, float(hgt), float(bot), col, leaf,
                    sun_h, rng.uniform(0, 2 * math.pi, 2), math.radians(f.elev))
    return trees
