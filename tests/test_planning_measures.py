"""Risk measures as objects (`planning.RiskMeasure`), the one class-cost check and the one
cell check that the planner, the pipeline and the viewer share."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from skyroute import planning
from skyroute.classes import NUM_CLASSES, default_costs, id_of
from skyroute.errors import SkyrouteError


def _prediction(seed: int = 0, h: int = 6, w: int = 5) -> SimpleNamespace:
    rng = np.random.default_rng(seed)
    p = rng.random((NUM_CLASSES, h, w)).astype(np.float32)
    p /= p.sum(axis=0)
    return SimpleNamespace(mean_probs=p, labels=p.argmax(axis=0).astype(np.uint8),
                           uncertainty=(rng.random((h, w)) * 1e-3).astype(np.float32))


@pytest.mark.parametrize("lam", [0.0, 1000.0])
def test_each_measure_is_its_cost_function(lam):
    pred, costs = _prediction(), default_costs()
    np.testing.assert_array_equal(
        planning.MeanVar().cost_map(pred, lam, costs),
        planning.cost_map(pred.labels, pred.uncertainty, lam=lam, class_costs=costs))
    np.testing.assert_array_equal(
        planning.Expected().cost_map(pred, lam, costs),
        planning.expected_cost(pred.mean_probs, pred.uncertainty, lam=lam, class_costs=costs))
    # CVaR ignores λ; its weights come from the mean probabilities
    np.testing.assert_array_equal(
        planning.CVaR(alpha=0.3).cost_map(pred, lam, costs),
        planning.cvar_cost(pred.mean_probs[None], alpha=0.3, class_costs=costs))


def test_measures_are_found_by_name_and_keep_their_order():
    assert planning.RISKS == ("mean-var", "expected", "cvar")
    assert [planning.risk_measure(r).name for r in planning.RISKS] == list(planning.RISKS)
    assert isinstance(planning.risk_measure("cvar", 0.5), planning.CVaR)
    with pytest.raises(SkyrouteError, match="unknown risk measure 'worst'; known: mean-var"):
        planning.risk_measure("worst")


def test_cvar_s_tail_fraction_changes_its_map():
    pred = _prediction(1)
    wide = planning.CVaR(alpha=1.0).cost_map(pred, 0.0, default_costs())
    narrow = planning.CVaR(alpha=0.05).cost_map(pred, 0.0, default_costs())
    assert (narrow >= wide - 1e-9).all() and (narrow > wide + 1e-6).any()


@pytest.mark.parametrize("costs, match", [
    ([1.0, 2e6], r"the cost of 'class 1' must be >= 0 and <= 1e\+06"),
    ([1.0, -1.0], "the cost of 'class 1' must be >= 0"),
    ([1.0, math.nan], "got nan"),
    ([True, False], r"class_costs must be a \(K,\) array of costs"),
    ("cheap", r"class_costs must be a \(K,\) array of costs"),
    ([], r"class_costs must be a \(K,\) array of costs"),
])
def test_one_class_cost_check_refuses_bad_costs(costs, match):
    with pytest.raises(SkyrouteError, match=match):
        planning.check_class_costs(costs)


def test_the_class_cost_check_names_classes_and_counts_them():
    costs = default_costs().copy()
    costs[id_of("road")] = 2e6
    with pytest.raises(SkyrouteError, match="the cost of 'road' must be"):
        planning.check_class_costs(costs, NUM_CLASSES)
    with pytest.raises(SkyrouteError, match=f"class_costs must be {NUM_CLASSES} costs"):
        planning.check_class_costs([1.0, 2.0], NUM_CLASSES)
    assert planning.check_class_costs([1, math.inf]).tolist() == [1.0, math.inf]
    np.testing.assert_array_equal(planning.check_class_costs(None), default_costs())


@pytest.mark.parametrize("cell, match", [
    ((True, 2), "must be a \\(row, col\\) pair of integers"),
    ((1.5, 2), "must be a \\(row, col\\) pair of integers"),
    ((math.inf, 2), "must be a \\(row, col\\) pair of integers"),
    ((1, 2, 3), "must be a \\(row, col\\) pair of integers"),
    ((4, 0), "start \\(4, 0\\) is outside the cost map: rows 0..3, columns 0..4"),
])
def test_one_cell_check_for_the_planner_and_the_pipeline(cell, match):
    with pytest.raises(SkyrouteError, match=match):  # the planner's
        planning.plan_path(np.ones((4, 5)), cell, (0, 0))
    with pytest.raises(SkyrouteError, match=match.replace("cost map", "image")):
        planning.check_cell(cell, (4, 5), "start")  # the pipeline's, the CLI's, the viewer's


def test_the_cell_check_takes_what_callers_give():
    assert planning.check_cell((np.int64(3), 4), (8, 8), "goal") == (3, 4)
    assert planning.check_cell(np.array([3, 4]), (8, 8), "goal") == (3, 4)
    assert planning.check_cell([3.0, 4.0], (8, 8), "goal") == (3, 4)
    assert planning.check_cells([[0, 1], [2, 3]], (4, 4), "goals").tolist() == [[0, 1], [2, 3]]
