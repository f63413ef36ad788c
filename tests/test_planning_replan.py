"""Replanner (D* Lite): after any sequence of updates its route costs what `plan_path` gives
on the same map, from any start; bad updates are refused and change nothing."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from refs import random_map, road_map, scipy_costs
from skyroute.errors import SkyrouteError
from skyroute.planning import NoPathError, Replanner, plan_path, route_cost
from skyroute.planning.movingai import read_map, read_scen

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "benchmarks" / "movingai"


def _outcome(fn):
    """A route's cost, or the type of error it raised (compared between planners)."""
    try:
        return fn()
    except (NoPathError, SkyrouteError) as e:
        return type(e)


def _check_route(rp: Replanner, start, cut: bool):
    """Compare one Replanner route with plan_path on the Replanner's current map; return
    its cost (or the error type) after checking that the route is a valid chain."""
    cur = np.array(rp.cost)
    ref = _outcome(lambda: plan_path(cur, start, rp.goal, corner_cutting=cut).cost)
    p = _outcome(lambda: rp.route(start))
    if isinstance(ref, type):
        assert p is ref, (start, ref, p)
        return ref
    assert not isinstance(p, type), (start, ref, p)
    cells = p.cells
    assert tuple(cells[0]) == tuple(start) and tuple(cells[-1]) == rp.goal
    if len(cells) > 1:
        steps = np.abs(np.diff(cells, axis=0))
        assert (steps.max(axis=1) == 1).all()
        if not cut:  # no diagonal past an inf cell
            diag = (steps == 1).all(axis=1)
            a, b = cells[:-1][diag], cells[1:][diag]
            assert np.isfinite(cur[a[:, 0], b[:, 1]]).all()
            assert np.isfinite(cur[b[:, 0], a[:, 1]]).all()
    assert np.isfinite(cur[cells[:, 0], cells[:, 1]]).all()
    assert p.cost == route_cost(cells, cur)
    assert p.cost == pytest.approx(ref, rel=1e-9, abs=1e-12)
    return p.cost


def _random_update(rng, h, w, zero: bool):
    k = int(rng.integers(1, 7))
    cells = np.stack([rng.integers(0, h, k), rng.integers(0, w, k)], axis=1)
    lo = 0.0 if zero else 0.2
    kind = rng.random()
    if kind < 0.3:
        vals = np.full(k, np.inf)  # blocking
    elif kind < 0.6:
        vals = rng.choice(np.array([np.inf, lo, 1.0, 10.0]), k)
    else:
        vals = rng.uniform(lo, 8.0, k)
    return cells, vals


@pytest.mark.parametrize("zero", [False, True])
def test_random_updates_match_plan_path(zero):
    """Thousands of random updates on small maps (inf cells, cost rises and falls, costs
    below the heuristic's scale), each followed by routes from several starts."""
    rng = np.random.default_rng(30 + zero)
    updates = 0
    for _ in range(60):
        h, w = 12, 15
        cost = random_map(rng, h, w, inf_frac=rng.uniform(0.0, 0.35), lo=0.5, hi=5.0)
        if zero:
            cost[rng.random((h, w)) < 0.15] = 0.0
        goal = (int(rng.integers(h)), int(rng.integers(w)))
        cost[goal] = 1.0
        cut = bool(rng.integers(2))
        rp = Replanner(cost, goal, corner_cutting=cut)
        cur = cost.copy()
        for _ in range(25):
            cells, vals = _random_update(rng, h, w, zero)
            rp.update(cells, vals)
            cur[cells[:, 0], cells[:, 1]] = vals
            updates += 1
            assert np.array_equal(rp.cost, cur)
            for _ in range(2):
                _check_route(rp, (int(rng.integers(h)), int(rng.integers(w))), cut)
        if not zero:
            assert rp.fallbacks == 0  # the incremental search alone was right every time
    assert updates >= 1500


