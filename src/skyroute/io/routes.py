"""Routes as files other tools read: GeoJSON (RFC 7946) and CSV waypoints.

Both are built as text by pure functions (`route_geojson`, `route_csv`) so they can be
checked without touching disk; the pipeline's CLI writes them atomically.
"""

from __future__ import annotations

import io
import json
import math

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.io.frames import MapFrame


def _check_cells(cells: np.ndarray) -> np.ndarray:
    cells = np.asarray(cells)
    if cells.ndim != 2 or cells.shape[1] != 2 or len(cells) == 0:
        raise SkyrouteError(f"a route needs (N,2) cells with N >= 1, got shape {cells.shape}")
    return cells.astype(np.int64)


def step_lengths(cells: np.ndarray) -> np.ndarray:
    """`(N,)` cumulative length in pixels along a grid route (1 straight, √2 diagonal)."""
    cells = _check_cells(cells)
    steps = np.hypot(*np.diff(cells, axis=0).T.astype(np.float64)) if len(cells) > 1 \
        else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _json_safe(value):
    """Replace non-finite floats (invalid in JSON) by strings such as "inf"."""
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def to_json(value, **kwargs) -> str:
    """Strict JSON text (no NaN/Infinity tokens) of nested dicts/lists/numpy values."""
    return json.dumps(_json_safe(value), allow_nan=False, **kwargs)


def route_geojson(cells: np.ndarray, frame: MapFrame, properties: dict | None = None) -> str:
    """GeoJSON text: a FeatureCollection holding the route as one LineString Feature.

    With a georeferenced frame, positions are `[longitude, latitude]` in WGS84 as RFC 7946
    requires. With a local frame there is no position on Earth; positions are then the
    local map frame's `[x, y]` in metres (the frame of `costmap.yaml`), and the feature's
    `coordinate_frame` property says so. A one-cell route repeats its point, since a
    LineString needs two positions.
    """
    cells = _check_cells(cells)
    xy = frame.cells_to_xy(cells)
    if frame.georeferenced:
        pos = frame.to_wgs84(xy)
        ndigits, coord_frame = WGS84_DIGITS, "WGS84 longitude, latitude (degrees)"
    else:
        pos, ndigits, coord_frame = xy, 4, "local map frame x east, y north (metres)"
    if not np.all(np.isfinite(pos)):
        raise SkyrouteError("route coordinates could not be converted to WGS84")
    coords = [[round(float(x), ndigits), round(float(y), ndigits)] for x, y in pos]
    if len(coords) == 1:
        coords = coords * 2
    props = {"name": "skyroute route", "coordinate_frame": coord_frame,
             "start_cell": cells[0].tolist(), "goal_cell": cells[-1].tolist(),
             "waypoints": int(len(cells))}
    props.update(properties or {})
    bbox = [min(c[0] for c in coords), min(c[1] for c in coords),
            max(c[0] for c in coords), max(c[1] for c in coords)]
    feature = {"type": "Feature", "bbox": bbox,
               "geometry": {"type": "LineString", "coordinates": coords},
               "properties": props}
    return to_json({"type": "FeatureCollection", "bbox": bbox, "features": [feature]}) + "\n"


#: Decimals of WGS84 degrees in route.geojson (1e-8 degrees: about 1 mm).
WGS84_DIGITS = 8


def xy_digits(frame: MapFrame) -> int:
    """Decimals for map x, y in route.csv: at least 6, at least the GeoJSON's for degrees
    (EPSG:4326), and enough that a tenth of a pixel shows, so neighbouring waypoints never
    share coordinates however fine the raster.

    Examples
    --------
    >>> xy_digits(MapFrame.local(10, 0.25))
    6
    >>> xy_digits(MapFrame((1e-6, 0.0, 55.0, 0.0, -1e-6, 25.0), "EPSG:4326", "degree"))
    8
    """
    size = abs(float(frame.pixel_size))
    fine = math.ceil(-math.log10(size / 10)) if 0 < size < math.inf else 0
    return max(6, WGS84_DIGITS if frame.is_wgs84 else 0, min(fine, 15))


def route_csv(cells: np.ndarray, frame: MapFrame, metres_per_pixel: float | None = None) -> str:
    """CSV text of the waypoints: `index,row,col,x,y,distance` (+ `lon,lat` if georeferenced).

    `x, y` are the cell centre in the map frame (local metres, or the raster's map units);
    `distance` is the length along the route so far, in metres when `metres_per_pixel` is
    known, else in pixels.
    """
    cells = _check_cells(cells)
    xy = frame.cells_to_xy(cells)
    dist = step_lengths(cells) * (metres_per_pixel if metres_per_pixel else 1.0)
    lonlat = frame.to_wgs84(xy) if frame.georeferenced and not frame.is_wgs84 else None
    out = io.StringIO()
    header = ["index", "row", "col", "x", "y", "distance_m" if metres_per_pixel else "distance_px"]
    if lonlat is not None:
        header += ["lon", "lat"]
    out.write(",".join(header) + "\n")
    nd = xy_digits(frame)
    for i, ((r, c), (x, y), d) in enumerate(zip(cells, xy, dist, strict=True)):
        row = [str(i), str(int(r)), str(int(c)), f"{x:.{nd}f}", f"{y:.{nd}f}", f"{d:.4f}"]
        if lonlat is not None:
            row += [f"{lonlat[i, 0]:.8f}", f"{lonlat[i, 1]:.8f}"]
        out.write(",".join(row) + "\n")
    return out.getvalue()
