"""Request parameters are untrusted: every one is named, bounded and checked here, with
`skyroute plan`'s own parsers, before anything runs. A mistake is a `SkyrouteError` whose
message the API returns as `{"error": …}` with HTTP 400.
"""

from __future__ import annotations

import json
from collections.abc import Iterable

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.observe import class_ids
from skyroute.parsing import map_cell, parse_number, parse_pair
from skyroute.pipeline import DEFAULT_LAMBDA
from skyroute.planning import check_cell, check_lambda
from skyroute.web.viewer import LAMBDA_MAX, RouteQuery, Viewer

#: Longest value a parameter may have (a cell "4095,4095" is 9 characters, map
#: coordinates at full float precision about 36).
MAX_VALUE = 64
#: Most parameters one request may carry.
MAX_PARAMS = 12
ROUTE_PARAMS = ("start", "goal", "coords", "lam", "risk", "perception", "snap")
#: `v`: the page's cache-buster (the observations' generation), not read.
LAYER_PARAMS = ("lam", "risk", "perception", "v")
#: Most cells one POST /api/observe may carry (a 10 m sensor disc at 0.25 m/px is about
#: 5,000 cells), and the largest body it may have (bytes).
MAX_OBSERVED = 100_000
MAX_BODY = 4 * 1024 * 1024
FLAGS = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}


def params(items: Iterable[tuple[str, str]], allowed: Iterable[str]) -> dict[str, str]:
    """The parameters as a dict, refusing unknown, repeated, too many or too long ones."""
    allowed = tuple(allowed)
    out: dict[str, str] = {}
    for i, (key, value) in enumerate(items):
        if i >= MAX_PARAMS:
            raise SkyrouteError(f"too many parameters (at most {MAX_PARAMS})")
        if key not in allowed:
            raise SkyrouteError(f"unknown parameter {key[:MAX_VALUE]!r}; known: "
                                f"{', '.join(allowed) or 'none'}")
        if key in out:
            raise SkyrouteError(f"parameter {key!r} is given twice")
        if len(value) > MAX_VALUE:
            raise SkyrouteError(f"parameter {key!r} is too long (at most {MAX_VALUE} "
                                "characters)")
        out[key] = value
    return out


def lam_of(p: dict[str, str]) -> float:
    """λ from `lam` (default: the pipeline's), a number in 0..`LAMBDA_MAX`."""
    if "lam" not in p:
        return DEFAULT_LAMBDA
    return check_lambda(parse_number(p["lam"], "lam", minimum=0.0, maximum=LAMBDA_MAX))


def cell_of(p: dict[str, str], key: str, viewer: Viewer) -> tuple[int, int]:
    """A required cell inside the photo: `row,col`, or with `coords=map` the `x,y` of a
    georeferenced photo's map coordinates (as `skyroute plan --coords map`)."""
    if key not in p:
        raise SkyrouteError(f"missing parameter {key!r} (row,col)")
    coords = p.get("coords", "pixel")
    if coords == "pixel":
        return check_cell(parse_pair(p[key], key), viewer.shape, key)
    if coords != "map":
        raise SkyrouteError(f"coords must be pixel or map, got {coords!r}")
    if not viewer.frame.georeferenced:
        raise SkyrouteError("coords=map needs a georeferenced GeoTIFF photo")
    return map_cell(viewer.frame, parse_pair(p[key], key, integers=False), viewer.shape, key)


def route_query(items: Iterable[tuple[str, str]], viewer: Viewer,
                allowed: tuple[str, ...] = ROUTE_PARAMS) -> RouteQuery:
    """A `RouteQuery` from `start`, `goal` (required), `coords`, `lam`, `risk`,
    `perception`, `snap`."""
    p = params(items, allowed)
    snap = p.get("snap", "0").lower()
    if snap not in FLAGS:
        raise SkyrouteError(f"snap must be 1 or 0, got {p['snap']!r}")
    return RouteQuery(perception=perception_of(p, viewer), start=cell_of(p, "start", viewer),
                      goal=cell_of(p, "goal", viewer), lam=lam_of(p), risk=risk_of(p, viewer),
                      snap=FLAGS[snap])


