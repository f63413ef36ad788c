"""Class costs from a TOML file (untrusted): `road = 1`, `building = inf`, … by class name.

Either top-level keys or a `[costs]` table; classes not named keep their default cost.
"""

from __future__ import annotations

import os

import numpy as np

from skyroute.classes import costs_from_mapping
from skyroute.errors import SkyrouteError
from skyroute.io.files import parse_toml, read_input
from skyroute.limits import check_cost

MAX_BYTES = 1 << 20


def read_class_costs(path: str | os.PathLike) -> np.ndarray:
    """`(K,)` float64 class costs: defaults overridden by the file's entries."""
    data = read_input(path, "costs file", max_bytes=MAX_BYTES)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise SkyrouteError(f"costs file is not UTF-8 text: {path}") from None
    return parse_class_costs(text, name=str(path))


def parse_class_costs(text: str, *, name: str = "<costs>") -> np.ndarray:
    """Parse costs TOML text; errors name the file and the problem."""
    doc = parse_toml(text, f"costs file {name}")
    table = doc.get("costs", doc)
    if not isinstance(table, dict):
        raise SkyrouteError(f"costs file {name}: 'costs' must be a table of class = cost")
    others = [k for k in doc if k != "costs"] if "costs" in doc else []
    if others:
        raise SkyrouteError(f"costs file {name}: unknown entry {others[0]!r} beside [costs] "
                            "(only class = cost entries are read)")
    for key, value in table.items():
        if isinstance(value, dict):
            raise SkyrouteError(f"costs file {name}: unknown table [{key}]; class costs go at "
                                "the top level or in [costs]")
        if isinstance(value, list) or isinstance(value, bool):
            raise SkyrouteError(
                f"costs file {name}: {key!r} must be a number (cost of that class), "
                f"got {type(value).__name__}")
        # a string ("5", "inf") is refused, not converted: TOML writes numbers and inf bare
        check_cost(value, f"costs file {name}: the cost of {key!r}")
    try:
        return costs_from_mapping(dict(table))
    except SkyrouteError as e:
        raise SkyrouteError(f"costs file {name}: {e}") from None
