"""Cost maps in ROS map_server / nav2 form: `costmap.pgm` + `costmap.yaml`.

Pixel values follow the costmap_2d convention: 0 free … 254 lethal. Finite costs are scaled
linearly from the cheapest cell (0) to the dearest finite cell (`MAX_FINITE`, 252, below
nav2's 253 "inscribed" so that costly but allowed cells stay drivable); cells that may not
be entered (`inf`) are 254. The YAML uses `mode: scale` with `negate: 1` and thresholds
chosen so that map_server turns a pixel value v into occupancy ≈ v/254·100 and nav2's static
layer (with `trinary_costmap: false`) turns that back into cost ≈ v. The linear scale is
written as comments in the YAML (and in summary.json) so the real costs can be recovered.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from skyroute.errors import SkyrouteError

FREE = 0
MAX_FINITE = 252
LETHAL = 254
OCCUPIED_THRESH = 0.996  # 254/255 = 0.99608 > this → occupied (lethal); 252/255 is below
FREE_THRESH = 0.001  # only pixel value 0 is below this


@dataclass(frozen=True)
class CostScale:
    """How pixel values map back to costs: `cost = cost_min + v/MAX_FINITE·(cost_max−cost_min)`
    for v ≤ MAX_FINITE; v = LETHAL is `inf`."""

    cost_min: float
    cost_max: float

    def to_dict(self) -> dict:
        return {"cost_min": self.cost_min, "cost_max": self.cost_max, "free_value": FREE,
                "max_finite_value": MAX_FINITE, "lethal_value": LETHAL}


def costmap_values(cost: np.ndarray, scale: CostScale | None = None
                   ) -> tuple[np.ndarray, CostScale]:
    """`uint8 (H,W)` map_server pixel values of a cost grid, and the scale used.

    `scale` (default: the grid's own finite min and max) lets a large map be converted
    band by band on one scale. NaN or negative costs are refused: they are a bug
    upstream, not a map.
    """
    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim != 2:
        raise SkyrouteError(f"cost map must be 2-D, got shape {cost.shape}")
    if np.isnan(cost).any() or (cost < 0).any():
        raise SkyrouteError("cost map has NaN or negative costs")
    finite = np.isfinite(cost)
    if scale is not None:
        lo, hi = scale.cost_min, scale.cost_max
    elif finite.any():
        lo, hi = float(cost[finite].min()), float(cost[finite].max())
    else:
        lo = hi = 0.0
    values = np.full(cost.shape, LETHAL, dtype=np.uint8)
    if hi > lo:
        scaled = (cost[finite] - lo) / (hi - lo) * MAX_FINITE
        values[finite] = np.rint(scaled).clip(0, MAX_FINITE).astype(np.uint8)
    else:
        values[finite] = FREE
    return values, CostScale(lo, hi)


def costs_from_values(values: np.ndarray, scale: CostScale) -> np.ndarray:
    """Inverse of `costmap_values` (up to the rounding to 253 levels)."""
    values = np.asarray(values)
    span = scale.cost_max - scale.cost_min
    cost = scale.cost_min + values.astype(np.float64) / MAX_FINITE * span
    cost[values >= LETHAL] = np.inf
    return cost


def encode_pgm(values: np.ndarray, comment: str = "") -> bytes:
    """Binary PGM (P5, maxval 255) bytes; row 0 is the top (north) of the map."""
    values = np.ascontiguousarray(values, dtype=np.uint8)
    h, w = values.shape
    head = "P5\n" + "".join(f"# {line}\n" for line in comment.splitlines() if line) \
        + f"{w} {h}\n255\n"
    return head.encode("ascii") + values.tobytes()


def decode_pgm(data: bytes) -> np.ndarray:
    """Read binary PGM bytes (P5, 8-bit) back to `uint8 (H,W)`; for checks and round trips."""
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        m = re.compile(rb"\s*(#[^\n]*\n\s*)*(\S+)").match(data, pos)
        if m is None:
            raise SkyrouteError("not a PGM file (bad header)")
        tokens.append(m.group(2))
        pos = m.end()
    if tokens[0] != b"P5":
        raise SkyrouteError("not a binary PGM (P5) file")
    w, h, maxval = (int(t) for t in tokens[1:])
    if maxval != 255:
        raise SkyrouteError(f"only 8-bit PGM supported, maxval {maxval}")
    body = data[pos + 1: pos + 1 + w * h]
    if len(body) != w * h:
        raise SkyrouteError("PGM file is truncated")
    return np.frombuffer(body, dtype=np.uint8).reshape(h, w).copy()


def costmap_yaml(image_name: str, resolution: float, origin: tuple[float, float],
                 scale: CostScale) -> str:
    """The map_server YAML beside the PGM (`image` is relative to the YAML's folder)."""
    if not (math.isfinite(resolution) and resolution > 0):
        raise SkyrouteError(f"map resolution must be positive, got {resolution}")
    return (
        "# skyroute cost map for ROS map_server / nav2 (pixel 0 free ... 254 lethal).\n"
        "# Load with nav2 map_server; use a static layer with trinary_costmap: false so\n"
        "# intermediate costs are kept.\n"
        f"# pixel v <= {MAX_FINITE}: cost = {scale.cost_min!r} + v / {MAX_FINITE} * "
        f"({scale.cost_max!r} - {scale.cost_min!r}); v = {LETHAL}: may not be entered\n"
        f"image: {image_name}\n"
        "mode: scale\n"
        f"resolution: {float(resolution)!r}\n"
        f"origin: [{float(origin[0])!r}, {float(origin[1])!r}, 0.0]\n"
        "negate: 1\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\n"
        f"free_thresh: {FREE_THRESH}\n"
    )


def occupancy_of(values: np.ndarray) -> np.ndarray:
    """What map_server (`mode: scale`, `negate: 1`, the thresholds above) makes of the pixels:
    `int8` occupancy 0…100. Mirrors nav2_map_server's map_io so the contract can be tested."""
    occ = np.asarray(values, dtype=np.float64) / 255.0
    out = np.rint((occ - FREE_THRESH) / (OCCUPIED_THRESH - FREE_THRESH) * 100.0)
    out[occ > OCCUPIED_THRESH] = 100
    out[occ < FREE_THRESH] = 0
    return out.clip(0, 100).astype(np.int8)


def parse_costmap_yaml(text: str) -> dict:
    """Parse the simple `key: value` YAML written by `costmap_yaml` (no YAML library needed)."""
    out: dict = {}
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        key, _, value = line.partition(":")
        value = value.strip()
        if value.startswith("["):
            out[key.strip()] = [float(v) for v in value.strip("[]").split(",")]
        else:
            try:
                out[key.strip()] = float(value) if key.strip() != "image" else value
            except ValueError:
                out[key.strip()] = value
    return out
