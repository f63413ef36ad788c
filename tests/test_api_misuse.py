"""Misuse of the Python API is a `SkyrouteError` with the CLI's one-line message, before any
network runs, and what the CLI refuses the API refuses too (issue 32, case 7). The network
is the contract-keeping fake of fakes.py."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import skyroute.pipeline as pipeline
from fakes import FakeSegmenter, loop_city
from skyroute import planning
from skyroute.classes import NUM_CLASSES, default_costs
from skyroute.errors import SkyrouteError

START, GOAL = (12, 30), (52, 52)


class NeverRuns(FakeSegmenter):
    def predict(self, *a, **k):
        raise AssertionError("a network ran before the arguments were checked")


@pytest.fixture(scope="module")
def image():
    return loop_city()[1]


@pytest.fixture(scope="module")
def seen(image):
    return pipeline.perceive(image, perception="raw", samples=2,
                             models=pipeline.Models(segmenter=FakeSegmenter()))


def huge_costs():
    c = default_costs()
    c[0] = 1e300
    return c


PLAN_MISUSE = [
    (dict(start=(math.inf, 0)), "start must be a (row, col) pair of integers"),
    (dict(start=(1.5, 0)), "start must be a (row, col) pair of integers"),
    (dict(goal=(True, 3)), "goal must be a (row, col) pair of integers"),
    (dict(seed=math.nan), "seed must be a whole number, got nan"),
    (dict(seed=-1), "seed must be >= 0, got -1"),
    (dict(seed=2**200), "seed must be <= 18446744073709551615"),
    (dict(resolution="x"), "resolution must be a finite number, got 'x'"),
    (dict(resolution=1e-300), "resolution must be >= 0.0001, got 1e-300"),
    (dict(resolution=math.inf), "resolution must be a finite number, got inf"),
    (dict(class_costs=huge_costs()), "the cost of 'road' must be >= 0 and <= 1e+06"),
    (dict(class_costs=[1.0] * 3), f"class_costs must be {NUM_CLASSES} costs"),
    (dict(class_costs="cheap"), f"class_costs must be {NUM_CLASSES} costs"),
    (dict(models="x"), "models must be a skyroute.pipeline.Models"),
    (dict(progress=5), "progress must be a function"),
    (dict(samples=0), "samples must be"),
    (dict(samples=10**6), "samples must be <= 1000"),
    (dict(samples=2.5), "samples must be"),
    (dict(alpha=0), "alpha must be > 0, got 0"),
    (dict(alpha=2.0), "alpha must be <= 1"),
    (dict(kernel=-3), "kernel must be >= 1, got -3"),
    (dict(camera="cam.json"), "camera must be a skyroute.camera.Camera"),
    (dict(risk=["cvar"]), "unknown risk measure"),
    (dict(perception=3), "perception must be a name"),
    (dict(masker=5), "masker must be one of"),
    (dict(nadir="north"), "nadir must be 'centre'"),
    (dict(lam=math.nan), "lambda must be a finite number"),
]


@pytest.mark.parametrize("kwargs, match", PLAN_MISUSE,
                         ids=[next(iter(k)) + f"-{i}" for i, (k, _) in enumerate(PLAN_MISUSE)])
def test_plan_route_misuse_is_one_skyroute_error(image, kwargs, match):
    kw = {"start": START, "goal": GOAL, "samples": 2, "perception": "raw",
          "models": pipeline.Models(segmenter=NeverRuns()), **kwargs}
    start, goal = kw.pop("start"), kw.pop("goal")
    with pytest.raises(SkyrouteError) as e:
        pipeline.plan_route(image, start, goal, **kw)
    assert match in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("kwargs, match", [
    (dict(seed=-1), "seed must be >= 0"),
    (dict(resolution="x"), "resolution must be a finite number"),
    (dict(offset=(-1, 0)), "offset must be >= 0"),
    (dict(progress="loud"), "progress must be a function"),
])
def test_perceive_misuse_is_one_skyroute_error(image, kwargs, match):
    with pytest.raises(SkyrouteError, match=match):
        pipeline.perceive(image, perception="raw", samples=2,
                          models=pipeline.Models(segmenter=NeverRuns()), **kwargs)


@pytest.mark.parametrize("kwargs, match", [
    (dict(cost=np.ones((3, 3))), "cost must be a float array of the photo's shape (64, 64)"),
    (dict(cost=np.full((64, 64), np.nan)), "NaN or negative"),
    (dict(cost=np.ones((64, 64), np.int64)), "cost must be a float array"),
    (dict(alpha=-1), "alpha must be > 0"),
    (dict(class_costs=[np.nan] * NUM_CLASSES), "got nan"),
    (dict(start=(math.inf, 0)), "start must be a (row, col) pair of integers"),
    (dict(planner=3), "planner must be a function"),
])
def test_route_on_misuse_is_one_skyroute_error(seen, kwargs, match):
    kw = {"start": START, "goal": GOAL, **kwargs}
    with pytest.raises(SkyrouteError) as e:
        pipeline.route_on(seen, kw.pop("start"), kw.pop("goal"), **kw)
    assert match in str(e.value)


def test_route_on_needs_a_perception():
    with pytest.raises(SkyrouteError, match="route_on needs a PerceptionResult"):
        pipeline.route_on(np.zeros((8, 8, 3), np.uint8), (0, 0), (1, 1))


@pytest.mark.parametrize("risk", planning.RISKS)
def test_a_nan_perception_is_not_called_lethal(seen, risk):
    pred = seen.prediction
    bad = replace(seen, prediction=replace(
        pred, mean_probs=np.full_like(pred.mean_probs, np.nan),
        uncertainty=np.full_like(pred.uncertainty, np.nan)))
    with pytest.raises(SkyrouteError) as e:
        pipeline.route_on(bad, START, GOAL, risk=risk, lam=1.0)
    msg = str(e.value)
    assert "lethal" not in msg and any(w in msg for w in ("NaN", "finite", "probabilities"))


def test_risk_cost_checks_its_costs(seen):
    with pytest.raises(SkyrouteError, match="must be >= 0 and <= 1e"):
        pipeline.risk_cost(seen, 0.0, class_costs=huge_costs())
    assert np.isfinite(pipeline.risk_cost(seen, 0.0, class_costs=default_costs())).any()
