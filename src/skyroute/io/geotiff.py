"""GeoTIFF input (the optional `[geo]` extra, rasterio): pixels plus where they are on Earth.

With a georeferenced image, start and goal may be given in the raster's map coordinates,
and routes are written in real-world coordinates (WGS84 in GeoJSON, as RFC 7946 requires).
"""

from __future__ import annotations

import importlib.util
import os
import warnings
from pathlib import Path

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.io.atomic import atomic_path
from skyroute.io.crs import require_rasterio
from skyroute.io.files import check_readable
from skyroute.io.frames import MapFrame
from skyroute.io.images import MAX_PIXELS, MIN_SIDE

GEOTIFF_SUFFIXES = (".tif", ".tiff", ".gtiff")


def have_rasterio() -> bool:
    """Whether the `[geo]` extra is installed."""
    return importlib.util.find_spec("rasterio") is not None


def is_geotiff_path(path: str | os.PathLike) -> bool:
    return Path(path).suffix.lower() in GEOTIFF_SUFFIXES


def read_geotiff(path: str | os.PathLike, *, max_pixels: int = MAX_PIXELS
                 ) -> tuple[np.ndarray, MapFrame | None]:
    """Read a (Geo)TIFF as `uint8 (H,W,3)` RGB and its `MapFrame` (`None` if it has no CRS).

    Bands: 1 → grey repeated, ≥ 3 → the first three. Non-uint8 data is rescaled from its
    min…max to 0…255 (ignoring nodata).
    """
    rasterio = require_rasterio()
    from rasterio.errors import NotGeoreferencedWarning, RasterioError  # rasterio

    path = check_readable(path, "image file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            src = rasterio.open(path)
        with src:
            h, w = src.height, src.width
            if h * w > max_pixels:
                raise SkyrouteError(
                    f"image is too large: {path} is {w}x{h} pixels, at most {max_pixels} allowed"
                )
            if min(h, w) < MIN_SIDE:
                raise SkyrouteError(f"image is too small: {path} is {w}x{h} pixels")
            bands = [1, 1, 1] if src.count < 3 else [1, 2, 3]
            data = src.read(bands, masked=True)
            frame = frame_of(src)
    except SkyrouteError:
        raise
    except (RasterioError, OSError, ValueError) as e:
        raise SkyrouteError(f"cannot read GeoTIFF {path}: {e}") from None
    return to_uint8_rgb(data), frame


def frame_of(src) -> MapFrame | None:
    """The `MapFrame` of an open rasterio dataset (`None` when it has no CRS)."""
    crs, t = src.crs, src.transform
    if crs is None:
        return None
    units = "degree" if crs.is_geographic else (crs.linear_units or "m")
    return MapFrame((t.a, t.b, t.c, t.d, t.e, t.f), crs.to_string(), units)


def value_range(data: np.ma.MaskedArray) -> tuple[float, float]:
    """Finite min and max of masked band data (0, 1 when there is none)."""
    valid = data.compressed().astype(np.float64)
    valid = valid[np.isfinite(valid)]
    return (float(valid.min()), float(valid.max())) if valid.size else (0.0, 1.0)


def to_uint8_rgb(data: np.ma.MaskedArray, lo: float | None = None,
                  hi: float | None = None) -> np.ndarray:
    """`(3,H,W)` masked band data → `(H,W,3)` uint8; non-uint8 data is rescaled from
    `lo…hi` (default: its own finite range; a windowed reader passes the whole image's).

    Examples
    --------
    >>> bands = np.ma.masked_array(np.array([[[0.0, 0.5, 1.0]]] * 3))
    >>> to_uint8_rgb(bands)[0].tolist()
    [[0, 0, 0], [128, 128, 128], [255, 255, 255]]
    """
    if data.dtype == np.uint8:
        arr = np.ma.filled(data, 0)
    else:
        if lo is None or hi is None:
            lo, hi = value_range(data)
        f = np.ma.filled(data.astype(np.float64), lo)
        f = np.nan_to_num(f, nan=lo, posinf=hi, neginf=lo)
        arr = np.zeros(f.shape) if hi <= lo else (f - lo) / (hi - lo) * 255.0
        arr = arr.round().clip(0, 255).astype(np.uint8)
    return np.ascontiguousarray(np.transpose(arr, (1, 2, 0)))


def write_geotiff(path: str | os.PathLike, image: np.ndarray, frame: MapFrame) -> None:
    """Write an RGB uint8 GeoTIFF (used by tests and examples to make georeferenced input)."""
    rasterio = require_rasterio()
    from affine import Affine  # rasterio's own dependency, loaded with it

    image = np.asarray(image, dtype=np.uint8)
    h, w = image.shape[:2]
    with atomic_path(path) as tmp, rasterio.open(
        tmp, "w", driver="GTiff", height=h, width=w, count=3, dtype="uint8",
        crs=frame.crs, transform=Affine(*frame.transform),
    ) as dst:
        dst.write(np.transpose(image, (2, 0, 1)))