def test_a_moving_robot_on_a_road_map():
    """The use it is built for: a robot drives along its route and sees a disc around it;
    what it sees differs from the map (blocked roads, cheaper fields)."""
    rng = np.random.default_rng(7)
    n = 64
    cost = road_map(rng, n)
    truth = cost.copy()
    for _ in range(25):
        r, c = rng.integers(0, n, 2)
        truth[r:r + 6, c:c + 6] = rng.choice([np.inf, 30.0, 1.0])
    goal, start = (n - 3, n - 3), (2, 2)
    truth[goal] = truth[start] = 1.0
    yy, xx = np.mgrid[-6:7, -6:7]
    disc = np.stack([yy[yy ** 2 + xx ** 2 <= 36], xx[yy ** 2 + xx ** 2 <= 36]], axis=1)
    for cut in (True, False):
        rp = Replanner(cost, goal, corner_cutting=cut)
        pos = start
        for _ in range(200):
            seen = disc + pos
            seen = seen[((seen >= 0) & (seen < n)).all(axis=1)]
            rp.update(seen, truth[seen[:, 0], seen[:, 1]])
            got = _check_route(rp, pos, cut)
            if isinstance(got, type) or pos == goal:
                break
            pos = tuple(int(x) for x in rp.route(pos).cells[min(3, len(rp.route(pos)) - 1)])
        assert pos == goal
        assert rp.fallbacks == 0


def test_against_scipy_from_every_start():
    """An independent reference: scipy's Dijkstra from the goal gives every start's cost."""
    rng = np.random.default_rng(3)
    cost = random_map(rng, 9, 11, inf_frac=0.2)
    goal = (4, 5)
    cost[goal] = 1.0
    rp = Replanner(cost, goal, corner_cutting=False)
    rp.update(np.array([[0, 0], [4, 4], [3, 5]]), np.array([np.inf, 0.7, 9.0]))
    cur = np.array(rp.cost)
    ref = scipy_costs(cur, goal, corner_cutting=False)  # steps are symmetric
    for r in range(9):
        for c in range(11):
            if not np.isfinite(cur[r, c]):
                continue
            if np.isfinite(ref[r, c]):
                assert rp.route((r, c)).cost == pytest.approx(ref[r, c], rel=1e-9)
            else:
                with pytest.raises(NoPathError):
                    rp.route((r, c))


def test_start_on_goal_unreachable_and_reopened():
    cost = np.ones((5, 5))
    rp = Replanner(cost, (0, 0))
    p = rp.route((0, 0))
    assert p.cells.tolist() == [[0, 0]] and p.cost == 0.0 and p.length == 0.0
    wall = np.array([[2, c] for c in range(5)])
    rp.update(wall, np.full(5, np.inf))
    with pytest.raises(NoPathError, match="walled off"):
        rp.route((4, 4))
    assert rp.route((1, 3)).cost == pytest.approx(plan_path(rp.cost, (1, 3), (0, 0)).cost)
    rp.update(wall[2:3], [2.0])  # a gap
    assert _check_route(rp, (4, 4), True) == pytest.approx(
        plan_path(rp.cost, (4, 4), (0, 0)).cost)


def test_start_or_goal_on_inf():
    cost = np.ones((4, 4))
    cost[1, 1] = np.inf
    with pytest.raises(SkyrouteError, match="goal .* impassable"):
        Replanner(cost, (1, 1))
    rp = Replanner(cost, (3, 3))
    with pytest.raises(SkyrouteError, match="start .* impassable"):
        rp.route((1, 1))
    rp.update([[3, 3]], [np.inf])  # the goal itself blocked: as plan_path, an error
    with pytest.raises(SkyrouteError, match="goal .* impassable"):
        rp.route((0, 0))


@pytest.mark.parametrize(("cells", "costs", "match"), [
    (np.array([[0, 0, 1]]), [1.0], "cells must be an integer"),
    (np.array([0, 0]), [1.0], "cells must be an integer"),
    (np.array([[0.0, 1.0]]), [1.0], "cells must be an integer"),
    (np.array([[True, False]]), [1.0], "cells must be an integer"),
    (np.array([[0, 0], [1, 1]]), [1.0], r"costs must have shape \(2,\)"),
    (np.array([[0, 0]]), [[1.0]], r"costs must have shape \(1,\)"),
    (np.array([[0, 0], [4, 1]]), [1.0, 1.0], r"cell \(4, 1\) is outside the 4x6"),
    (np.array([[-1, 0]]), [1.0], "outside"),
    (np.array([[0, 6]]), [1.0], "outside"),
    (np.array([[0, 0], [1, 1]]), [1.0, -2.0], "not a cost"),
    (np.array([[0, 0], [1, 1]]), [np.nan, 1.0], "not a cost"),
    (np.array([[0, 0]]), [-np.inf], "not a cost"),
    (np.array([[0, 0]]), ["a"], "costs must be real"),
    (np.array([[0, 0]]), [True], "costs must be real"),
])
def test_bad_updates_change_nothing(cells, costs, match):
    cost = np.arange(1.0, 25.0).reshape(4, 6)
    rp = Replanner(cost, (3, 5))
    before = rp.route((0, 0))
    with pytest.raises(SkyrouteError, match=match) as err:
        rp.update(cells, costs)
    assert "\n" not in str(err.value)
    assert np.array_equal(rp.cost, cost)
    after = rp.route((0, 0))
    assert after.cost == before.cost and np.array_equal(after.cells, before.cells)


