"""The reference solvers of refs.py checked against each other, so that a wrong reference
cannot make a wrong planner pass."""

from __future__ import annotations

import math

import numpy as np

from refs import bellman_ford, exhaustive_best, random_map, scipy_costs


def test_references_agree_with_each_other():
    rng = np.random.default_rng(7)
    for _ in range(20):
        h, w = rng.integers(2, 7, 2)
        cost = random_map(rng, h, w)
        cost[0, 0] = 1.0
        for cut in (True, False):
            a = scipy_costs(cost, (0, 0), cut)
            b = bellman_ford(cost, (0, 0), cut)
            assert np.allclose(a, b, rtol=1e-12, equal_nan=False) or np.array_equal(a, b)


def test_exhaustive_matches_bellman_ford_on_tiny_grids():
    rng = np.random.default_rng(8)
    for _ in range(15):
        cost = random_map(rng, 3, 3, inf_frac=0.3)
        cost[0, 0] = cost[2, 2] = 2.0
        for cut in (True, False):
            assert math.isclose(exhaustive_best(cost, (0, 0), (2, 2), cut),
                                bellman_ford(cost, (0, 0), cut)[2, 2], rel_tol=1e-12)


def test_corner_rule_in_reference():
    cost = np.array([[1.0, np.inf], [np.inf, 1.0]])
    assert math.isclose(bellman_ford(cost, (0, 0), True)[1, 1], math.sqrt(2))
    assert bellman_ford(cost, (0, 0), False)[1, 1] == np.inf
