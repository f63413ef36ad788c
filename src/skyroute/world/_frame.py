"""The frame of a random city: the street grid's metric coordinates (u, v) of every cell,
its orientation and the sun (step 1 of `layout.generate_world`), and the value noise that
textures every step."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from skyroute.world.style import Style


def _noise(rng: np.random.Generator, n: int, cell_px: float) -> np.ndarray:
    """Smooth value noise in about [-1, 1] with features `cell_px` pixels across."""
    cell_px = max(float(cell_px), 1.0)
    g = max(2, int(math.ceil(n / cell_px)) + 2)
    small = rng.uniform(-1.0, 1.0, (g, g)).astype(np.float32)
    side = max(n, int(g * cell_px))
    big = cv2.resize(small, (side, side), interpolation=cv2.INTER_CUBIC)
    return np.ascontiguousarray(big[:n, :n])


def _fine(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.standard_normal((n, n), dtype=np.float32)


def _rot_vectors(theta: float):
    """Unit vectors of the u and v axes in image (row, col)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([s, c]), np.array([c, -s])


@dataclass
class _Frame:
    """The street grid's frame: metric coordinates (u, v) of every cell, the sun."""

    n: int
    mpp: float
    theta: float
    ou: float
    ov: float
    U: np.ndarray
    V: np.ndarray
    elev: float
    azim: float

    def to_px(self, uu: np.ndarray, vv: np.ndarray):
        """(u, v) in metres → (row, col) pixel-centre coordinates."""
        ct, st = math.cos(self.theta), math.sin(self.theta)
        cen = self.n / 2 - 0.5
        x = (uu - self.ou) * ct - (vv - self.ov) * st
        y = (uu - self.ou) * st + (vv - self.ov) * ct
        return y / self.mpp + cen, x / self.mpp + cen

    def rect(self, u0: float, u1: float, v0: float, v1: float, pad: float = 1.0):
        """The window of cells (a pair of slices) around the (u, v) rectangle, padded by
        `pad` pixels, or `None` when the rectangle misses the image."""
        rr, cc = self.to_px(np.array([u0, u0, u1, u1]), np.array([v0, v1, v0, v1]))
        n = self.n
        r0 = max(0, int(math.floor(rr.min() - pad)))
        r1 = min(n, int(math.ceil(rr.max() + pad)) + 1)
        c0 = max(0, int(math.floor(cc.min() - pad)))
        c1 = min(n, int(math.ceil(cc.max() + pad)) + 1)
        if r0 >= r1 or c0 >= c1:
            return None
        return (slice(r0, r1), slice(c0, c1))

    def normals(self) -> np.ndarray:
        """Outward wall normals in (row, col) of the faces u0, u1, v0, v1 of a box."""
        uvec, vvec = _rot_vectors(self.theta)
        return np.array([-uvec, uvec, -vvec, vvec], np.float32)


def _frame(rng: np.random.Generator, n: int, mpp: float, opts: dict, style: Style) -> _Frame:
    """Step 1: orientation of the street grid, the sun, the grid's offset."""
    if opts["rotation_deg"] is None:
        theta = 0.0 if rng.random() < 0.35 else float(rng.uniform(0.0, math.pi / 2))
    else:
        theta = math.radians(float(opts["rotation_deg"]))
    elev = float(opts["sun_elevation_deg"]) if opts["sun_elevation_deg"] is not None \
        else float(rng.uniform(*style.sun_elevation_deg))
    azim = float(opts["sun_azimuth_deg"]) if opts["sun_azimuth_deg"] is not None \
        else float(rng.uniform(0.0, 360.0))
    ou, ov = rng.uniform(0.0, 200.0, 2)
    xs = ((np.arange(n, dtype=np.float64) + 0.5) - n / 2) * mpp
    X, Y = np.meshgrid(xs, xs)
    ct, st = math.cos(theta), math.sin(theta)
    U = X * ct + Y * st + ou
    V = -X * st + Y * ct + ov
    return _Frame(n, mpp, theta, float(ou), float(ov), U, V, elev, azim)
