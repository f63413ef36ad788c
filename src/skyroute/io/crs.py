"""Coordinate reference systems (the optional `[geo]` extra, rasterio): points from one CRS
to another. `frames` and `geotiff` both import it, so neither imports the other back."""

from __future__ import annotations

import numpy as np

from skyroute.errors import SkyrouteError


def require_rasterio():
    """The `rasterio` module, or a one-line error naming the extra that installs it.

    Examples
    --------
    >>> require_rasterio().__name__
    'rasterio'
    """
    try:
        import rasterio  # rasterio: GDAL's load kept off the start-up path
    except ImportError:
        raise SkyrouteError(
            "GeoTIFF support needs the optional extra: pip install 'skyroute[geo]' (rasterio)"
        ) from None
    return rasterio


def reproject_points(xy: np.ndarray, src_crs: str, dst_crs: str) -> np.ndarray:
    """`(N,2)` points from one CRS to another (rasterio's PROJ).

    Examples
    --------
    >>> reproject_points(np.array([[500000.0, 0.0]]), "EPSG:32633", "EPSG:4326").round(6)
    array([[15.,  0.]])
    """
    require_rasterio()
    from rasterio.errors import CRSError  # rasterio, as above
    from rasterio.warp import transform

    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    try:
        xs, ys = transform(src_crs, dst_crs, xy[:, 0].tolist(), xy[:, 1].tolist())
    except CRSError as e:
        raise SkyrouteError(
            f"cannot convert coordinates from {src_crs} to {dst_crs}: {e}") from None
    return np.stack([np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)], axis=1)
