"""The files of one planned route, all or none: route.png, panels.png, route.geojson,
route.csv, costmap.pgm + costmap.yaml and summary.json.

`route_files` builds the files' bytes in memory from a `RouteResult` and its pictures,
drawn by `skyroute.viz.route` (pure: no disk; the viewer serves them as downloads);
`write_route_files` stages them in the output folder and moves them in only when all
were written, so an error never leaves a partial set behind.
"""

from __future__ import annotations

import os
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from skyroute import __version__
from skyroute.classes import NAMES, navigable
from skyroute.errors import SkyrouteError
from skyroute.io.frames import MapFrame
from skyroute.io.outdir import staged_dir
from skyroute.io.rosmap import costmap_values, costmap_yaml, encode_pgm
from skyroute.io.routes import route_csv, route_geojson, to_json

FILES = ("route.png", "panels.png", "route.geojson", "route.csv", "costmap.pgm",
         "costmap.yaml", "summary.json")


def ros_origin(frame: MapFrame, height: int, metres_per_pixel: float
               ) -> tuple[float, tuple[float, float]]:
    """`(resolution, origin)` for costmap.yaml: the raster's own frame when it is projected,
    north-up and square-pixelled in metres, else the local frame (origin 0, 0)."""
    a, _, _, _, e, _ = frame.transform
    if frame.georeferenced and frame.north_up and frame.units in ("m", "metre", "meter") \
            and np.isclose(a, -e):
        return float(a), frame.lower_left(height)
    return float(metres_per_pixel), (0.0, 0.0)


def route_summary(result: Any, *, inputs: dict | None = None, frame: MapFrame | None = None,
                  metres_per_pixel: float | None = None, costmap_scale: dict | None = None,
                  timings: dict | None = None) -> dict:
    """The summary.json content: inputs, route figures, timings, model cards."""
    path = result.path
    cells = np.asarray(path.cells)
    labels = np.asarray(result.prediction.labels)
    on_path = labels[cells[:, 0], cells[:, 1]]
    unc = np.asarray(result.prediction.uncertainty)[cells[:, 0], cells[:, 1]]
    perception = result.perception
    route = {
        "cost": float(path.cost),
        "length_px": float(path.length),
        "length_m": float(path.length * metres_per_pixel) if metres_per_pixel else None,
        "waypoints": int(len(cells)),
        "start": list(result.start),
        "goal": list(result.goal),
        "start_xy": [int(result.start[1]), int(result.start[0])],
        "goal_xy": [int(result.goal[1]), int(result.goal[0])],
        "predicted_navigable_fraction": float(navigable()[on_path].mean()),
        "mean_uncertainty_on_route": float(unc.mean()),
        "expanded_cells": int(getattr(path, "expanded", 0)),
    }
    ood = getattr(perception, "ood", None)
    return {
        "skyroute_version": __version__,
        "in_domain": None if ood is None else ood.in_domain,
        "ood_score": None if ood is None else ood.score,
        "ood": None if ood is None else ood.to_dict(),
        "coordinates": "cells are [row, col] from the top-left; *_xy are [x, y] = [col, row]",
        "inputs": {
            "requested_start": list(result.requested_start),
            "requested_goal": list(result.requested_goal),
            "requested_start_xy": [int(result.requested_start[1]),
                                   int(result.requested_start[0])],
            "requested_goal_xy": [int(result.requested_goal[1]), int(result.requested_goal[0])],
            "lam": result.lam,
            "risk": result.risk,
            "perception": perception.perception,
            "perception_chosen_by": perception.chosen_by,
            "inpainter": perception.inpainter,
            "masker": perception.masker,
            "samples": perception.samples,
            "seed": perception.seed,
            "class_costs": {n: float(c) for n, c in zip(NAMES, result.class_costs, strict=True)},
            "image_shape": list(perception.image.shape),
            "metres_per_pixel": metres_per_pixel,
            **(inputs or {}),
        },
        "route": route,
        "mask_fraction": float(np.mean(perception.mask)),
        "route_on_mask_fraction": float(np.asarray(perception.mask)[cells[:, 0],
                                                                    cells[:, 1]].mean()),
        "notes": list(result.notes),
        "timings_s": {k: round(float(v), 4) for k, v in (timings or result.timings).items()},
        "models": perception.models,
        "frame": frame.to_dict() if frame else None,
        "costmap": costmap_scale,
        "files": list(FILES),
    }


def route_files(result: Any, *, pictures: Mapping[str, bytes], frame: MapFrame,
                metres_per_pixel: float, inputs: dict | None = None,
                timings: dict | None = None, names: Collection[str] = FILES
                ) -> dict[str, bytes]:
    """Output files of a route as bytes, keyed by file name: those in `names` (default all
    of `FILES`), so that one download builds one file. The pictures (route.png, panels.png)
    come drawn, as PNG bytes in `pictures` (`skyroute.viz.route.route_pictures`)."""
    unknown = sorted(set(names) - set(FILES))
    if unknown:
        raise SkyrouteError(f"unknown route file {unknown[0]!r}; known: {', '.join(FILES)}")
    perception = result.perception
    cells = np.asarray(result.path.cells)
    values, scale = costmap_values(result.cost)
    resolution, origin = ros_origin(frame, perception.image.shape[0], metres_per_pixel)
    props = {"cost": float(result.path.cost), "lam": result.lam, "risk": result.risk,
             "perception": perception.perception, "inpainter": perception.inpainter,
             "length_m": float(result.path.length * metres_per_pixel)}

    def summary() -> bytes:
        doc = route_summary(result, inputs=inputs, frame=frame,
                            metres_per_pixel=metres_per_pixel,
                            costmap_scale={**scale.to_dict(), "resolution": resolution,
                                           "origin": list(origin)},
                            timings=timings)
        return (to_json(doc, indent=2) + "\n").encode()

    makers = {
        "route.png": lambda: pictures["route.png"],
        "panels.png": lambda: pictures["panels.png"],
        "route.geojson": lambda: route_geojson(cells, frame, props).encode(),
        "route.csv": lambda: route_csv(cells, frame, metres_per_pixel).encode(),
        "costmap.pgm": lambda: encode_pgm(values, "skyroute cost map: 0 free ... 254 lethal"),
        "costmap.yaml": lambda: costmap_yaml("costmap.pgm", resolution, origin, scale).encode(),
        "summary.json": summary,
    }
    return {name: makers[name]() for name in FILES if name in names}


def write_route_files(files: Mapping[str, bytes], directory: str | os.PathLike) -> list[Path]:
    """Write the files (`route_files`) into `directory`, all or none (see module
    docstring)."""
    with staged_dir(directory) as out:
        for name, data in files.items():
            out.write_bytes(name, data)
    return [Path(directory) / n for n in files]
