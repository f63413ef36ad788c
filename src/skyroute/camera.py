"""The drone's pinhole camera: straight down from altitude A, square image, given field of view.

All geometry in skyroute derives from one fact: a point at height `h` above the ground
position `p` (pixels, relative to the image centre) appears in the image at
`p * A / (A - h)`. Ground points (`h = 0`) land on the same pixel in the perspective and
the orthographic view; everything standing up leans outward from the image centre.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from skyroute.errors import SkyrouteError


@dataclass(frozen=True)
class Camera:
    """A nadir pinhole camera.

    Parameters
    ----------
    altitude_m
        Height of the camera above the ground, metres.
    fov_deg
        Full field of view across the (square) image, degrees.
    size
        Image side in pixels; the ground grid has the same resolution.
    """

    altitude_m: float
    fov_deg: float
    size: int

    def __post_init__(self) -> None:
        if isinstance(self.size, bool) or not isinstance(self.size, (int, np.integer)):
            raise SkyrouteError(f"size must be an integer number of pixels, got {self.size!r}")
        if self.size <= 0:
            raise SkyrouteError(f"size must be > 0 pixels, got {self.size}")
        if not (math.isfinite(self.altitude_m) and self.altitude_m > 0):
            raise SkyrouteError(f"altitude_m must be > 0, got {self.altitude_m}")
        if not (0 < self.fov_deg < 170):
            raise SkyrouteError(f"fov_deg must be in (0, 170), got {self.fov_deg}")

    @classmethod
    def from_gsd(cls, altitude_m: float, gsd_m: float, size: int) -> Camera:
        """The camera whose ground sampling distance at height 0 is `gsd_m` metres/pixel."""
        if not (gsd_m > 0):
            raise SkyrouteError(f"gsd_m must be > 0, got {gsd_m}")
        if not (altitude_m > 0):
            raise SkyrouteError(f"altitude_m must be > 0, got {altitude_m}")
        fov = 2.0 * math.degrees(math.atan(size * gsd_m / (2.0 * altitude_m)))
        return cls(float(altitude_m), fov, int(size))

    @property
    def metres_per_pixel(self) -> float:
        """Ground sampling distance at height 0 (metres per pixel)."""
        width = 2.0 * self.altitude_m * math.tan(math.radians(self.fov_deg) / 2.0)
        return width / self.size

    @property
    def centre(self) -> float:
        """Image centre in continuous pixel coordinates (pixel `i` spans `[i, i+1)`)."""
        return self.size / 2.0

    def scale(self, height_m: float | np.ndarray) -> float | np.ndarray:
        """Magnification `A / (A - h)` of a point at height `h` relative to the ground."""
        h = np.asarray(height_m, dtype=np.float64)
        if np.any(h >= self.altitude_m):
            raise SkyrouteError(
                f"height {float(np.max(h))} m is not below the camera altitude {self.altitude_m} m"
            )
        out = self.altitude_m / (self.altitude_m - h)
        return float(out) if out.ndim == 0 else out

    def project(self, r: float | np.ndarray, c: float | np.ndarray,
                height_m: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image position (row, col; pixel-centre coordinates) of the world point above the centre
        of ground pixel (r, c) at height `height_m`."""
        s = self.scale(height_m)
        k = self.centre - 0.5  # pixel-centre coordinate of the optical axis
        r = np.asarray(r, dtype=np.float64)
        c = np.asarray(c, dtype=np.float64)
        return k + (r - k) * s, k + (c - k) * s

    def lean_px(self, height_m: float | np.ndarray, r: float | np.ndarray,
                c: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Displacement (d_row, d_col) in pixels of a point at `height_m` above ground pixel
        (r, c): how far its top leans outward. Zero at the image centre, grows with height and
        distance from the centre, shrinks with altitude."""
        pr, pc = self.project(r, c, height_m)
        return pr - np.asarray(r, dtype=np.float64), pc - np.asarray(c, dtype=np.float64)

    def max_lean_px(self, height_m: float) -> float:
        """Largest lean (pixels) of something `height_m` tall anywhere in the image (corner)."""
        half_diag = (self.size / 2.0) * math.sqrt(2.0)
        return half_diag * (self.scale(height_m) - 1.0)

    def to_dict(self) -> dict:
        """JSON-ready description, with the derived ground sampling distance for readers."""
        d = asdict(self)
        d["size"] = int(d["size"])
        d["metres_per_pixel"] = self.metres_per_pixel
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        """Inverse of `to_dict` (extra keys such as `metres_per_pixel` are ignored).

        Examples
        --------
        >>> Camera.from_dict({"altitude_m": 100, "fov_deg": 60, "size": 512}).size
        512
        >>> Camera.from_dict({"altitude_m": 100, "fov_deg": 60, "size": True})
        Traceback (most recent call last):
        ...
        skyroute.errors.SkyrouteError: bad camera description: size must be a whole number ...True
        """
        if not isinstance(d, dict):
            raise SkyrouteError(f"bad camera description: not an object: {d!r}")
        if "size" not in d:
            raise SkyrouteError("bad camera description: no size (the photo's side in pixels)")
        size = d["size"]
        whole = isinstance(size, int) or (isinstance(size, float) and size.is_integer())
        if isinstance(size, bool) or not whole:  # not 128.7, "128", true
            raise SkyrouteError("bad camera description: size must be a whole number of "
                                f"pixels, got {size!r}")
        try:
            return cls(float(d["altitude_m"]), float(d["fov_deg"]), int(size))
        except (KeyError, TypeError, ValueError) as e:
            raise SkyrouteError(f"bad camera description {d!r}: {e}") from None
