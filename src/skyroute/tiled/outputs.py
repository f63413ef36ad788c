"""The files of a tiled route: those of `skyroute plan` plus costmap.tif, a Cloud-Optimized
GeoTIFF of the full-resolution cost map for GIS tools.

Full-resolution data (costmap.tif, costmap.pgm, route.geojson, route.csv) are written
band by band or from the route's cells; the two pictures (route.png, panels.png) are drawn
on a preview of at most `PREVIEW_SIDE` pixels a side, since a 20,000² PNG helps nobody.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from skyroute.io.frames import MapFrame
from skyroute.io.images import encode_png
from skyroute.io.outputs import ros_origin, route_summary
from skyroute.io.rosmap import CostScale, costmap_values, costmap_yaml, encode_pgm
from skyroute.io.routes import route_csv, route_geojson, to_json
from skyroute.tiled.store import Scratch, bands
from skyroute.viz.pictures import panels_picture, route_picture
from skyroute.viz.route import panels_title

#: Largest side of route.png and panels.png in the tiled path (the map is subsampled).
PREVIEW_SIDE = 2048
PANELS_SIDE = 1024
#: Names of the tiled path's files (`skyroute.io.outputs.FILES` plus the COG).
COG = "costmap.tif"
ROWS = 512


def preview(arr: np.ndarray, side: int) -> tuple[np.ndarray, int]:
    """Every `step`-th pixel of a (mapped) map so that its longer side is at most `side`."""
    step = max(1, math.ceil(max(arr.shape[:2]) / side))
    return np.ascontiguousarray(arr[::step, ::step]), step


def cost_scale(cost: np.ndarray):
    """The finite min and max of a (mapped) cost map, read a band at a time."""
    lo, hi = np.inf, -np.inf
    for r0, r1 in bands(cost.shape[0], ROWS):
        band = np.asarray(cost[r0:r1])
        fin = band[np.isfinite(band)]
        if fin.size:
            lo, hi = min(lo, float(fin.min())), max(hi, float(fin.max()))
    return CostScale(0.0, 0.0) if lo > hi else CostScale(lo, hi)


def pgm_values(cost: np.ndarray, scale) -> np.ndarray:
    """costmap.pgm's values (`rosmap.costmap_values`) a band at a time, on one scale."""
    out = np.empty(cost.shape, np.uint8)
    for r0, r1 in bands(cost.shape[0], ROWS):
        out[r0:r1] = costmap_values(np.asarray(cost[r0:r1]), scale)[0]
    return out


def write_cog(path: Path, cost: np.ndarray, frame: MapFrame, scratch: Scratch) -> None:
    """The cost map as a float32 Cloud-Optimized GeoTIFF (deflate, 512² blocks, overviews;
    `inf` marks cells that may not be entered). Written band by band into a tiled GeoTIFF
    in `scratch`, then copied by GDAL's COG driver (which streams it)."""
    import rasterio
    from affine import Affine
    from rasterio.shutil import copy as rio_copy
    from rasterio.windows import Window

    h, w = cost.shape
    tmp = scratch.dir / "costmap-stage.tif"
    profile = {"driver": "GTiff", "height": h, "width": w, "count": 1, "dtype": "float32",
               "tiled": True, "blockxsize": 512, "blockysize": 512, "BIGTIFF": "IF_SAFER",
               "transform": Affine(*frame.transform)}
    if frame.crs is not None:
        profile["crs"] = frame.crs
    with rasterio.open(tmp, "w", **profile) as dst:
        for r0, r1 in bands(h, ROWS):
            dst.write(np.asarray(cost[r0:r1], dtype=np.float32)[None],
                      window=Window(0, r0, w, r1 - r0))
        dst.update_tags(skyroute="risk cost map; inf = may not be entered")
    rio_copy(tmp, path, driver="COG", COMPRESS="DEFLATE", PREDICTOR="3", BLOCKSIZE="512",
             BIGTIFF="IF_SAFER", OVERVIEW_RESAMPLING="AVERAGE")
    tmp.unlink()


def tiled_route_files(result, *, frame: MapFrame, metres_per_pixel: float,
                      inputs: dict | None = None, timings: dict | None = None
                      ) -> dict[str, bytes]:
    """Bytes of route.png, panels.png, route.geojson, route.csv, costmap.pgm, costmap.yaml and
    summary.json for a route planned on mapped (disk-backed) arrays."""
    perception, pred = result.perception, result.prediction
    cells = np.asarray(result.path.cells)
    scale = cost_scale(result.cost)
    resolution, origin = ros_origin(frame, perception.image.shape[0], metres_per_pixel)
    props = {"cost": float(result.path.cost), "lam": result.lam, "risk": result.risk,
             "perception": perception.perception, "inpainter": perception.inpainter,
             "length_m": float(result.path.length * metres_per_pixel)}
    files: dict[str, bytes] = {}
    img, step = preview(perception.image, PREVIEW_SIDE)
    files["route.png"] = encode_png(route_picture(img, cells // step))
    small, pstep = preview(perception.image, PANELS_SIDE)
    ood = getattr(perception, "ood", None)
    sub = (slice(None, None, pstep), slice(None, None, pstep))
    files["panels.png"] = encode_png(panels_picture(
        small, np.asarray(perception.mask[sub]), small, np.asarray(pred.labels[sub]),
        np.asarray(pred.uncertainty[sub]), np.asarray(result.cost[sub]), cells // pstep,
        mode=perception.perception, title=panels_title(result) + f" (every {pstep}th pixel)",
        warning=ood.headline() if ood is not None else None))
    files["route.geojson"] = route_geojson(cells, frame, props).encode()
    files["route.csv"] = route_csv(cells, frame, metres_per_pixel).encode()
    files["costmap.pgm"] = encode_pgm(pgm_values(result.cost, scale),
                                      "skyroute cost map: 0 free ... 254 lethal")
    files["costmap.yaml"] = costmap_yaml("costmap.pgm", resolution, origin, scale).encode()
    doc = route_summary(result, inputs=inputs, frame=frame, metres_per_pixel=metres_per_pixel,
                        costmap_scale={**scale.to_dict(), "resolution": resolution,
                                       "origin": list(origin)}, timings=timings)
    doc["files"] = [*files, "summary.json", COG]
    files["summary.json"] = (to_json(doc, indent=2) + "\n").encode()
    return files
