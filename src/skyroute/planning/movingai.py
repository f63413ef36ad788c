"""Moving AI grid benchmarks (Sturtevant 2012): read ``.map``/``.scen`` and check the planner.

Maps: ``.`` and ``G`` are passable (cost 1), everything else is blocked (``inf``).
Scenario lines: bucket, map, width, height, start x, start y, goal x, goal y, optimal
length, where x is the column and y the row. Lengths are octile with no corner cutting,
which is ``plan_path(cost, (sy, sx), (gy, gx), corner_cutting=False).cost`` on a 1/inf map.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path as FsPath

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.planning.search import plan_path

__all__ = ["Scenario", "ScenarioResult", "read_map", "read_scen", "run_scenarios"]

PASSABLE = frozenset(".G")


def read_map(path: str | FsPath) -> np.ndarray:
    """A Moving AI ``.map`` as a float64 cost grid: 1 where passable, ``inf`` elsewhere."""
    p = FsPath(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise SkyrouteError(f"cannot read map {p}: {e.strerror}") from None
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
    rows = lines[i + 1:i + 1 + h]
    if i == len(lines) or len(rows) != h or any(len(r) < w for r in rows):
        raise SkyrouteError(f"{p}: expected {h} map rows of width {w}")
    grid = np.array([[ch in PASSABLE for ch in r[:w]] for r in rows], dtype=bool)
    return np.where(grid, 1.0, np.inf)


@dataclass(frozen=True)
class Scenario:
    """Scenario instances as arrays: ``start``/``goal`` are ``(N, 2)`` ``(row, col)``."""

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
    """A Moving AI ``.scen`` file (version 1): x is the column, y the row."""
    p = FsPath(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise SkyrouteError(f"cannot read scenario {p}: {e.strerror}") from None
    rows = []
    for n, line in enumerate(lines, 1):
        if not line.strip() or line.startswith("version"):
            continue
        parts = line.split("\t") if "\t" in line else line.split()
        if len(parts) != 9:
            raise SkyrouteError(f"{p}:{n}: expected 9 fields, got {len(parts)}")
        rows.append(parts)
    if not rows:
        raise SkyrouteError(f"{p} holds no scenario instances")
    try:
        num = np.array([[float(x) for x in r[2:]] for r in rows])
        bucket = np.array([int(r[0]) for r in rows])
    except ValueError:
        raise SkyrouteError(f"{p}: non-numeric field") from None
    return Scenario(
        map_name=rows[0][1], width=int(num[0, 0]), height=int(num[0, 1]), bucket=bucket,
        start=num[:, [3, 2]].astype(np.int64), goal=num[:, [5, 4]].astype(np.int64),
        optimal=num[:, 6],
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
    """Plan every instance (or those in ``indices``) and compare with the optimal length."""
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
