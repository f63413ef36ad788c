"""Moving AI grid benchmarks (Sturtevant 2012): read `.map`/`.scen` and check the planner.

Maps: `.` and `G` are passable (cost 1), everything else is blocked (`inf`).
Scenario lines: bucket, map, width, height, start x, start y, goal x, goal y, optimal
length, where x is the column and y the row. Lengths are octile with no corner cutting,
which is `plan_path(cost, (sy, sx), (gy, gx), corner_cutting=False).cost` on a 1/inf map.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path as FsPath

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.io.files import read_input
from skyroute.planning.search import plan_path

__all__ = ["Scenario", "ScenarioResult", "read_map", "read_scen", "run_scenarios"]

PASSABLE = frozenset(".G")
#: Every terrain character of the format: out of bounds (@, O), trees (T), swamp (S) and
#: water (W) are blocked; anything else is not a Moving AI map.
TERRAIN = frozenset(".G@OTSW")
#: Largest file read (the largest benchmark maps are 1-2 MB).
MAX_BYTES = 256 << 20


def _read_lines(path: FsPath, what: str) -> list[str]:
    data = read_input(path, what, max_bytes=MAX_BYTES)
    try:
        return data.decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise SkyrouteError(f"{path} is not a Moving AI {what} (not ASCII text)") from None


def read_map(path: str | FsPath) -> np.ndarray:
    """A Moving AI `.map` as a float64 cost grid: 1 where passable, `inf` elsewhere.

    Strict: the header must give a positive height and width, exactly that many rows of
    exactly that width must follow, and every character must be a Moving AI terrain.
    """
    p = FsPath(path)
    lines = _read_lines(p, "map")
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0]] = parts[1]
        i += 1
    try:
        h, w = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise SkyrouteError(f"{p} is not a Moving AI map (no height/width header)") from None
    if h < 1 or w < 1:
        raise SkyrouteError(f"{p}: height and width must be >= 1, got {h} and {w}")
    rows = lines[i + 1:i + 1 + h]
    if i == len(lines) or len(rows) != h:
        raise SkyrouteError(f"{p}: expected {h} map rows of width {w}, found {len(rows)} rows")
    for n, r in enumerate(rows):
        if len(r) != w:
            raise SkyrouteError(f"{p}: map row {n} has {len(r)} characters, the header says "
                                f"width {w}")
        unknown = set(r) - TERRAIN
        if unknown:
            ch = sorted(unknown)[0]
            raise SkyrouteError(f"{p}: map row {n} holds {ch!r} at column {r.index(ch)}, not a "
                                f"Moving AI terrain ({''.join(sorted(TERRAIN))})")
    extra = [n for n in range(i + 1 + h, len(lines)) if lines[n].strip()]
    if extra:
        raise SkyrouteError(f"{p}: line {extra[0] + 1} follows the {h} rows the header gives")
    grid = np.array([[ch in PASSABLE for ch in r] for r in rows], dtype=bool)
    return np.where(grid, 1.0, np.inf)


@dataclass(frozen=True)
class Scenario:
    """Scenario instances as arrays: `start`/`goal` are `(N, 2)` `(row, col)`."""

    map_name: str
    width: int
    height: int
    bucket: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    optimal: np.ndarray

    def __len__(self) -> int:
        return len(self.optimal)


def read_scen(path: str | FsPath) -> Scenario:
    """A Moving AI `.scen` file (version 1): x is the column, y the row.

    Strict: every instance names the same map and size, its cells lie inside that size, and
    its optimal length is a finite number >= 0.
    """
    p = FsPath(path)
    lines = _read_lines(p, "scenario")
    rows = []
    for n, line in enumerate(lines, 1):
        if not line.strip() or line.startswith("version"):
            continue
        parts = line.split("\t") if "\t" in line else line.split()
        if len(parts) != 9:
            raise SkyrouteError(f"{p}:{n}: expected 9 fields, got {len(parts)}")
        try:
            ints = [int(x) for x in (parts[0], *parts[2:8])]
            opt = float(parts[8])
        except ValueError:
            raise SkyrouteError(f"{p}:{n}: non-numeric field") from None
        width, height, sx, sy, gx, gy = ints[1:]
        if width < 1 or height < 1:
            raise SkyrouteError(f"{p}:{n}: map size must be >= 1, got {width}x{height}")
        if not all(0 <= x < width for x in (sx, gx)) or not all(0 <= y < height for y in (sy, gy)):
            raise SkyrouteError(f"{p}:{n}: start or goal lies outside the {width}x{height} map")
        if not (np.isfinite(opt) and opt >= 0):
            raise SkyrouteError(f"{p}:{n}: optimal length must be a finite number >= 0")
        if rows and (parts[1], width, height) != (rows[0][0], rows[0][2], rows[0][3]):
            raise SkyrouteError(f"{p}:{n}: instance is for {parts[1]} ({width}x{height}), the "
                                f"first for {rows[0][0]} ({rows[0][2]}x{rows[0][3]})")
        rows.append((parts[1], ints[0], width, height, sx, sy, gx, gy, opt))
    if not rows:
        raise SkyrouteError(f"{p} holds no scenario instances")
    num = np.array([r[4:8] for r in rows], dtype=np.int64)
    return Scenario(
        map_name=rows[0][0], width=rows[0][2], height=rows[0][3],
        bucket=np.array([r[1] for r in rows], dtype=np.int64),
        start=num[:, [1, 0]], goal=num[:, [3, 2]],
        optimal=np.array([r[8] for r in rows], dtype=np.float64),
    )


@dataclass(frozen=True)
class ScenarioResult:
    """Per-instance outcome: planner cost, scenario optimum, milliseconds, mismatch flag."""

    cost: np.ndarray
    optimal: np.ndarray
    ms: np.ndarray
    mismatch: np.ndarray

    @property
    def mismatches(self) -> int:
        return int(self.mismatch.sum())


def run_scenarios(
    cost: np.ndarray,
    scen: Scenario,
    *,
    indices: np.ndarray | None = None,
    rtol: float = 1e-6,
    corner_cutting: bool = False,
) -> ScenarioResult:
    """Plan every instance (or those in `indices`) and compare with the optimal length."""
    if not (np.isfinite(rtol) and rtol >= 0):
        raise SkyrouteError(f"rtol must be a finite number >= 0, got {rtol}")
    if cost.shape != (scen.height, scen.width):
        raise SkyrouteError(
            f"scenario is for a {scen.width}x{scen.height} map, map is "
            f"{cost.shape[1]}x{cost.shape[0]} (width x height)")
    idx = np.arange(len(scen)) if indices is None else np.asarray(indices)
    got = np.empty(len(idx))
    ms = np.empty(len(idx))
    for j, i in enumerate(idx):
        t0 = time.perf_counter()
        got[j] = plan_path(cost, tuple(scen.start[i]), tuple(scen.goal[i]),
                           corner_cutting=corner_cutting).cost
        ms[j] = (time.perf_counter() - t0) * 1e3
    opt = scen.optimal[idx]
    bad = ~(np.abs(got - opt) <= rtol * np.maximum(1.0, np.abs(opt)))
    return ScenarioResult(cost=got, optimal=opt, ms=ms, mismatch=bad)
