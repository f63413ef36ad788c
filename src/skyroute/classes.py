"""The class table: the one place that says which ids mean what and what they cost.

Ids are stable: label PNGs, shipped weights and datasets depend on them. New classes are
only ever appended, so a network trained on an older, shorter table still loads (its
missing classes get probability 0, `perception.network.grow_classes`).

Water is lethal by default (no route may cross it); bare ground (sand, dirt, unpaved lots)
is passable off-road, cheaper than the paper's 10 for non-navigable classes but dearer than
road.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.limits import MAX_COST


@dataclass(frozen=True)
class ClassInfo:
    id: int
    name: str
    colour: tuple[int, int, int]
    cost: float
    navigable: bool


CLASSES: tuple[ClassInfo, ...] = (
    ClassInfo(0, "road", (128, 64, 128), 1.0, True),
    ClassInfo(1, "lane_marking", (255, 255, 255), 1.0, True),
    ClassInfo(2, "sidewalk", (244, 35, 232), 10.0, False),
    ClassInfo(3, "vegetation", (152, 251, 152), 10.0, False),
    ClassInfo(4, "tree", (0, 110, 0), 10.0, False),
    ClassInfo(5, "building", (70, 70, 70), 10.0, False),
    ClassInfo(6, "vehicle", (0, 0, 142), 10.0, False),
    # appended for real photos (ids above stay as they were)
    ClassInfo(7, "water", (0, 120, 255), float("inf"), False),
    ClassInfo(8, "bare_ground", (190, 150, 100), 3.0, False),
)

NAMES: tuple[str, ...] = tuple(c.name for c in CLASSES)
NUM_CLASSES: int = len(CLASSES)


def id_of(name: str) -> int:
    """Class id for a class name; a clear error for an unknown one."""
    try:
        return NAMES.index(name)
    except ValueError:
        raise SkyrouteError(f"unknown class {name!r}; known: {', '.join(NAMES)}") from None


def default_costs() -> np.ndarray:
    """`(K,)` float64 cost per class id: the paper's 1 for navigable classes, 10 for the rest,
    with water lethal (inf) and bare ground 3."""
    return np.array([c.cost for c in CLASSES], dtype=np.float64)


def navigable() -> np.ndarray:
    """`(K,)` bool: which class ids a ground vehicle may drive on."""
    return np.array([c.navigable for c in CLASSES], dtype=bool)


def palette() -> np.ndarray:
    """`(K,3)` uint8 RGB colour per class id."""
    return np.array([c.colour for c in CLASSES], dtype=np.uint8)


def colorize(labels: np.ndarray) -> np.ndarray:
    """RGB picture `(H,W,3)` uint8 of a label map; ids out of range are drawn black."""
    pal = np.vstack([palette(), np.zeros((256 - NUM_CLASSES, 3), np.uint8)])
    return pal[np.asarray(labels, dtype=np.uint8)]


def costs_from_mapping(mapping: dict[str, float]) -> np.ndarray:
    """Default costs with some classes overridden by name (e.g. from a costs TOML file).

    A cost is a number in 0..`limits.MAX_COST`, or inf (lethal: never entered); larger
    finite costs would overflow a route's sum to inf.
    """
    costs = default_costs()
    for name, value in mapping.items():
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise SkyrouteError(f"cost for class {name!r} is not a number: {value!r}") from None
        if np.isnan(value) or value < 0 or MAX_COST < value < np.inf:
            raise SkyrouteError(f"cost for class {name!r} must be >= 0 and <= {MAX_COST:g} "
                                f"(or inf: lethal), got {value:g}")
        costs[id_of(name)] = value
    return costs


def classes_json() -> str:
    """The table as JSON, written beside every dataset (`classes.json`)."""
    rows = [
        {"id": c.id, "name": c.name, "colour": list(c.colour), "cost": c.cost,
         "navigable": c.navigable}
        for c in CLASSES
    ]
    return json.dumps({"classes": rows}, indent=2)
