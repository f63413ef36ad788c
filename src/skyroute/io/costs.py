"""Class costs from a TOML file (untrusted): `road = 1`, `building = inf`, … by class name.

Either top-level keys or a `[costs]` table; classes not named keep their default cost.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import numpy as np

from skyroute.classes import costs_from_mapping
from skyroute.errors import SkyrouteError

MAX_BYTES = 1 << 20


def read_class_costs(path: str | os.PathLike) -> np.ndarray:
    """`(K,)` float64 class costs: defaults overridden by the file's entries."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_BYTES:
            raise SkyrouteError(f"costs file is too large (over 1 MiB): {path}")
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise SkyrouteError(f"costs file not found: {path}") from None
    except IsADirectoryError:
        raise SkyrouteError(f"costs path is a directory, not a file: {path}") from None
    except PermissionError:
        raise SkyrouteError(f"costs file is not readable (permission denied): {path}") from None
    except UnicodeDecodeError:
        raise SkyrouteError(f"costs file is not UTF-8 text: {path}") from None
    except OSError as e:
        raise SkyrouteError(f"cannot read costs file {path}: {e.strerror or e}") from None
    return parse_class_costs(text, name=str(path))


def parse_class_costs(text: str, *, name: str = "<costs>") -> np.ndarray:
    """Parse costs TOML text; errors name the file and the problem."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SkyrouteError(f"costs file {name} is not valid TOML: {e}") from None
    table = doc.get("costs", doc)
    if not isinstance(table, dict):
        raise SkyrouteError(f"costs file {name}: 'costs' must be a table of class = cost")
    for key, value in table.items():
        if isinstance(value, dict | list) or isinstance(value, bool):
            raise SkyrouteError(
                f"costs file {name}: {key!r} must be a number (cost of that class), "
                f"got {type(value).__name__}")
    try:
        return costs_from_mapping(dict(table))
    except SkyrouteError as e:
        raise SkyrouteError(f"costs file {name}: {e}") from None