def test_cost_is_a_read_only_copy_and_empty_updates_are_no_ops():
    cost = np.ones((3, 4))
    rp = Replanner(cost, (2, 3))
    rp.update(np.zeros((0, 2), dtype=int), np.zeros(0))
    rp.update([], [])
    rp.update([[0, 1], [0, 1]], [5.0, 7.0])  # listed twice: the last cost wins
    assert rp.cost[0, 1] == 7.0 and cost[0, 1] == 1.0
    with pytest.raises(ValueError):
        rp.cost[0, 0] = 3.0
    with pytest.raises(SkyrouteError, match="goal"):
        Replanner(cost, (3, 0))


MAPS = ["den312d", "Boston_0_512", "maze512-4-6"]


@pytest.mark.skipif(not DATA.is_dir() and not os.environ.get("CI"),
                    reason="Moving AI data not present")
@pytest.mark.parametrize("name", MAPS)
def test_movingai_with_blocking_updates(name):
    """corner_cutting=False: first the .scen optimum, then random blocks dropped near the
    route (and some cleared again), compared with plan_path after each."""
    cost = read_map(DATA / f"{name}.map")
    scen = read_scen(DATA / f"{name}.map.scen")
    rng = np.random.default_rng(5)
    order = np.argsort(scen.bucket, kind="stable")
    for i in order[np.linspace(len(order) // 3, len(order) - 1, 3).astype(int)]:
        start, goal = tuple(scen.start[i]), tuple(scen.goal[i])
        rp = Replanner(cost, goal, corner_cutting=False)
        assert rp.route(start).cost == pytest.approx(scen.optimal[i], rel=1e-6)
        pos = start
        for _ in range(8):
            p = _outcome(lambda pos=pos, rp=rp: rp.route(pos))
            if isinstance(p, type) or len(p) < 4:
                break
            pos = tuple(int(x) for x in p.cells[len(p) // 4])
            r, c = p.cells[len(p) // 2]
            block = np.array([[r + a, c + b] for a in range(-2, 3) for b in range(-2, 3)])
            block = block[((block >= 0) & (block < cost.shape)).all(axis=1)]
            block = block[[tuple(x) not in (pos, goal) for x in block]]
            vals = np.where(rng.random(len(block)) < 0.8, np.inf, 1.0)
            rp.update(block, vals)
            _check_route(rp, pos, False)
        assert rp.fallbacks == 0


def test_large_updates_start_a_new_search():
    """An update of most of the map takes the new-search path; routes stay exact, and
    small updates after it are repaired incrementally again."""
    rng = np.random.default_rng(11)
    n = 80
    cost = road_map(rng, n)
    goal = (n - 1, n - 1)
    for cut in (True, False):
        rp = Replanner(cost, goal, corner_cutting=cut)
        _check_route(rp, (0, 0), cut)
        rr, cc = np.mgrid[0:n, 0:n]
        cells = np.stack([rr.ravel(), cc.ravel()], axis=1)
        vals = random_map(rng, n, n, inf_frac=0.15).ravel()
        vals[-1] = 1.0  # the goal stays passable
        rp.update(cells, vals)
        assert rp._fresh  # noqa: SLF001 - the path under test
        free = np.argwhere(np.isfinite(rp.cost))
        for _ in range(5):
            _check_route(rp, tuple(int(x) for x in free[rng.integers(len(free))]), cut)
            blk = cells[rng.integers(0, len(cells), 20)]
            rp.update(blk, rng.uniform(0.5, 5.0, 20))
            assert not rp._fresh  # noqa: SLF001
        assert rp.fallbacks == 0
