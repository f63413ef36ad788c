"""Vehicles of a random city (step 8 of `layout.generate_world`): cars and vans parked
along kerbs and in lots, a few moving in lanes."""

from __future__ import annotations

import numpy as np

from skyroute.world._blocks import _Blocks
from skyroute.world._frame import _Frame
from skyroute.world._streets import _Streets
from skyroute.world.grid import VEHICLE, WATER, World
from skyroute.world.style import Style


def _vehicles(rng: np.random.Generator, w: World, f: _Frame, s: _Streets, b: _Blocks,
              style: Style, opts: dict) -> list[tuple]:
    """Step 8: cars and vans parked along kerbs and in lots, a few moving in lanes."""
    veh_k = float(opts["vehicle_density"]) * style.vehicle_k
    U, V = f.U, f.V
    gl = w.ground_labels
    car_cols = np.array([[235, 235, 235], [30, 30, 32], [170, 172, 175], [110, 112, 115],
                         [160, 30, 30], [40, 60, 130], [25, 35, 70], [200, 200, 195],
                         [90, 70, 50], [60, 100, 70]], np.float32)
    cars: list[tuple] = []  # (cu, cv, along_u, length, width, height)

    def car_at(cu: float, cv: float, along_u: bool) -> None:
        van = rng.random() < 0.12
        length = rng.uniform(5.2, 6.0) if van else rng.uniform(4.1, 4.9)
        width = rng.uniform(1.95, 2.2) if van else rng.uniform(1.75, 1.95)
        height = rng.uniform(2.0, 2.5) if van else rng.uniform(1.4, 1.6)
        cars.append((cu, cv, along_u, length, width, height))

    vmin, vmax, umin, umax = V.min(), V.max(), U.min(), U.max()
    for lines, others, lo, hi, along_u in (
        ((s.ru, s.rwu, s.rsu), (s.rv, s.rwv, s.rsv), vmin, vmax, False),
        ((s.rv, s.rwv, s.rsv), (s.ru, s.rwu, s.rsu), umin, umax, True),
    ):
        cen_l, wid_l, _ = lines
        cen_o, wid_o, sw_o = others
        pres = s.pres_v if along_u else s.pres_u
        for i in range(len(cen_l)):
            half = wid_l[i] / 2
            for side in (-1.0, 1.0):
                if half >= 4.5 and half < 6.0:
                    p_park, off = 0.55, half - 1.2
                else:
                    p_park, off = 0.12, half - 1.0
                for t in np.arange(lo - 5, hi + 5, 6.2):
                    if rng.random() > p_park * veh_k:
                        continue
                    t2 = t + rng.uniform(-0.4, 0.4)
                    seg = int(np.searchsorted(cen_o, t2))
                    if not pres[i, min(seg, pres.shape[1] - 1)]:
                        continue
                    j = int(np.argmin(np.abs(cen_o - t2)))
                    if abs(t2 - cen_o[j]) < wid_o[j] / 2 + sw_o[j] + 6:
                        continue
                    o = cen_l[i] + side * off
                    car_at(t2, o, True) if along_u else car_at(o, t2, False)
            # moving traffic in lanes
            for t in np.arange(lo - 5, hi + 5, 9.0):
                if rng.random() > 0.07 * veh_k:
                    continue
                seg = int(np.searchsorted(cen_o, t))
                if not pres[i, min(seg, pres.shape[1] - 1)]:
                    continue
                o = cen_l[i] + rng.choice([-1, 1]) * (half / 4 if half >= 6 else half / 2 - 0.2)
                j = int(np.argmin(np.abs(cen_o - t)))
                if abs(t - cen_o[j]) < wid_o[j] / 2 + 1.0:
                    continue
                car_at(t, o, True) if along_u else car_at(o, t, False)
    # parking lots
    for i, j in b.keys():
        if b.btype[i, j] != 2:
            continue
        u0, u1, v0, v1 = b.extent(s, i, j)
        for a in np.arange(u0 + 1.3, u1 - 1.3, 2.6):
            for row0 in np.arange(v0, v1 - 5.5, 13.0):
                for vc in (row0 + 3.0, row0 + 10.0):
                    if vc + 2.5 < v1 and rng.random() < 0.5 * veh_k:
                        cars.append((a, vc, False, rng.uniform(4.1, 4.8),
                                     rng.uniform(1.75, 1.9), rng.uniform(1.4, 1.6)))
    nrm_tab = f.normals()
    for (cu, cvv, along_u, length, width, height) in cars:
        hu, hv = (length / 2, width / 2) if along_u else (width / 2, length / 2)
        sub = f.rect(cu - hu, cu + hu, cvv - hv, cvv + hv)
        if sub is None:
            continue
        uu, vv = U[sub], V[sub]
        inside = (np.abs(uu - cu) < hu) & (np.abs(vv - cvv) < hv) & \
            (w.low_h[sub] == 0) & (gl[sub] != WATER)
        if not inside.any():
            continue
        col = car_cols[rng.integers(len(car_cols))] * rng.uniform(0.9, 1.08)
        t = ((uu - cu) / length) if along_u else ((vv - cvv) / length)
        if rng.random() < 0.5:
            t = -t
        glass = ((t > 0.12) & (t < 0.3)) | ((t < -0.28) & (t > -0.4))
        body = np.where(glass[..., None], np.array([35.0, 40.0, 48.0]), col[None, None, :])
        dist = np.stack([uu - (cu - hu), (cu + hu) - uu, vv - (cvv - hv), (cvv + hv) - vv])
        side = np.argmin(dist, axis=0)
        w.low_h[sub][inside] = height
        w.low_cls[sub][inside] = VEHICLE
        gl[sub][inside] = VEHICLE
        w.low_rgb[sub][inside] = body[inside]
        w.wall_rgb[sub][inside] = col * 0.7
        w.normal[sub][inside] = nrm_tab[side[inside]]
    return cars
