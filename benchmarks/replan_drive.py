"""The replanning half of `bench_planning.py`: a robot drives corner to corner on a risk
map whose truth differs from the planner's map; after every observation (a disc of true
costs around it) `Replanner.update` + `route` and `plan_path` on the same updated map are
timed in turn, and their costs compared."""

from __future__ import annotations

import statistics
import time

import numpy as np

from skyroute.planning import NoPathError, Replanner, plan_path


def drive_maps(risk_map, seed: int, n: int, patches: int) -> tuple[np.ndarray, np.ndarray]:
    """(the planner's map, `risk_map(seed, n, λ=4)`; the truth): the truth has patches
    that the photo got wrong: blocked (inf, roads included), costlier (10) or cheaper (1)
    than the map says."""
    plan = risk_map(seed, n, 4.0)
    rng = np.random.default_rng(seed + 1000)
    truth = plan.copy()
    for _ in range(patches):
        r, c = rng.integers(0, n, 2)
        hh, ww = rng.integers(4, 25, 2)
        truth[r:r + hh, c:c + ww] = rng.choice([np.inf, 10.0, 1.0], p=[0.4, 0.3, 0.3])
    return plan, truth


def disc_offsets(radius: int) -> np.ndarray:
    yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    inside = yy ** 2 + xx ** 2 <= radius ** 2
    return np.stack([yy[inside], xx[inside]], axis=1)


def bench_replan(args, risk_map) -> tuple[list[list[str]], str]:
    """Drive corner to corner; at every observation time Replanner.update + route and
    plan_path on the same updated map (in alternating order), and compare their costs."""
    n = args.replan_size
    start, goal = (8, 8), (n - 9, n - 9)
    for seed in range(100):
        plan, truth = drive_maps(risk_map, seed, n, args.patches)
        truth[start], truth[goal] = plan[start], plan[goal]
        try:
            plan_path(truth, start, goal)  # the goal can be reached in truth
            break
        except NoPathError:
            continue
    first: dict = {"rep": [], "scr": []}
    for _ in range(3):
        t0 = time.perf_counter()
        rp = Replanner(plan, goal)
        p = rp.route(start)
        first["rep"].append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        plan_path(plan, start, goal)
        first["scr"].append((time.perf_counter() - t0) * 1e3)
    disc = disc_offsets(args.radius)
    cur = plan.copy()
    pos, route = start, p.cells
    rec: dict = {"rep": [], "scr": [], "hit": [], "exp": []}
    worst = 0.0
    for k in range(args.observations):
        route = route[min(args.step, len(route) - 1):]
        pos = tuple(int(x) for x in route[0])
        if pos == goal:
            break
        cells = disc + pos
        cells = cells[((cells >= 0) & (cells < n)).all(axis=1)]
        vals = truth[cells[:, 0], cells[:, 1]]
        on_route = np.zeros((n, n), bool)
        on_route[route[:, 0], route[:, 1]] = True
        hit = bool((on_route[cells[:, 0], cells[:, 1]]
                    & (cur[cells[:, 0], cells[:, 1]] != vals)).any())
        cur[cells[:, 0], cells[:, 1]] = vals

        def replan(cells=cells, vals=vals, pos=pos):
            rp.update(cells, vals)
            return rp.route(pos)

        order = [("rep", replan), ("scr", lambda pos=pos: plan_path(cur, pos, goal))]
        out = {}
        for name, fn in order if k % 2 == 0 else order[::-1]:
            t0 = time.perf_counter()
            out[name] = fn()
            rec[name].append((time.perf_counter() - t0) * 1e3)
        worst = max(worst, abs(out["rep"].cost - out["scr"].cost) / out["scr"].cost)
        rec["hit"].append(hit)
        rec["exp"].append(out["rep"].expanded)
        route = out["rep"].cells
    assert np.array_equal(rp.cost, cur)
    rep0, scr0 = statistics.median(first["rep"]), statistics.median(first["scr"])
    rows = [["first route (a new Replanner)", "3", f"{rep0:.1f}", "—", f"{scr0:.1f}",
             f"{scr0 / rep0:.2f}", "—"]]
    hits = np.array(rec["hit"])
    for label, sel in (("every observation", np.ones(len(hits), bool)),
                       ("observations that changed a cell of the route", hits)):
        rep, scr = np.array(rec["rep"])[sel], np.array(rec["scr"])[sel]
        if not len(rep):
            continue
        rows.append([label, str(len(rep)), f"{np.median(rep):.2f}",
                     f"{np.percentile(rep, 90):.2f} / {rep.max():.1f}", f"{np.median(scr):.1f}",
                     f"{np.median(scr) / np.median(rep):.0f}",
                     f"{int(np.median(np.array(rec['exp'])[sel]))}"])
    note = (f"{n}² risk map (seed {seed}, λ=4) with {args.patches} patches the photo got "
            f"wrong; the robot drives {args.step} cells between observations, each a disc of "
            f"radius {args.radius} px ({len(disc)} cells); {len(hits)} observations to the "
            f"goal or the limit; largest relative cost difference Replanner vs plan_path: "
            f"{worst:.1e} (identical costs: {'yes' if worst <= 1e-9 else 'NO'})")
    return rows, note
