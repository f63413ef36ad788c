"""CLI: `skyroute movingai MAP SCEN` checks the planner against a Moving AI scenario file."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from skyroute.cli.options import integer, number
from skyroute.errors import SkyrouteError


def register(cli) -> None:
    """Add the planning subcommands to the `skyroute` command (see skyroute.cli)."""
    p = cli.sub.add_parser(
        "movingai",
        help="run a Moving AI scenario file; print mismatches and ms per instance",
        description="Plan every instance of a Moving AI .scen file on its .map (octile, no "
                    "corner cutting) and compare with the optimal lengths. Exits 1 on any "
                    "mismatch.",
    )
    p.add_argument("map", help="Moving AI .map file")
    p.add_argument("scen", help="Moving AI .scen file")
    p.add_argument("--rtol", type=number(0, 1), default=1e-6,
                   help="relative tolerance in 0..1 (1e-6)")
    p.add_argument("--limit", type=integer(1), default=None, help="only the first N instances")
    p.add_argument("--corner-cutting", action="store_true",
                   help="allow diagonals past blocked cells (not Moving AI's rule)")
    p.set_defaults(handler=_movingai)


def _movingai(args: argparse.Namespace) -> int:
    # lazy: numba
    from skyroute.planning import warmup
    from skyroute.planning.movingai import read_map, read_scen, run_scenarios

    cost = read_map(args.map)
    scen = read_scen(args.scen)
    map_name = Path(args.map).name
    if Path(scen.map_name.replace("\\", "/")).name != map_name:
        raise SkyrouteError(f"{args.scen} is a scenario for {scen.map_name}, not for {map_name}")
    t0 = time.perf_counter()
    warmup()
    startup = (time.perf_counter() - t0) * 1e3
    idx = np.arange(len(scen) if args.limit is None else min(args.limit, len(scen)))
    res = run_scenarios(cost, scen, indices=idx, rtol=args.rtol,
                        corner_cutting=args.corner_cutting)
    for j in np.flatnonzero(res.mismatch):
        i = idx[j]
        (sr, sc), (gr, gc) = scen.start[i], scen.goal[i]
        print(f"mismatch: instance {i} start x={sc} y={sr} goal x={gc} y={gr}: "
              f"got {res.cost[j]:.8f}, optimal {res.optimal[j]:.8f}")
    print(f"{map_name}: {len(idx)} instances, {res.mismatches} mismatches, "
          f"{res.ms.mean():.3f} ms per instance (median {np.median(res.ms):.3f} ms), "
          f"start-up {startup:.0f} ms")
    return 1 if res.mismatches else 0
