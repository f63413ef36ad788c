"""Planner speed: skyroute vs scikit-image's route_through_array vs pyastar2d, same run;
and the Replanner's replanning on a simulated drive vs planning from scratch.

    .venv/bin/python benchmarks/bench_planning.py            # full table (a few minutes)
    .venv/bin/python benchmarks/bench_planning.py --quick    # smaller, for a smoke test
    .venv/bin/python benchmarks/bench_planning.py --against /tmp/before   # + another checkout

Prints markdown tables: milliseconds per query (risk maps: median of --repeat rounds;
Moving AI: mean over instances of the fastest of --mrepeat rounds; in every round the
solvers take turns, so that load from other processes hits them alike), the ratios
(other / skyroute, so > 1 means skyroute is faster), whether skyroute's cost equals
scikit-image's (1e-9 relative), the one-off JIT start-up on its own line, and workspace
bytes per cell. `--against DIR` (a checkout, e.g. `git worktree add /tmp/before acdf669`)
adds DIR's `plan_path`, run in a worker process on the same maps and timed there, in
turns with the others.

Risk maps: 1024×1024 and 512×512, roads at 1 and the rest at 10, plus λ·U with U a smooth
field in [0, 0.25] (the largest variance a probability can have); start and goal in
opposite corners. Moving AI: instances spread over the buckets of each scenario file;
skyroute runs with Moving AI's rule (no corner cutting, checked against the .scen optimum)
and, for a like-for-like race, with scikit-image's rule (corner cutting, checked against its
cost). pyastar2d uses its own cost convention (cost of the entered cell, its own heuristic),
so its routes are not optimal under ours: the table shows its route's cost over the optimum.

Random pairs: one-to-one queries between random cells of the first size's risk maps, as
`plan_path` chooses its search (from both ends on maps this large) against the one-sided
search (method="dial") and --against, and the median share of the one-sided search's
expansions that `plan_path` needed.

Search space: on the 1024² risk maps, the share of cells that Dijkstra and A* expand and
that lie within half the optimum of either end (what a bidirectional search must settle).

Replanning: a robot drives corner to corner on a 1024² risk map whose
truth differs from the planner's map; every few steps it sees a disc of the true costs
around it, `Replanner.update` + `route` give the new route, and `plan_path` plans the same
query from scratch on the same updated map, in turn with it.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

from against import Against
from machine import describe
from replan_drive import bench_replan
from skyroute.planning import (
    plan_path,
    route_cost,
    warmup,
    workspace_bytes_per_cell,
)
from skyroute.planning.movingai import read_map, read_scen
from skyroute.planning.search import _search

try:
    from skimage.graph import route_through_array
except ImportError:  # pragma: no cover - benchmark extra
    route_through_array = None
try:
    import pyastar2d
except ImportError:  # pragma: no cover - benchmark extra
    pyastar2d = None

ROOT = Path(__file__).resolve().parents[1]
MOVINGAI = ROOT.parent / "shared" / "benchmarks" / "movingai"


def risk_map(seed: int, n: int, lam: float) -> np.ndarray:
    """Roads at 1 (a jittered grid of streets plus two diagonals), the rest 10, + λ·U."""
    rng = np.random.default_rng(seed)
    road = np.zeros((n, n), bool)
    for _ in range(max(3, n // 90)):
        r, c = rng.integers(0, n, 2)
        half = int(rng.integers(2, 5))
        road[max(0, r - half):r + half + 1, :] = True
        road[:, max(0, c - half):c + half + 1] = True
    rr, cc = np.mgrid[0:n, 0:n]
    for _ in range(2):
        a, b = rng.uniform(-0.6, 0.6), rng.uniform(0, n)
        road |= np.abs(rr - (a * cc + b)) < 3
    cost = np.where(road, 1.0, 10.0)
    u = gaussian_filter(rng.random((n, n)), sigma=4)
    u = 0.25 * (u - u.min()) / (u.max() - u.min())
    return cost + lam * u


def timed(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3, out


def race(fns: dict, repeat: int, reduce=statistics.median) -> tuple[dict, dict]:
    """Median (or ``reduce``) ms of each solver, run in turns (round robin) so that load
    from other processes hits all of them alike; returns (ms, last result) per name."""
    times: dict = {k: [] for k in fns}
    outs: dict = {}
    for _ in range(repeat):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            outs[k] = fn()
            times[k].append(time.perf_counter() - t0)
    return {k: reduce(v) * 1e3 for k, v in times.items()}, outs


def startup_ms() -> tuple[float, float]:
    """(cold compile, cached start-up) of import + warmup in fresh interpreters, ms."""
    code = ("import time; t=time.perf_counter(); from skyroute.planning import warmup; "
            "warmup(); print((time.perf_counter()-t)*1e3)")
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp)
        cold = float(subprocess.run([sys.executable, "-c", code], env=env, check=True,
                                    capture_output=True, text=True).stdout)
    cached = float(subprocess.run([sys.executable, "-c", code], check=True,
                                  capture_output=True, text=True).stdout)
    return cold, cached


def bytes_per_cell(cost: np.ndarray, start, goal) -> float:
    tracemalloc.start()
    plan_path(cost, start, goal)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / cost.size


def table(head: list[str], rows: list[list[str]]) -> None:
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")


def fmt(x: float | None, spec: str = ".1f") -> str:
    return "n/a" if x is None else format(x, spec)


def bench_risk(args, against: Against | None) -> list[list[str]]:
    rows = []
    for n in args.sizes:
        s, g = (8, 8), (n - 9, n - 9)
        for seed in range(args.maps):
            for lam in (0.0, 4.0):
                rows.append(risk_row(args, n, seed, lam, s, g, against))
                print("  " + " | ".join(rows[-1]), file=sys.stderr)
    return rows


def risk_row(args, n, seed, lam, s, g, against) -> list[str]:
    cost = risk_map(seed, n, lam)
    w32 = cost.astype(np.float32)
    fns = {"sky": lambda c=cost: plan_path(c, s, g)}
    old_ms: list[float] = []
    old_cost: list[float] = []
    if against is not None:
        against.load(cost)

        def old():
            ms, c = against.plan(s, g)
            old_ms.append(ms)
            old_cost.append(c)

        fns["old"] = old
    if route_through_array is not None:
        fns["ski"] = lambda c=cost: route_through_array(c, s, g)
    if pyastar2d is not None:
        fns["py"] = lambda w=w32: pyastar2d.astar_path(w, s, g, allow_diagonal=True)
    t, out = race(fns, args.repeat)
    if against is not None:
        t["old"] = statistics.median(old_ms)  # the worker's own clock
    p = out["sky"]
    t_sky, t_ski, t_py, t_old = t["sky"], t.get("ski"), t.get("py"), t.get("old")
    equal = pycost = "n/a"
    if t_ski is not None:
        ref = out["ski"][1]
        equal = "yes" if abs(p.cost - ref) <= 1e-9 * ref else f"NO ({p.cost}/{ref})"
    if t_old is not None and abs(p.cost - old_cost[-1]) > 1e-9 * p.cost:
        equal += f"; NO vs --against ({old_cost[-1]})"
    if t_py is not None:
        pycost = f"{route_cost(out['py'], cost) / p.cost:.3f}"
    return [f"risk {n}² seed {seed} λ={lam:g}", f"{t_sky:.1f}", fmt(t_old), fmt(t_ski),
            fmt(t_py), fmt(t_old and t_old / t_sky, ".2f"), fmt(t_ski and t_ski / t_sky, ".2f"),
            fmt(t_py and t_py / t_sky, ".2f"), equal, pycost]


def bench_movingai(args) -> list[list[str]]:
    rows = []
    for name in ("den312d", "Boston_0_512", "maze512-4-6"):
        mp, sp = MOVINGAI / f"{name}.map", MOVINGAI / f"{name}.map.scen"
        if not mp.exists():
            continue
        cost, scen = read_map(mp), read_scen(sp)
        order = np.argsort(scen.bucket, kind="stable")
        idx = order[np.linspace(0, len(order) - 1, min(args.instances, len(order))).astype(int)]
        w32 = np.where(np.isfinite(cost), 1.0, np.inf).astype(np.float32)
        tot = {"oct": 0.0, "cut": 0.0, "ski": 0.0, "py": 0.0}
        bad_oct = bad_ski = 0
        pyratio = []
        for i in idx:
            st, go = tuple(scen.start[i]), tuple(scen.goal[i])
            fns = {"oct": lambda st=st, go=go, c=cost: plan_path(c, st, go,
                                                               corner_cutting=False),
                   "cut": lambda st=st, go=go, c=cost: plan_path(c, st, go)}
            if route_through_array is not None:
                fns["ski"] = lambda st=st, go=go, c=cost: route_through_array(c, st, go)
            if pyastar2d is not None:
                fns["py"] = lambda st=st, go=go, w=w32: pyastar2d.astar_path(
                    w, st, go, allow_diagonal=True)
            t, out = race(fns, args.mrepeat, reduce=min)
            for key, ms in t.items():
                tot[key] += ms
            bad_oct += abs(out["oct"].cost - scen.optimal[i]) > 1e-6 * max(1.0,
                                                                           scen.optimal[i])
            pc = out["cut"]
            if "ski" in out:
                ref = out["ski"][1]
                bad_ski += abs(pc.cost - ref) > 1e-9 * max(1.0, ref)
            if "py" in out and pc.cost > 0:
                pyratio.append(route_cost(out["py"], cost) / pc.cost)
        k = len(idx)
        sky_oct, sky_cut = tot["oct"] / k, tot["cut"] / k
        ski = tot["ski"] / k if route_through_array is not None else None
        py = tot["py"] / k if pyastar2d is not None else None
        rows.append([f"{name} ({k} inst.) octile, no cut", f"{sky_oct:.2f}", "—", "—",
                     fmt(py, ".2f"), "—", "—", fmt(py and py / sky_oct, ".2f"),
                     f"{k - bad_oct}/{k} = .scen optimum", "—"])
        rows.append([f"{name} ({k} inst.) corner cutting", f"{sky_cut:.2f}", "—",
                     fmt(ski, ".2f"), fmt(py, ".2f"), "—", fmt(ski and ski / sky_cut, ".2f"),
                     fmt(py and py / sky_cut, ".2f"),
                     "n/a" if ski is None else ("yes" if bad_ski == 0 else f"NO ({bad_ski})"),
                     f"{max(pyratio):.3f} (worst)" if pyratio else "n/a"])
        print("  " + " | ".join(rows[-2]) + "\n  " + " | ".join(rows[-1]), file=sys.stderr)
    return rows


def bench_pairs(args, against: Against | None) -> list[list[str]]:
    """Random start-goal pairs on the first size's risk maps (seed 0): per pair the
    median of --prepeat rounds (solvers in turns), then the median over pairs of the
    times and of the per-pair ratios; `plan_path` as "auto" picks (the two-sided search
    on these maps) against the one-sided search (method="dial") and --against."""
    n = args.sizes[0]
    rows = []
    for lam in (0.0, 4.0):
        cost = risk_map(0, n, lam)
        if against is not None:
            against.load(cost)
        rng = np.random.default_rng(7)
        ms: dict = {"auto": [], "dial": [], "old": []}
        bad = 0
        share = []
        for _ in range(args.pairs):
            s = tuple(int(x) for x in rng.integers(0, n, 2))
            g = tuple(int(x) for x in rng.integers(0, n, 2))
            fns = {"auto": lambda s=s, g=g, c=cost: plan_path(c, s, g),
                   "dial": lambda s=s, g=g, c=cost: plan_path(c, s, g, method="dial")}
            old_ms: list[float] = []
            if against is not None:
                fns["old"] = lambda s=s, g=g, o=old_ms: o.append(against.plan(s, g)[0])
            t, out = race(fns, args.prepeat)
            if against is not None:
                t["old"] = statistics.median(old_ms)
            for k, v in t.items():
                ms[k].append(v)
            bad += abs(out["auto"].cost - out["dial"].cost) > 1e-9 * max(1.0, out["dial"].cost)
            share.append(out["auto"].expanded / max(1, out["dial"].expanded))
        auto = np.array(ms["auto"])
        old = np.array(ms["old"]) if ms["old"] else None
        rows.append([f"risk {n}² seed 0 λ={lam:g}: {args.pairs} random pairs",
                     f"{np.median(auto):.1f}", f"{np.median(ms['dial']):.1f}",
                     fmt(None if old is None else float(np.median(old))),
                     f"{np.median(np.array(ms['dial']) / auto):.2f}",
                     fmt(None if old is None else float(np.median(old / auto)), ".2f"),
                     f"{np.median(share):.2f}", "yes" if bad == 0 else f"NO ({bad})"])
        print("  " + " | ".join(rows[-1]), file=sys.stderr)
    return rows


def search_space(args) -> list[list[str]]:
    """How much an exact one-to-one search could skip on the risk maps: cells Dijkstra
    expands, from one end and from both, cells A* (octile × smallest cost) expands, and
    the cells within half the optimum of either end (what the two halves of a
    bidirectional search settle when they keep to the same radius)."""
    rows = []
    n = args.sizes[0]
    sf, gf = np.array([8 * n + 8]), np.array([(n - 9) * n + n - 9])
    for seed in range(args.maps):
        for lam in (0.0, 4.0):
            cost = risk_map(seed, n, lam)
            dij = plan_path(cost, (8, 8), (n - 9, n - 9), method="dial", heuristic=False)
            two = plan_path(cost, (8, 8), (n - 9, n - 9), method="bidial", heuristic=False)
            ast = plan_path(cost, (8, 8), (n - 9, n - 9), heuristic=True)
            half = 0
            for a, b in ((sf, gf), (gf, sf)):
                dist, state, _, _ = _search(cost, a, b, True, "dial", False)
                half += int(((state == 2) & (dist < dij.cost / 2)).sum())
            octile = (n - 17) * math.sqrt(2) * cost.min()
            rows.append([f"risk {n}² seed {seed} λ={lam:g}", f"{dij.expanded / n / n:.1%}",
                         f"{two.expanded / n / n:.1%}", f"{ast.expanded / n / n:.1%}",
                         f"{half / n / n:.1%}", f"{octile / dij.cost:.2f}"])
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="512² only, 1 map, 15 instances, 40 observations")
    ap.add_argument("--sizes", type=lambda x: [int(v) for v in x.split(",")],
                    default=[1024, 512], help="risk map sides, comma-separated")
    ap.add_argument("--maps", type=int, default=2, help="risk maps (seeds) per λ")
    ap.add_argument("--repeat", type=int, default=7,
                    help="rounds per risk-map query (median; solvers take turns)")
    ap.add_argument("--instances", type=int, default=60, help="Moving AI instances per map")
    ap.add_argument("--mrepeat", type=int, default=3,
                    help="rounds per Moving AI instance (fastest kept; solvers take turns)")
    ap.add_argument("--pairs", type=int, default=20, help="random pairs per risk map")
    ap.add_argument("--prepeat", type=int, default=3, help="rounds per random pair")
    ap.add_argument("--against", metavar="DIR",
                    help="also time DIR's plan_path (a checkout with src/skyroute)")
    ap.add_argument("--replan-size", type=int, default=1024)
    ap.add_argument("--observations", type=int, default=150, help="most observations")
    ap.add_argument("--step", type=int, default=8, help="cells driven between observations")
    ap.add_argument("--radius", type=int, default=20, help="sensor disc radius, px")
    ap.add_argument("--patches", type=int, default=1500, help="wrong patches in the truth")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-compile timing")
    args = ap.parse_args()
    if args.quick:
        args.sizes, args.maps, args.instances, args.repeat = [512], 1, 15, 5
        args.observations, args.pairs = 40, 6
    if args.against and not (Path(args.against) / "src" / "skyroute").is_dir():
        ap.error(f"--against {args.against}: no src/skyroute there")
    if args.no_cold:
        cold, cached = None, None
        t0 = time.perf_counter()
        warmup()
        cached = (time.perf_counter() - t0) * 1e3
    else:
        cold, cached = startup_ms()
        warmup()
    missing = [n for n, m in (("scikit-image", route_through_array), ("pyastar2d", pyastar2d))
               if m is None]
    print(f"# skyroute planner benchmark ({describe()})\n")
    if missing:
        print(f"(not installed, column skipped: {', '.join(missing)})\n")
    print(f"one-off start-up: cold JIT compile {fmt(cold, '.0f')} ms; "
          f"later processes (numba cache) {cached:.0f} ms\n")
    with tempfile.TemporaryDirectory() as tmp:
        against = Against(args.against, tmp) if args.against else None
        rows = bench_risk(args, against) + bench_movingai(args)
        if against is not None:
            against.close()
    head = ["case", "skyroute ms", "--against ms", "skimage ms", "pyastar2d ms",
            "against/skyroute", "skimage/skyroute", "pyastar2d/skyroute", "cost = optimum",
            "pyastar2d cost/opt"]
    table(head, rows)
    n = args.sizes[0]
    bpc = bytes_per_cell(risk_map(0, n, 4.0), (8, 8), (n - 9, n - 9))
    print(f"\nworkspace: {bpc:.1f} bytes per cell measured (tracemalloc peak of one "
          f"{n}² query, route included); {workspace_bytes_per_cell('dial')} B/cell for the "
          f"bucket queue, {workspace_bytes_per_cell('bidial')} from both ends, "
          f"{workspace_bytes_per_cell('heap')} B/cell for the heap, + the "
          "caller's float64 cost map (8 B/cell, read in place)\n")
    print("\none-to-one queries between random pairs (median over pairs):\n")
    with tempfile.TemporaryDirectory() as tmp:
        against = Against(args.against, tmp) if args.against else None
        rows = bench_pairs(args, against)
        if against is not None:
            against.close()
    table(["case", "skyroute ms", "one-sided (method=dial) ms", "--against ms",
           "one-sided/skyroute", "against/skyroute", "cells expanded, skyroute/one-sided",
           "same cost"], rows)
    print("\nsearch space (share of the map's cells):\n")
    table(["case", "Dijkstra expands", "from both ends", "A* expands",
           "within C*/2 of either end",
           "octile bound / C*"], search_space(args))
    print()
    rows, note = bench_replan(args, risk_map)
    print("## replanning on a drive\n")
    table(["", "n", "Replanner ms (median)", "p90 / max ms", "plan_path ms (median)",
           "plan_path / Replanner", "cells expanded (median)"], rows)
    print(f"\n{note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
