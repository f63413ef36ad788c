"""Cost maps (paper's Eq. 1), CVaR over MC samples, the U of Eq. 1, and route metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skyroute.classes import NUM_CLASSES, default_costs, id_of, navigable
from skyroute.errors import SkyrouteError
from skyroute.planning import (
    class_weights,
    cost_map,
    cvar_cost,
    mc_uncertainty,
    offroad_fraction,
    plan_path,
    regret,
    route_cost,
    route_length,
    surprise,
)

ROAD, BUILDING = id_of("road"), id_of("building")


def test_cost_map_is_class_cost_plus_lambda_u():
    rng = np.random.default_rng(0)
    labels = rng.integers(0, id_of("water"), (12, 9)).astype(np.uint8)  # the finite-cost classes
    u = rng.random((12, 9)).astype(np.float32) * 0.2
    c = cost_map(labels, u, lam=3.5)
    assert c.dtype == np.float64 and c.shape == labels.shape
    np.testing.assert_allclose(c, default_costs()[labels] + 3.5 * u.astype(np.float64))
    assert np.array_equal(cost_map(labels), default_costs()[labels])
    assert set(np.unique(cost_map(labels))) == {1.0, 10.0}
    custom = np.arange(NUM_CLASSES, dtype=float)
    custom[BUILDING] = np.inf
    c2 = cost_map(labels, u, lam=1.0, class_costs=custom)
    assert np.isinf(c2[labels == BUILDING]).all()
    assert np.isfinite(c2[labels != BUILDING]).all()


def test_larger_lambda_avoids_uncertain_road():
    labels = np.full((9, 15), BUILDING, np.uint8)
    labels[4, :] = ROAD  # a short road, uncertain in the middle
    labels[8, :] = ROAD  # a long safe detour
    labels[4:9, 0] = ROAD
    labels[4:9, 14] = ROAD
    u = np.zeros(labels.shape)
    u[4, 5:10] = 0.25
    low = plan_path(cost_map(labels, u, lam=0.0), (4, 0), (4, 14))
    high = plan_path(cost_map(labels, u, lam=200.0), (4, 0), (4, 14))
    assert (low.cells[:, 0] == 4).all()
    assert (high.cells[:, 0] == 8).any() and high.length > low.length


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"labels": np.zeros((3,), np.uint8)}, "2-D"),
        ({"labels": np.zeros((2, 2))}, "integer"),
        ({"labels": np.full((2, 2), NUM_CLASSES, np.uint8)}, "class costs"),
        ({"labels": np.zeros((2, 2), np.uint8), "lam": 1.0}, "uncertainty"),
        ({"labels": np.zeros((2, 2), np.uint8), "lam": -1.0}, "lam"),
        ({"labels": np.zeros((2, 2), np.uint8), "lam": np.nan}, "lam"),
        ({"labels": np.zeros((2, 2), np.uint8), "uncertainty": np.zeros((3, 2))}, "shape"),
        ({"labels": np.zeros((2, 2), np.uint8), "uncertainty": np.full((2, 2), -1.0)}, ">= 0"),
        ({"labels": np.zeros((2, 2), np.uint8), "class_costs": np.array([np.nan])}, "class"),
        ({"labels": np.zeros((2, 2), np.uint8), "class_costs": np.array([-1.0])}, "class"),
    ],
)
def test_cost_map_errors(kwargs, match):
    with pytest.raises(SkyrouteError, match=match):
        cost_map(**kwargs)


def test_mc_uncertainty_is_mean_over_classes_of_variance_over_samples():
    rng = np.random.default_rng(1)
    p = rng.dirichlet(np.ones(NUM_CLASSES), size=(5, 4, 3)).transpose(0, 3, 1, 2)  # (n, K, H, W)
    u = mc_uncertainty(p)
    r, c = 2, 1
    manual = np.mean([np.var(p[:, k, r, c]) for k in range(NUM_CLASSES)])
    assert u.shape == (4, 3) and u[r, c] == pytest.approx(manual)
    assert np.allclose(mc_uncertainty(np.repeat(p[:1], 4, axis=0)), 0)


def _cvar_reference(values: np.ndarray, alpha: float) -> float:
    """CVaR of n equally likely values by integrating the upper quantile function."""
    v = np.sort(values)[::-1]
    n = len(v)
    total, remaining = 0.0, alpha
    for x in v:
        take = min(1.0 / n, remaining)
        if take <= 0:
            break
        total += take * x
        remaining -= take
    return total / alpha


@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.25, 1 / 3, 0.5, 0.9, 1.0])
def test_cvar_of_labels_matches_definition(alpha):
    rng = np.random.default_rng(2)
    costs = np.array([1.0, 1.0, 2.0, 4.0, 7.0, 10.0, 0.0, 3.0, 5.0])
    s = rng.integers(0, NUM_CLASSES, (20, 6, 5))
    got = cvar_cost(s, alpha, class_costs=costs)
    for r in range(6):
        for c in range(5):
            assert got[r, c] == pytest.approx(_cvar_reference(costs[s[:, r, c]], alpha))


def test_cvar_limits_and_order():
    rng = np.random.default_rng(3)
    s = rng.integers(0, NUM_CLASSES, (10, 8, 8))
    mean = default_costs()[s].mean(axis=0)
    worst = default_costs()[s].max(axis=0)
    np.testing.assert_allclose(cvar_cost(s, 1.0), mean)
    np.testing.assert_allclose(cvar_cost(s, 1e-6), worst)
    a, b = cvar_cost(s, 0.2), cvar_cost(s, 0.6)
    assert (a >= b - 1e-12).all() and (b >= mean - 1e-12).all()


def test_cvar_probabilities_one_hot_equal_labels_and_soft_mix():
    rng = np.random.default_rng(4)
    s = rng.integers(0, id_of("water"), (8, 5, 5))
    onehot = np.eye(NUM_CLASSES, dtype=np.float32)[s].transpose(0, 3, 1, 2)
    np.testing.assert_allclose(cvar_cost(onehot, 0.3), cvar_cost(s, 0.3), rtol=1e-6)
    # soft: 30 % building in every sample -> CVaR_0.3 is the building cost exactly
    p = np.zeros((4, NUM_CLASSES, 2, 2), np.float32)
    p[:, BUILDING] = 0.3
    p[:, ROAD] = 0.7
    np.testing.assert_allclose(cvar_cost(p, 0.3), 10.0, rtol=1e-6)
    np.testing.assert_allclose(cvar_cost(p, 0.6), 0.5 * 10 + 0.5 * 1, rtol=1e-6)
    assert class_weights(p, NUM_CLASSES).sum(axis=0) == pytest.approx(1.0)


def test_cvar_lethal_class():
    costs = default_costs()
    costs[BUILDING] = np.inf
    s = np.zeros((10, 1, 2), np.uint8)
    s[0, 0, 0] = BUILDING  # one sample in ten says building
    assert np.isinf(cvar_cost(s, 0.1, costs)[0, 0])
    assert cvar_cost(s, 0.1, costs)[0, 1] == 1.0


@pytest.mark.parametrize(
    ("samples", "alpha", "match"),
    [
        (np.zeros((3, 2, 2), np.uint8), 0.0, "alpha"),
        (np.zeros((3, 2, 2), np.uint8), 1.5, "alpha"),
        (np.zeros((3, 2, 2)), 0.5, "integer"),
        (np.full((3, 2, 2), 9), 0.5, "ids"),
        (np.zeros((2, 2)), 0.5, "shape"),
        (np.zeros((3, 4, 2, 2), np.float32), 0.5, "classes"),
        (np.zeros((3, NUM_CLASSES, 2, 2), np.float32), 0.5, "sum to 1"),
        (np.full((3, NUM_CLASSES, 2, 2), np.nan, np.float32), 0.5, "probabilities"),
        (np.zeros((0, 2, 2), np.uint8), 0.5, "sample"),
    ],
)
def test_cvar_errors(samples, alpha, match):
    with pytest.raises(SkyrouteError, match=match):
        cvar_cost(samples, alpha)


def test_route_cost_and_length():
    cost = np.array([[1.0, 2.0], [3.0, 4.0]])
    cells = np.array([[0, 0], [0, 1], [1, 0]])
    assert route_cost(cells, cost) == pytest.approx(1.5 + 0.5 * 5 * math.sqrt(2))
    assert route_length(cells) == pytest.approx(1 + math.sqrt(2))
    assert route_cost(cells[:1], cost) == 0.0
    cost[1, 0] = np.inf
    assert route_cost(cells, cost) == np.inf
    with pytest.raises(SkyrouteError, match="8-connected"):
        route_cost(np.array([[0, 0], [1, 1], [1, 1]]), cost)
    with pytest.raises(SkyrouteError, match="leaves"):
        route_cost(np.array([[0, 0], [0, 2]]) // 1 + [0, 0], np.ones((2, 2)))
    with pytest.raises(SkyrouteError, match="non-empty"):
        route_cost(np.zeros((0, 2), int), cost)


def test_surprise_follows_the_paper():
    true = np.array([[1.0, 10.0, 1.0, 1.0]])
    pred = np.ones((1, 4))
    cells = np.array([[0, 0], [0, 1], [0, 2], [0, 3]])
    assert surprise(cells, true, pred) == pytest.approx((0 + 9 + 0 + 0) / 3)
    assert surprise(cells, pred, pred) == 0.0
    assert surprise(cells, pred, true) == pytest.approx(-3.0)
    assert surprise(cells[:1], true, pred) == 0.0
    with pytest.raises(SkyrouteError, match="shape"):
        surprise(cells, true, np.ones((2, 4)))


def test_regret():
    true = np.ones((5, 5))
    true[1:4, 2] = 10.0
    best = plan_path(true, (2, 0), (2, 4))
    assert regret(best.cells, true) == pytest.approx(1.0)
    straight = np.array([[2, c] for c in range(5)])
    r = regret(straight, true)
    assert r == pytest.approx(route_cost(straight, true) / best.cost) and r > 1
    assert regret(np.array([[0, 0]]), true) == 1.0


def test_offroad_fraction():
    labels = np.full((3, 4), ROAD, np.uint8)
    labels[0, 1] = BUILDING
    cells = np.array([[0, 0], [0, 1], [0, 2], [0, 3]])
    assert offroad_fraction(cells, labels) == pytest.approx(0.25)
    assert offroad_fraction(cells, navigable()[labels]) == pytest.approx(0.25)
    assert offroad_fraction(cells[2:], labels) == 0.0
    with pytest.raises(SkyrouteError, match='integer labels or a bool mask, got dtype float64'):
        offroad_fraction(cells, labels.astype(float))


def test_cvar_of_probabilities_is_lethal_only_where_a_lethal_class_is_most_likely():
    water = id_of("water")
    p = np.full((2, NUM_CLASSES, 1, 3), 1e-6, np.float32)
    p[:, ROAD, 0, 0] = 1.0  # a faint chance of water on a road does not wall it off
    p[:, water, 0, 1] = 1.0  # water is water
    p[:, ROAD, 0, 2], p[:, water, 0, 2] = 0.4, 0.6  # mostly water: lethal
    p /= p.sum(axis=1, keepdims=True)
    got = cvar_cost(p, 0.1)
    assert got[0, 0] == pytest.approx(1.0, abs=1e-3)
    assert np.isinf(got[0, 1]) and np.isinf(got[0, 2])
    # sampled labels keep the empirical rule: water anywhere in the tail is lethal
    s = np.zeros((10, 1, 1), np.int64)
    s[0] = water
    assert np.isinf(cvar_cost(s, 0.1))
