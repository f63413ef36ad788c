"""Registries: an inpainter is one function and one registration, a risk measure one class
and one registration, a perception mode one function and one registration, and the whole
pipeline then knows it (perceive, plan_route, the CLI's checks)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import skyroute.pipeline as pipeline
from fakes import FakeSegmenter, loop_city, unsure_on_short_way
from skyroute import planning
from skyroute.classes import id_of
from skyroute.errors import SkyrouteError
from skyroute.occlusion import api
from skyroute.pipeline import Models, ModeResult, perceive, plan_route
from skyroute.pipeline.modes import registry as modes
from skyroute.planning import measures


@pytest.fixture
def registries(monkeypatch):
    """Registrations made in a test are undone after it."""
    monkeypatch.setattr(api, "_METHODS", dict(api._METHODS))
    monkeypatch.setattr(api, "INPAINTERS", api.INPAINTERS)
    monkeypatch.setattr(measures, "_RISKS", dict(measures._RISKS))
    monkeypatch.setattr(measures, "RISKS", measures.RISKS)
    monkeypatch.setattr(modes, "_MODES", dict(modes._MODES))
    monkeypatch.setattr(modes, "PERCEPTIONS", modes.PERCEPTIONS)


def test_builtin_inpainters_keep_their_order():
    assert api.INPAINTERS == ("mean", "patch", "navier-stokes", "telea", "pconv")
    assert api.classical_inpainters() == ("mean", "patch", "navier-stokes", "telea")
    assert planning.RISKS == ("mean-var", "expected", "cvar")
    assert pipeline.PERCEPTIONS == ("amodal", "auto", "inpaint", "raw")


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
    @planning.register_risk
    class OnlyU:
        name = "uncertainty-only"

        def cost_map(self, pred, lam, class_costs):
            return 1.0 + lam * np.asarray(pred.uncertainty, np.float64)

    assert planning.RISKS[-1] == "uncertainty-only"
    lab, img = loop_city()
    seg = FakeSegmenter(unsure_on_short_way())
    r = plan_route(img, (12, 30), (52, 52), risk="uncertainty-only", lam=1e4, samples=8,
                   perception="raw", models=Models(segmenter=seg))
    # every cell costs 1 except the unsure stretch of the short way: the route avoids it
    assert r.risk == "uncertainty-only"
    assert not unsure_on_short_way()[r.path.cells[:, 0], r.path.cells[:, 1]].any()
    np.testing.assert_array_equal(r.cost, OnlyU().cost_map(r.prediction, 1e4, None))


def test_an_unknown_risk_measure_is_refused_before_any_network_runs():
    seg = FakeSegmenter()
    lab, img = loop_city()
    with pytest.raises(SkyrouteError, match="unknown risk measure 'worst'; known: mean-var"):
        plan_route(img, (12, 30), (52, 52), risk="worst", models=Models(segmenter=seg))
    assert seg.calls == []


def test_a_risk_measure_with_a_tail_fraction_gets_alpha(registries):
    """`risk_measure` hands `alpha` to a measure that takes one, and not to one without."""
    assert planning.risk_measure("cvar", 0.25) == planning.CVaR(alpha=0.25)
    assert planning.risk_measure("cvar") == planning.CVaR(alpha=planning.CVAR_ALPHA)
    assert planning.risk_measure("expected", 0.25) == planning.Expected()


def test_a_registered_perception_mode_runs_and_routes(registries):
    """A mode is one function of the stage returning a named result, and one registration:
    perceive, plan_route and the CLI's checks then know it."""
    @pipeline.register_perception("everything-road", ("segmenter",))
    def everything_road(st):
        pred = st.models.segmenter.predict(st.image, samples=st.samples, seed=st.seed)
        road = np.full_like(pred.labels, id_of("road"))
        return ModeResult(prediction=replace(pred, labels=road),
                          mask=np.zeros(st.image.shape[:2], bool), inpainted=st.image,
                          notes=("everything is road",))

    assert pipeline.PERCEPTIONS[-1] == "everything-road"
    assert pipeline.perception_needs("everything-road") == {"segmenter"}
    lab, img = loop_city()
    seg = FakeSegmenter()
    seen = perceive(img, perception="everything-road", samples=2, models=Models(segmenter=seg))
    assert seen.perception == "everything-road" and seen.notes == ("everything is road",)
    assert (seen.prediction.labels == id_of("road")).all() and seen.ood is not None
    r = plan_route(img, (12, 30), (52, 52), perception="everything-road", samples=2,
                   risk="mean-var", lam=0, models=Models(segmenter=seg))
    assert "everything is road" in r.notes
    assert r.path.cost == pytest.approx(planning.plan_path(np.ones(lab.shape), (12, 30),
                                                           (52, 52)).cost)


def test_a_registered_mode_names_its_mask_and_its_line_in_the_viewer(registries):
    """What a mode's mask is (and how much of the photo it may cover) and its line in the
    viewer's list come with its one registration, not from code that knows the names."""
    from skyroute.web.viewer import describe

    @pipeline.register_perception("all-hidden", ("segmenter",), mask_name="guess",
                                  max_mask=0.5, describe=lambda p: "everything hidden")
    def all_hidden(st):
        pred = st.models.segmenter.predict(st.image, samples=st.samples, seed=st.seed)
        return ModeResult(prediction=pred, mask=np.ones(st.image.shape[:2], bool),
                          inpainted=st.image)

    _, img = loop_city()
    seen = perceive(img, perception="all-hidden", samples=2,
                    models=Models(segmenter=FakeSegmenter()))
    warning = seen.ood.warning()
    assert warning is not None and "guess" in warning  # all of it is over the 0.5 bound
    assert describe(seen).startswith("everything hidden; 2 MC samples")
    plain = pipeline.domain_check(None, "raw", seen.prediction.labels, seen.mask)
    assert plain.warning() is None or "guess" not in plain.warning()  # raw names no mask
