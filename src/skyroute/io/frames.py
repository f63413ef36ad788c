"""Where pixels are in the world: one affine map from `(row, col)` to map coordinates.

Every output that carries coordinates (CSV waypoints, GeoJSON, the ROS cost map's origin)
uses the same `MapFrame`, so a waypoint in `route.csv` is the same point in the nav2 map
frame of `costmap.yaml`. Without georeferencing the frame is local: x east and y north in
metres, origin at the image's lower-left corner, exactly the frame ROS map_server gives a map
whose `origin` is `[0, 0, 0]`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.io.crs import reproject_points

WGS84_NAMES = {"EPSG:4326", "OGC:CRS84", "WGS84", "CRS84"}


@dataclass(frozen=True)
class MapFrame:
    """Affine pixel → map transform in GDAL order: for a pixel *corner* `(row, col)`,
    `x = a·col + b·row + c` and `y = d·col + e·row + f`. Pixel centres are at `+0.5`.

    `crs` is `None` for a local metric frame, else a CRS string rasterio understands
    (`"EPSG:32633"`, WKT). `units` names the map units (`"m"`, `"degree"`, …).
    """

    transform: tuple[float, float, float, float, float, float]
    crs: str | None = None
    units: str = "m"

    @classmethod
    def local(cls, height: int, resolution: float) -> MapFrame:
        """The local frame: x east, y north, metres, origin at the lower-left image corner."""
        if not (math.isfinite(resolution) and resolution > 0):
            raise SkyrouteError(f"resolution must be a positive number of metres, got {resolution}")
        r = float(resolution)
        return cls((r, 0.0, 0.0, 0.0, -r, height * r), None, "m")

    @property
    def georeferenced(self) -> bool:
        return self.crs is not None

    @property
    def is_wgs84(self) -> bool:
        return self.crs is not None and self.crs.strip().upper() in WGS84_NAMES

    @property
    def north_up(self) -> bool:
        """True when rows run south and columns east with no rotation (a ROS map can say so)."""
        a, b, _, d, e, _ = self.transform
        return b == 0.0 and d == 0.0 and a > 0.0 and e < 0.0

    @property
    def pixel_size(self) -> float:
        """Side of a pixel in map units (the square root of the pixel's area)."""
        a, b, _, d, e, _ = self.transform
        return math.sqrt(abs(a * e - b * d))

    def cells_to_xy(self, cells: np.ndarray) -> np.ndarray:
        """`(N,2)` float64 map coordinates `(x, y)` of the centres of `(N,2)` cells `(row, col)`."""
        cells = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
        a, b, c, d, e, f = self.transform
        rows, cols = cells[:, 0] + 0.5, cells[:, 1] + 0.5
        return np.stack([a * cols + b * rows + c, d * cols + e * rows + f], axis=1)

    def xy_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """The `(row, col)` of the pixel containing map point `(x, y)` (may be off the image)."""
        a, b, c, d, e, f = self.transform
        det = a * e - b * d
        if det == 0:
            raise SkyrouteError("the raster's transform is degenerate (zero pixel area)")
        dx, dy = x - c, y - f
        col = (e * dx - b * dy) / det
        row = (-d * dx + a * dy) / det
        return int(math.floor(row)), int(math.floor(col))

    def lower_left(self, height: int) -> tuple[float, float]:
        """Map coordinates of the lower-left image corner (the ROS map origin); north-up only."""
        a, _, c, _, e, f = self.transform
        return c, f + e * height

    def to_wgs84(self, xy: np.ndarray) -> np.ndarray:
        """`(N,2)` longitude, latitude (degrees, WGS84) of map points; needs the `[geo]` extra
        unless the frame already is WGS84."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.crs is None:
            raise SkyrouteError("a local frame has no real-world position")
        if self.is_wgs84:
            return xy.copy()
        return reproject_points(xy, self.crs, "EPSG:4326")

    def to_dict(self) -> dict:
        return {"transform": list(self.transform), "crs": self.crs, "units": self.units}