def layer_query(items: Iterable[tuple[str, str]], viewer: Viewer) -> tuple[str, str, float]:
    """`(perception, risk, lam)` of a layer request."""
    p = params(items, LAYER_PARAMS)
    return perception_of(p, viewer), risk_of(p, viewer), lam_of(p)


def where_query(items: Iterable[tuple[str, str]], viewer: Viewer) -> tuple[int, int]:
    """The `cell` of a GET /api/where request."""
    return cell_of(params(items, ("cell",)), "cell", viewer)


def perception_of(p: dict[str, str], viewer: Viewer) -> str:
    name = p.get("perception", viewer.default_perception)
    if name not in viewer.perceptions:
        raise SkyrouteError(f"unknown perception {name!r}; known: "
                            f"{', '.join(viewer.perceptions)}")
    return name


def risk_of(p: dict[str, str], viewer: Viewer) -> str:
    risk = p.get("risk", viewer.risks[0])
    if risk not in viewer.risks:
        raise SkyrouteError(f"unknown risk measure {risk!r}; known here: "
                            f"{', '.join(viewer.risks)}")
    return risk


def observation(body: bytes, viewer: Viewer):
    """`(cells (N, 2) int64, class ids (N,) uint8)` from a POST /api/observe body:
    `{"cells": [[row, col], ...], "classes": ["road", ...]}`, class names from
    `skyroute.classes`, every cell inside the photo, at most `MAX_OBSERVED` cells.

    Examples
    --------
    >>> class V: shape = (4, 4)
    >>> cells, ids = observation(b'{"cells": [[1, 2]], "classes": ["building"]}', V())
    >>> cells.tolist(), ids.tolist()
    ([[1, 2]], [5])
    """
    if len(body) > MAX_BODY:
        raise SkyrouteError(f"the body is over {MAX_BODY} bytes")
    try:
        doc = json.loads(body, parse_constant=_no_constant)
    except (ValueError, RecursionError) as e:
        raise SkyrouteError(f"the body is not JSON: {str(e)[:80]}") from None
    if not isinstance(doc, dict) or set(doc) != {"cells", "classes"}:
        raise SkyrouteError('the body must be {"cells": [[row, col], ...], '
                            '"classes": [name, ...]}')
    cells, classes = doc["cells"], doc["classes"]
    if not isinstance(cells, list) or not isinstance(classes, list):
        raise SkyrouteError('"cells" and "classes" must be lists')
    if len(cells) != len(classes):
        raise SkyrouteError(f"{len(cells)} cells but {len(classes)} classes")
    if len(cells) > MAX_OBSERVED:
        raise SkyrouteError(f"too many cells ({len(cells)}; at most {MAX_OBSERVED} "
                            "per request)")
    h, w = viewer.shape
    out = np.empty((len(cells), 2), np.int64)
    for i, cell in enumerate(cells):
        if not (isinstance(cell, list) and len(cell) == 2
                and all(type(v) is int for v in cell)):
            raise SkyrouteError(f"cell {i} must be [row, col] of whole numbers, got "
                                f"{json.dumps(cell)[:40]}")
        if not (0 <= cell[0] < h and 0 <= cell[1] < w):
            raise SkyrouteError(f"cell {i} ({cell[0]}, {cell[1]}) is outside the image "
                                f"({h} rows, {w} columns)")
        out[i] = cell
    return out, class_ids(classes)


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number")


def reset_body(body: bytes) -> None:
    """A POST /api/reset body: empty or `{}` (it takes no options)."""
    if body.strip() and body.strip() != b"{}":
        try:
            doc = json.loads(body)
        except ValueError:
            doc = None
        if doc != {}:
            raise SkyrouteError("POST /api/reset takes no options: send {} or nothing")
