"""The planner against scikit-image, scipy and exhaustive search; its API and its errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from skimage.graph import MCP_Geometric, route_through_array

from refs import bellman_ford, random_map, road_map, scipy_costs
from skyroute.errors import SkyrouteError
from skyroute.planning import (
    NoPathError,
    Path,
    nearest_free,
    plan_path,
    plan_paths,
    route_cost,
    route_length,
)
from skyroute.planning import search as S

METHODS = [("dial", False), ("dial", True), ("heap", False), ("heap", True), ("auto", None),
           ("bidial", False)]


def _pair(rng, cost):
    fin = np.argwhere(np.isfinite(cost))
    s, g = fin[rng.integers(len(fin), size=2)]
    return tuple(int(x) for x in s), tuple(int(x) for x in g)


def _check_route(p: Path, cost, start, goal, corner_cutting=True):
    cells = p.cells
    assert cells.dtype.kind == "i" and cells.ndim == 2 and cells.shape[1] == 2
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
    steps = np.abs(np.diff(cells, axis=0))
    assert (steps.max(axis=1) == 1).all() if len(steps) else True
    assert np.isfinite(cost[cells[:, 0], cells[:, 1]]).all()
    if not corner_cutting:
        diag = (steps == 1).all(axis=1)
        a, b = cells[:-1][diag], cells[1:][diag]
        assert np.isfinite(cost[a[:, 0], b[:, 1]]).all()
        assert np.isfinite(cost[b[:, 0], a[:, 1]]).all()
    assert p.cost == pytest.approx(route_cost(cells, cost), rel=1e-12)
    assert p.length == pytest.approx(route_length(cells), rel=1e-12)


@pytest.mark.parametrize(("method", "heuristic"), METHODS)
def test_matches_route_through_array_on_random_maps_with_inf(method, heuristic):
    rng = np.random.default_rng(11)
    checked = unreachable = 0
    for _ in range(120):
        h, w = rng.integers(1, 25, 2)
        cost = random_map(rng, h, w, inf_frac=rng.uniform(0, 0.4), lo=rng.uniform(0.01, 2),
                          hi=rng.uniform(2, 50))
        if not np.isfinite(cost).any():
            continue
        s, g = _pair(rng, cost)
        try:
            ref_path, ref = route_through_array(cost, s, g, fully_connected=True,
                                                geometric=True)
        except ValueError:
            with pytest.raises(NoPathError):
                plan_path(cost, s, g, method=method, heuristic=heuristic)
            unreachable += 1
            continue
        p = plan_path(cost, s, g, method=method, heuristic=heuristic)
        assert p.cost == pytest.approx(ref, rel=1e-9, abs=0)
        _check_route(p, cost, s, g)
        checked += 1
    assert checked > 60 and unreachable > 3


def test_matches_mcp_geometric_everywhere_on_a_risk_map():
    rng = np.random.default_rng(3)
    cost = road_map(rng, 96)
    cost[rng.random(cost.shape) < 0.1] = np.inf
    cost[0, 0] = 1.0
    cum, _ = MCP_Geometric(cost, fully_connected=True).find_costs([(0, 0)])
    goals = np.argwhere(np.isfinite(cum))[::37]
    paths = plan_paths(cost, [(0, 0)], goals)[0]
    got = np.array([p.cost for p in paths])
    np.testing.assert_allclose(got, cum[goals[:, 0], goals[:, 1]], rtol=1e-9, atol=0)


def test_large_risk_map_exact_against_skimage():
    rng = np.random.default_rng(5)
    cost = road_map(rng, 300, lam=6.0)
    s, g = (3, 4), (290, 296)
    _, ref = route_through_array(cost, s, g)
    for method in ("dial", "heap", "bidial"):
        p = plan_path(cost, s, g, method=method)
        assert p.cost == pytest.approx(ref, rel=1e-9, abs=0)
        _check_route(p, cost, s, g)


@pytest.mark.parametrize("corner_cutting", [True, False])
def test_two_sided_search_on_a_large_map(corner_cutting):
    """Mid-map pairs on a map large enough that "auto" searches from both ends: the same
    costs as the one-sided search (1e-9) and MCP_Geometric's, walls and all."""
    rng = np.random.default_rng(8)
    cost = road_map(rng, 300, lam=6.0)
    cost[rng.random(cost.shape) < 0.08] = np.inf
    s = (150, 40)
    cost[s] = 1.0
    cum = MCP_Geometric(cost, fully_connected=True).find_costs([s])[0]
    assert cost.size >= S.BIDIAL_MIN_CELLS  # "auto" takes the two-sided search here
    for g in [(150, 260), (40, 120), (250, 200), (151, 41), (150, 40), (299, 299), (0, 0)]:
        cost[g] = min(cost[g], 10.0) if np.isfinite(cost[g]) else 5.0
        one = _outcome(lambda g=g: plan_path(cost, s, g, corner_cutting=corner_cutting,
                                              method="dial"))
        two = _outcome(lambda g=g: plan_path(cost, s, g, corner_cutting=corner_cutting))
        if isinstance(one, type):
            assert two is one
            continue
        assert two.cost == pytest.approx(one.cost, rel=1e-9, abs=1e-12)
        _check_route(two, cost, s, g, corner_cutting)
        if corner_cutting:
            cum = MCP_Geometric(cost, fully_connected=True).find_costs([s])[0]
            assert two.cost == pytest.approx(cum[g], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("corner_cutting", [True, False])
def test_two_sided_search_lets_the_slow_end_catch_up(corner_cutting):
    """Start on a road across the map, goal 50 cells off it in a field of 10s: the road
    side's front runs along the road, so the side with fewer open entries scans next and
    the field side grows further. Same cost as the one-sided search, in under 0.35 of its
    expansions (sides that kept to the same radius needed 0.50 here)."""
    cost = np.full((300, 300), 10.0)
    cost[148:153, :] = 1.0
    s, g = (150, 150), (100, 150)
    two = plan_path(cost, s, g, corner_cutting=corner_cutting)
    one = plan_path(cost, s, g, corner_cutting=corner_cutting, method="dial")
    assert two.cost == pytest.approx(one.cost, rel=1e-9)
    _check_route(two, cost, s, g, corner_cutting)
    assert two.expanded < 0.35 * one.expanded


def _outcome(fn):
    try:
        return fn()
    except NoPathError as e:
        return type(e)


@pytest.mark.parametrize("corner_cutting", [True, False])
@pytest.mark.parametrize(("method", "heuristic"), METHODS)
def test_matches_scipy_dijkstra_both_corner_rules(method, heuristic, corner_cutting):
    rng = np.random.default_rng(17)
    for _ in range(25):
        h, w = rng.integers(2, 14, 2)
        cost = random_map(rng, h, w, inf_frac=0.3)
        if np.isfinite(cost).sum() < 2:
            continue
        s, g = _pair(rng, cost)
        ref = scipy_costs(cost, s, corner_cutting)[g]
        if not np.isfinite(ref):
            with pytest.raises(NoPathError):
                plan_path(cost, s, g, corner_cutting=corner_cutting, method=method,
                          heuristic=heuristic)
            continue
        p = plan_path(cost, s, g, corner_cutting=corner_cutting, method=method,
                      heuristic=heuristic)
        assert p.cost == pytest.approx(ref, rel=1e-9, abs=1e-12)
        _check_route(p, cost, s, g, corner_cutting)


def test_corner_cutting_rule():
    cost = np.array([[1.0, np.inf, 1.0], [np.inf, 1.0, 1.0], [1.0, 1.0, 1.0]])
    # with cutting: straight diagonal (0,0)->(1,1); skimage agrees
    p = plan_path(cost, (0, 0), (1, 1))
    assert p.cost == pytest.approx(math.sqrt(2)) and len(p) == 2
    assert p.cost == pytest.approx(route_through_array(cost, (0, 0), (1, 1))[1])
    # without: (0,0) is boxed in (both diagonal cut cells are inf)
    with pytest.raises(NoPathError):
        plan_path(cost, (0, 0), (1, 1), corner_cutting=False)
    # one cut cell inf is enough to refuse the diagonal (0,2)->(1,1)
    p = plan_path(cost, (0, 2), (1, 1), corner_cutting=False)
    assert p.cost == pytest.approx(2.0) and len(p) == 3


def test_zero_costs_use_heap_and_stay_exact():
    rng = np.random.default_rng(2)
    for _ in range(20):
        cost = random_map(rng, 9, 9, inf_frac=0.2, lo=0, hi=3)
        cost[rng.random(cost.shape) < 0.3] = 0.0
        if np.isfinite(cost).sum() < 2:
            continue
        s, g = _pair(rng, cost)
        ref = bellman_ford(cost, s, True)[g]
        if np.isfinite(ref):
            assert plan_path(cost, s, g).cost == pytest.approx(ref, rel=1e-9, abs=1e-12)


def test_choice_of_queue_and_heuristic():
    assert S._choose(1.0, 10.0, "auto", None, True) == ("dial", 0.0)
    assert S._choose(1.0, 1.0, "auto", None, True) == ("dial", 1.0)
    assert S._choose(1.0, 1.0, "auto", None, False) == ("dial", 0.0)  # multi-goal: Dijkstra
    assert S._choose(0.0, 10.0, "auto", None, True)[0] == "heap"
    assert S._choose(1e-6, 10.0, "auto", None, True)[0] == "heap"  # too wide a range
    assert S._choose(0.0, 10.0, "dial", None, True)[0] == "heap"  # zero steps: no buckets
    assert S._choose(1e-300, 1.0, "dial", None, True)[0] == "heap"  # ring too long
    assert S._choose(1.0, 1000.0, "heap", None, True)[0] == "heap"
    with pytest.raises(SkyrouteError, match="unknown search method 'bogus'"):
        S._choose(1.0, 2.0, "bogus", None, True)


def test_pool_growth_resumes_exactly():
    rng = np.random.default_rng(9)
    cost = road_map(rng, 120)
    w2 = cost.shape[1]
    src = np.array([1 * w2 + 1])
    goal = np.array([119 * w2 + 119])
    small = S._search(cost, src, goal, True, "dial", False, pool=16)[0]
    big = S._search(cost, src, goal, True, "dial", False, pool=10**6)[0]
    assert np.isfinite(big[goal[0]]) and small[goal[0]] == big[goal[0]]
    astar = S._search(cost, src, goal, True, "dial", True, pool=16)[0]
    assert astar[goal[0]] == pytest.approx(big[goal[0]], rel=1e-12)


def test_start_equals_goal_and_single_cell():
    p = plan_path(np.array([[3.0]]), (0, 0), (0, 0))
    assert p.cost == 0 and p.length == 0 and p.cells.tolist() == [[0, 0]]
    p = plan_path(np.ones((4, 4)), (2, 1), (2, 1))
    assert len(p) == 1


def test_integer_cost_maps_are_accepted():
    cost = np.ones((5, 6), dtype=np.int32) * 2
    p = plan_path(cost, (0, 0), (4, 5))
    assert p.cost == pytest.approx(route_through_array(cost.astype(float), (0, 0), (4, 5))[1])


def test_plan_paths_one_search_per_source_matches_single_searches():
    rng = np.random.default_rng(4)
    cost = random_map(rng, 30, 30, inf_frac=0.15)
    fin = np.argwhere(np.isfinite(cost))
    sources = fin[rng.integers(len(fin), size=3)]
    goals = fin[rng.integers(len(fin), size=6)]
    goals[1] = goals[0]  # a repeated goal
    out = plan_paths(cost, sources, goals, missing="none")
    assert len(out) == 3 and all(len(row) == 6 for row in out)
    for i, s in enumerate(sources):
        for j, g in enumerate(goals):
            try:
                single = plan_path(cost, tuple(s), tuple(g))
            except NoPathError:
                assert out[i][j] is None
                continue
            assert out[i][j].cost == pytest.approx(single.cost, rel=1e-12)
            _check_route(out[i][j], cost, tuple(s), tuple(g))
    # the multi-goal search stops early: fewer expansions for near goals than a full sweep
    near = plan_paths(cost, [sources[0]], [sources[0]])[0][0]
    assert near.expanded < np.isfinite(cost).sum()


def test_plan_paths_unreachable_goal():
    cost = np.ones((5, 5))
    cost[:, 2] = np.inf
    with pytest.raises(NoPathError):
        plan_paths(cost, [(0, 0)], [(0, 1), (0, 4)])
    out = plan_paths(cost, [(0, 0)], [(0, 1), (0, 4)], missing="none")
    assert out[0][1] is None and out[0][0].cost == 1.0
    assert plan_paths(cost, [(0, 0)], np.zeros((0, 2), int)) == [[]]


def test_nearest_free():
    cost = np.ones((7, 7))
    cost[1:6, 1:6] = np.inf
    assert nearest_free(cost, (3, 3)) in {(0, 3), (3, 0), (6, 3), (3, 6)}
    assert nearest_free(cost, (2, 1)) == (2, 0)
    assert nearest_free(cost, (0, 0)) == (0, 0)
    with pytest.raises(NoPathError):
        nearest_free(np.full((3, 3), np.inf), (1, 1))
    with pytest.raises(SkyrouteError, match='\\(9, 0\\) is outside the cost map'):
        nearest_free(cost, (9, 0))


@pytest.mark.parametrize(
    ("cost", "start", "goal", "match"),
    [
        (np.ones((3, 3)), (3, 0), (0, 0), "outside"),
        (np.ones((3, 3)), (0, 0), (0, -1), "outside"),
        (np.ones((3, 3)), (0, 0), (0, 1.5), "integers"),
        (np.ones((3, 3)), (0,), (0, 1), "pair"),
        (np.array([[np.inf, 1.0]]), (0, 0), (0, 1), "impassable"),
        (np.array([[1.0, np.inf]]), (0, 0), (0, 1), "impassable"),
        (np.array([[1.0, np.nan]]), (0, 0), (0, 0), "NaN"),
        (np.array([[1.0, -1.0]]), (0, 0), (0, 0), "negative"),
        (np.array([[1.0, -np.inf]]), (0, 0), (0, 0), "negative"),
        (np.ones((2, 2, 2)), (0, 0), (0, 0), "2-D"),
        (np.ones((0, 3)), (0, 0), (0, 0), "empty"),
        (np.ones((2, 2), dtype=bool), (0, 0), (0, 0), "dtype"),
        (np.array([["a", "b"]]), (0, 0), (0, 0), "dtype"),
        (np.ones((2, 2), dtype=complex), (0, 0), (0, 0), "dtype"),
    ],
)
def test_clear_errors(cost, start, goal, match):
    with pytest.raises(SkyrouteError, match=match):
        plan_path(cost, start, goal)


def test_no_path_error_is_a_skyroute_error():
    cost = np.ones((3, 3))
    cost[1, :] = np.inf
    with pytest.raises(NoPathError, match="no route") as e:
        plan_path(cost, (0, 0), (2, 2))
    assert isinstance(e.value, SkyrouteError)


def test_input_is_not_modified():
    rng = np.random.default_rng(0)
    cost = random_map(rng, 10, 10)
    cost[0, 0] = cost[9, 9] = 1.0
    before = cost.copy()
    try:
        plan_path(cost, (0, 0), (9, 9))
    except NoPathError:
        pass
    assert np.array_equal(cost, before)


def test_workspace_is_under_64_bytes_per_cell():
    import tracemalloc

    rng = np.random.default_rng(1)
    cost = road_map(rng, 256)
    plan_path(cost, (0, 0), (255, 255))  # compiled already; measure a clean call
    for method in ("dial", "heap", "bidial"):
        tracemalloc.start()
        plan_path(cost, (0, 0), (255, 255), method=method)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak / cost.size <= 64
        assert S.workspace_bytes_per_cell(method) <= 64


def test_scan_reports_finite_range_and_bad_values():
    rng = np.random.default_rng(6)
    for n in (1, 3, 4, 5, 17, 1000, 40000):
        a = rng.uniform(0.5, 9.0, n)
        a[rng.random(n) < 0.3] = np.inf
        ok, lo, hi = S._scan(a.reshape(1, n))
        fin = a[np.isfinite(a)]
        assert ok and (lo, hi) == ((fin.min(), fin.max()) if fin.size else (0.0, 0.0))
    for n in (3, 40000):  # the small-map and the large-map code path
        a = np.ones((1, n))
        for bad in (np.nan, -1e-300, -np.inf):
            a[0, n // 2] = bad
            assert S._scan(a)[0] is False
        a[:] = np.inf
        assert S._scan(a) == (True, 0.0, 0.0)


def test_too_large_map_is_refused_before_any_copy():
    huge = np.broadcast_to(np.float64(1.0), (1 << 16, 1 << 15))  # 2**31 cells, no memory
    with pytest.raises(SkyrouteError, match="2\\*\\*31"):
        plan_path(huge, (0, 0), (1, 1))


@pytest.mark.parametrize("pocket", ["start", "goal", "none"])
def test_two_sided_search_walled_off(pocket):
    """A closed ring around one end: the two-sided search ("auto" on this map size) ends
    as soon as that side runs dry and raises NoPathError, like the one-sided one."""
    rng = np.random.default_rng(2)
    cost = road_map(rng, 300)
    s, g = (100, 100), (200, 180)
    ring = (slice(90, 111), slice(90, 111)) if pocket == "start" else (
        slice(190, 211), slice(170, 191))
    if pocket != "none":
        box = np.zeros(cost.shape, bool)
        box[ring] = True
        inner = np.zeros(cost.shape, bool)
        inner[ring[0].start + 1:ring[0].stop - 1, ring[1].start + 1:ring[1].stop - 1] = True
        cost[box & ~inner] = np.inf
    assert cost.size >= S.BIDIAL_MIN_CELLS
    for cut in (True, False):
        if pocket == "none":
            p = plan_path(cost, s, g, corner_cutting=cut)
            one = plan_path(cost, s, g, corner_cutting=cut, method="dial")
            assert p.cost == pytest.approx(one.cost, rel=1e-9)
            continue
        for method in ("auto", "dial"):
            with pytest.raises(NoPathError, match="walled off"):
                plan_path(cost, s, g, corner_cutting=cut, method=method)


def test_the_search_kernels_release_the_gil():
    """The viewer plans each query on its own thread: the compiled searches must not hold
    the GIL, or the threads would take turns on one core."""
    from skyroute.planning import _bidial, _dial, _heap, _kernels

    kernels = [f for m in (_bidial, _dial, _heap, _kernels) for f in vars(m).values()
               if hasattr(f, "targetoptions") and f.__module__ == m.__name__]
    assert len(kernels) >= 10
    assert all(f.targetoptions.get("nogil") for f in kernels), \
        [f.__name__ for f in kernels if not f.targetoptions.get("nogil")]
