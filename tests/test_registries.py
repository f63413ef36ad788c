"""Registries: an inpainter or a risk measure is one function and one registration, and
the whole pipeline then knows it (perceive, plan_route, the CLI's checks)."""

from __future__ import annotations

import numpy as np
import pytest

import skyroute.pipeline as pipeline
from fakes import FakeSegmenter, loop_city, unsure_on_short_way
from skyroute.errors import SkyrouteError
from skyroute.occlusion import api
from skyroute.pipeline import Models, perceive, plan_route


@pytest.fixture
def registries(monkeypatch):
    """Registrations made in a test are undone after it."""
    monkeypatch.setattr(api, "_METHODS", dict(api._METHODS))
    monkeypatch.setattr(api, "INPAINTERS", api.INPAINTERS)
    monkeypatch.setattr(pipeline, "_RISKS", dict(pipeline._RISKS))
    monkeypatch.setattr(pipeline, "RISKS", pipeline.RISKS)


def test_builtin_inpainters_keep_their_order():
    assert api.INPAINTERS == ("mean", "patch", "navier-stokes", "telea", "pconv")
    assert api.classical_inpainters() == ("mean", "patch", "navier-stokes", "telea")
    assert pipeline.RISKS == ("mean-var", "expected", "cvar")


def test_a_registered_inpainter_fills_and_the_pipeline_uses_it(registries):
    seen = {}

    @api.register_inpainter("magenta")
    def magenta(image, mask, *, seed, labels, inpainter):
        seen["seed"] = seed
        out = image.copy()
        out[mask] = (255, 0, 255)
        return out

    assert api.INPAINTERS[-1] == "magenta" and "magenta" in api.classical_inpainters()
    lab, img = loop_city()
    hole = np.zeros(lab.shape, bool)
    hole[20:30, 20:30] = True
    filled = api.inpaint(img, hole, "magenta", seed=5)
    assert (filled[hole] == (255, 0, 255)).all() and np.array_equal(filled[~hole], img[~hole])
    assert seen["seed"] == 5
    p = perceive(img, perception="inpaint", inpainter="magenta", masker=hole, samples=2,
                 models=Models(segmenter=FakeSegmenter()))
    assert p.inpainter == "magenta" and (p.inpainted[hole] == (255, 0, 255)).all()


def test_an_unregistered_inpainter_is_one_clear_error():
    lab, img = loop_city()
    with pytest.raises(SkyrouteError, match="unknown inpainting method 'magenta'"):
        api.inpaint(img, np.zeros(lab.shape, bool), "magenta")


def test_a_registered_risk_measure_plans(registries):
    @pipeline.register_risk("uncertainty-only")
    def only_u(pred, lam, class_costs, alpha):
        return 1.0 + lam * np.asarray(pred.uncertainty, np.float64)

    assert pipeline.RISKS[-1] == "uncertainty-only"
    lab, img = loop_city()
    seg = FakeSegmenter(unsure_on_short_way())
    r = plan_route(img, (12, 30), (52, 52), risk="uncertainty-only", lam=1e4, samples=8,
                   perception="raw", models=Models(segmenter=seg))
    # every cell costs 1 except the unsure stretch of the short way: the route avoids it
    assert r.risk == "uncertainty-only"
    assert not unsure_on_short_way()[r.path.cells[:, 0], r.path.cells[:, 1]].any()
    np.testing.assert_array_equal(r.cost, only_u(r.prediction, 1e4, None, None))


def test_an_unknown_risk_measure_is_refused_before_any_network_runs():
    seg = FakeSegmenter()
    lab, img = loop_city()
    with pytest.raises(SkyrouteError, match="unknown risk measure 'worst'; known: mean-var"):
        plan_route(img, (12, 30), (52, 52), risk="worst", models=Models(segmenter=seg))
    assert seg.calls == []
