"""Property tests (hypothesis): routes are valid 8-chains, never enter inf, report their own
cost, and no route found by brute force is cheaper."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from refs import bellman_ford, exhaustive_best
from skyroute.planning import NoPathError, plan_path, plan_paths, route_cost

COST = st.one_of(
    st.just(np.inf),
    st.just(0.0),
    st.floats(min_value=0.0, max_value=20.0, allow_nan=False),
    st.sampled_from([1.0, 10.0]),
)


@st.composite
def problems(draw, max_side=8):
    h = draw(st.integers(1, max_side))
    w = draw(st.integers(1, max_side))
    cells = draw(st.lists(COST, min_size=h * w, max_size=h * w))
    cost = np.array(cells, dtype=np.float64).reshape(h, w)
    start = (draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1)))
    goal = (draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1)))
    cost[start] = draw(st.floats(0.0, 20.0))
    cost[goal] = draw(st.floats(0.0, 20.0))
    return cost, start, goal


SETTINGS = settings(max_examples=120, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
METHOD = st.sampled_from([("auto", None), ("dial", False), ("dial", True), ("heap", False),
                          ("heap", True), ("bidial", False)])


@SETTINGS
@given(problems(), st.booleans(), METHOD)
def test_route_is_valid_and_optimal(problem, corner_cutting, method):
    cost, start, goal = problem
    ref = bellman_ford(cost, start, corner_cutting)[goal]
    try:
        p = plan_path(cost, start, goal, corner_cutting=corner_cutting, method=method[0],
                      heuristic=method[1])
    except NoPathError:
        assert ref == np.inf
        return
    cells = p.cells
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
    if len(cells) > 1:
        assert (np.abs(np.diff(cells, axis=0)).max(axis=1) == 1).all()  # 8-connected chain
    assert np.isfinite(cost[cells[:, 0], cells[:, 1]]).all()  # never enters inf
    assert len({tuple(c) for c in cells}) == len(cells)  # no cell visited twice
    assert p.cost == route_cost(cells, cost)  # same arithmetic, same order: bit-equal
    # nothing cheaper exists (brute-force relaxation to a fixpoint)
    assert p.cost <= ref * (1 + 1e-12) + 1e-12
    assert p.cost == pytest.approx(ref, rel=1e-9, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(problems(max_side=3), st.booleans())
def test_no_simple_path_is_cheaper_exhaustive(problem, corner_cutting):
    cost, start, goal = problem
    best = exhaustive_best(cost, start, goal, corner_cutting)
    try:
        got = plan_path(cost, start, goal, corner_cutting=corner_cutting).cost
    except NoPathError:
        assert best == math.inf
        return
    assert got <= best * (1 + 1e-12) + 1e-12 and got == pytest.approx(best, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(problems(max_side=7), st.integers(1, 4), st.data())
def test_multi_goal_equals_single(problem, ngoals, data):
    cost, start, _ = problem
    fin = np.argwhere(np.isfinite(cost))
    assume(len(fin) > 0)
    goals = [tuple(fin[data.draw(st.integers(0, len(fin) - 1))]) for _ in range(ngoals)]
    row = plan_paths(cost, [start], goals, missing="none")[0]
    for g, p in zip(goals, row, strict=True):
        try:
            single = plan_path(cost, start, g).cost
        except NoPathError:
            assert p is None
            continue
        assert p.cost == pytest.approx(single, rel=1e-12, abs=1e-12)
        assert tuple(p.cells[-1]) == g
