"""Windowed input: an image of any size spooled into a disk-backed `uint8 (H,W,3)` array one
band of rows at a time, so that no more than a band of pixels is ever in memory.

GeoTIFFs are read by windows with rasterio (the `[geo]` extra), their georeferencing kept.
PNG and JPEG go through the same path: GDAL's PNG and JPEG drivers decode scanline by
scanline, so reading bands top to bottom streams the file once. Without rasterio a PNG or
JPEG is decoded whole with Pillow (the image is then in memory once, while it is spooled).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from skyroute.errors import SkyrouteError
from skyroute.io import geotiff
from skyroute.io.files import check_readable
from skyroute.io.frames import MapFrame
from skyroute.io.geotiff import frame_of, to_uint8_rgb, value_range
from skyroute.io.images import read_image
from skyroute.limits import MIN_SIDE
from skyroute.tiled.store import Scratch, bands

#: The largest image the tiled path takes: the planner indexes cells with 32-bit integers.
MAX_TILED_PIXELS = 2**31 - 1
#: Rows read per band while spooling, and GDAL's block cache meanwhile (MB).
SPOOL_ROWS = 256
GDAL_CACHE_MB = 64


@dataclass(frozen=True)
class Spooled:
    """An image spooled into `scratch` as the array "image" `(H,W,3)` uint8."""

    shape: tuple[int, int]
    frame: MapFrame | None
    reader: str


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """`(height, width)` from the file's header only: Pillow first for anything but a
    TIFF (`plan` asks this of every photo, and importing rasterio alone costs more than
    reading a PNG's header), rasterio for a TIFF or what Pillow cannot open, when it is
    installed."""
    path = _check_file(path)
    if not (geotiff.is_geotiff_path(path) and geotiff.have_rasterio()):
        try:
            with warnings.catch_warnings():  # a header only: the size limits come later
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                with Image.open(path) as im:
                    return int(im.height), int(im.width)
        except (OSError, ValueError, Image.DecompressionBombError) as e:
            if not geotiff.have_rasterio():
                raise SkyrouteError(f"cannot read image {path}: {e}") from None
    with _open_rasterio(path) as src:
        return int(src.height), int(src.width)


def spool_image(path: str | os.PathLike, scratch: Scratch, *,
                max_pixels: int = MAX_TILED_PIXELS) -> Spooled:
    """Copy an image into `scratch` ("image", `(H,W,3)` uint8), a band at a time.

    Raises `SkyrouteError` (one line) for a missing, unreadable, too small or too large file.
    """
    path = _check_file(path)
    if geotiff.have_rasterio():
        return _spool_rasterio(path, scratch, max_pixels)
    image = read_image(path, max_pixels=max_pixels)
    h, w = image.shape[:2]
    scratch.create("image", (h, w, 3), np.uint8)
    out = scratch.rows("image", 0, h, write=True)
    out[:] = image
    out.flush()
    del out
    return Spooled((h, w), None, "pillow (whole image)")


def _check_file(path) -> Path:
    return check_readable(path, "image file")


def _open_rasterio(path: Path):
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            return rasterio.open(path)
    except (RasterioError, OSError, ValueError) as e:
        raise SkyrouteError(f"cannot read image {path}: {e}") from None


def _spool_rasterio(path: Path, scratch: Scratch, max_pixels: int) -> Spooled:
    import rasterio
    from rasterio.errors import RasterioError
    from rasterio.windows import Window

    try:
        # GDAL's block cache (5 % of RAM by default) would otherwise keep every band read
        with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB), _open_rasterio(path) as src:
            h, w = int(src.height), int(src.width)
            if h * w > max_pixels:
                raise SkyrouteError(f"image is too large: {path} is {w}x{h} pixels, at most "
                                    f"{max_pixels} allowed")
            if min(h, w) < MIN_SIDE:
                raise SkyrouteError(f"image is too small: {path} is {w}x{h} pixels")
            idx = [1, 1, 1] if src.count < 3 else [1, 2, 3]
            windows = [Window(0, r0, w, r1 - r0) for r0, r1 in bands(h, SPOOL_ROWS)]
            lo = hi = None
            if np.dtype(src.dtypes[0]) != np.uint8:  # rescale by the whole image's range
                ranges = [value_range(src.read(idx, window=win, masked=True))
                          for win in windows]
                lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
            scratch.create("image", (h, w, 3), np.uint8)
            for (r0, r1), win in zip(bands(h, SPOOL_ROWS), windows, strict=True):
                out = scratch.rows("image", r0, r1, write=True)
                out[:] = to_uint8_rgb(src.read(idx, window=win, masked=True), lo, hi)
                out.flush()
                del out
            frame = frame_of(src)
            driver = src.driver
    except SkyrouteError:
        raise
    except (RasterioError, OSError, ValueError) as e:
        raise SkyrouteError(f"cannot read image {path}: {e}") from None
    return Spooled((h, w), frame, f"rasterio windows ({driver})")
