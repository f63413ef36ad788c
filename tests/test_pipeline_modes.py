"""Perception modes (amodal, inpaint, raw), their resolution from options, and the
expected-cost risk measure, on the fake segmenter of fakes.py."""

import numpy as np
import pytest

from fakes import FakeSegmenter, loop_city, unsure_on_short_way
from skyroute import planning
from skyroute.classes import colorize, default_costs, id_of
from skyroute.errors import SkyrouteError
from skyroute.pipeline import (
    MASK_SAMPLES,
    PERCEPTIONS,
    Models,
    perceive,
    plan_route,
    plan_routes,
    resolve_perception,
    risk_cost,
)

START, GOAL = (12, 30), (52, 52)


def _amodal_models():
    """A visible segmenter that sees a tree over the short way, and an 'amodal' one that
    reads the true road under it (both read colours back, so they differ only there)."""
    lab, img = loop_city()
    seen = lab.copy()
    seen[10:15, 38:45] = id_of("tree")
    return Models(segmenter=FakeSegmenter(), amodal=FakeSegmenter()), colorize(seen), lab


@pytest.mark.parametrize("perception, inpainter, want", [
    (None, None, ("auto", "none")),
    (None, "none", ("raw", "none")),
    (None, "telea", ("inpaint", "telea")),
    ("inpaint", None, ("inpaint", "pconv")),
    ("raw", None, ("raw", "none")),
    ("amodal", "none", ("amodal", "none")),
])
def test_resolve_perception(perception, inpainter, want):
    assert resolve_perception(perception, inpainter) == want


@pytest.mark.parametrize("perception, inpainter, match", [
    ("xray", None, "unknown perception"),
    ("amodal", "telea", "only used with perception 'inpaint'"),
    ("inpaint", "none", "needs an inpainter"),
    (None, "magic", "unknown inpainter"),
])
def test_resolve_perception_refuses(perception, inpainter, match):
    with pytest.raises(SkyrouteError, match=match):
        resolve_perception(perception, inpainter)


def test_modes_are_registered():
    assert set(PERCEPTIONS) >= {"amodal", "inpaint", "raw"}


def test_amodal_plans_on_the_ground_and_marks_the_hidden_part():
    models, photo, truth = _amodal_models()
    # the amodal stand-in is given the true ground picture, the visible one the photo:
    # wrap the amodal one so that it answers with the truth whatever it is shown
    truth_pic = colorize(truth)

    class GroundSeer(FakeSegmenter):
        def predict(self, image, **kw):
            return super().predict(truth_pic, **kw)

    models.amodal = GroundSeer()
    p = perceive(photo, perception="amodal", samples=4, models=models)
    assert p.perception == "amodal" and p.inpainter == "none"
    assert models.amodal.calls == [4] and models.segmenter.calls == [min(4, MASK_SAMPLES)]
    assert np.array_equal(p.prediction.labels, truth)
    assert np.array_equal(p.visible.labels[10:15, 38:45],
                          np.full((5, 7), id_of("tree"), np.uint8))
    # hidden-ground estimate: exactly where what is seen differs from the ground
    assert np.array_equal(p.mask, p.visible.labels != truth)
    assert p.mask[10:15, 38:45].all() and p.mask.sum() == 35
    assert np.array_equal(p.inpainted, photo)
    # the route takes the short way under the tree, which the raw photo would avoid
    amodal = plan_route(photo, START, GOAL, lam=0.0, perception="amodal", samples=4,
                        models=models)
    raw = plan_route(photo, START, GOAL, lam=0.0, perception="raw", samples=4, models=models)
    assert amodal.path.length < raw.path.length
    assert amodal.perception.models["amodal"]["name"] == "fake-segmenter"


class ScoredSegmenter(FakeSegmenter):
    """The visible stand-in with an out-of-domain score of the photo (`score` against a
    threshold of 0.5)."""

    def __init__(self, score: float):
        super().__init__()
        self.score = score

    def predict(self, image, **kw):
        from dataclasses import replace

        from skyroute.perception.ood import OODScore

        return replace(super().predict(image, **kw),
                       ood=OODScore(score=self.score, threshold=0.5, windows=16))


@pytest.mark.parametrize("score, want", [(0.2, "amodal"), (0.58, "amodal"), (1.6, "raw"),
                                         (None, "amodal")])
def test_auto_runs_amodal_on_a_photo_like_the_synthetic_city_else_raw(score, want):
    """The default: the segmenter's out-of-domain score of the photo decides (no score: a
    segmenter without statistics, amodal). What ran is `perception`; routes say why."""
    models, photo, truth = _amodal_models()
    if score is not None:
        models.segmenter = ScoredSegmenter(score)
    truth_pic = colorize(truth)

    class GroundSeer(FakeSegmenter):
        def predict(self, image, **kw):
            return super().predict(truth_pic, **kw)

    models.amodal = GroundSeer()
    p = perceive(photo, samples=4, models=models)  # the default perception
    assert p.perception == want and p.chosen_by.startswith(f"auto: {want}, because")
    same = perceive(photo, perception=want, samples=4, models=models)
    assert np.array_equal(p.prediction.mean_probs, same.prediction.mean_probs)
    assert np.array_equal(p.mask, same.mask)
    assert models.amodal.calls == [4] * (2 if want == "amodal" else 0)
    route = plan_route(photo, START, GOAL, lam=0.0, samples=4, models=models)
    many = plan_routes(p, [(START, GOAL), (GOAL, START)], lams=(0.0, 10.0))
    from skyroute.viz.route import panels_title

    assert panels_title(route).startswith(f"perception {want} (auto's choice), ")
    assert all(r.notes[:len(p.notes)] == p.notes for r in [route, *many])
    if want == "raw":
        assert "1.600 > 1.2 x 0.500" in p.chosen_by and p.ood.in_domain is False
        assert any("perception auto ran raw" in n for n in route.notes)
        assert route.perception.perception == "raw"
    else:
        assert not any("perception auto" in n for n in route.notes)
        assert same.chosen_by is None  # a mode asked for by name decides nothing


def test_raw_mode_is_inpainter_none():
    lab, img = loop_city()
    m = Models(segmenter=FakeSegmenter())
    a = perceive(img, perception="raw", samples=3, models=m)
    b = perceive(img, inpainter="none", samples=3, models=Models(segmenter=FakeSegmenter()))
    assert a.perception == b.perception == "raw"
    assert np.array_equal(a.prediction.mean_probs, b.prediction.mean_probs)
    assert not a.mask.any()


def test_expected_risk_weighs_every_class():
    lab, img = loop_city()
    m = Models(segmenter=FakeSegmenter(unsure_on_short_way()))
    p = perceive(img, perception="raw", samples=10, seed=2, models=m)
    lam = 50.0
    cost = risk_cost(p, lam, "expected")
    probs = p.prediction.mean_probs.astype(np.float64)
    costs = default_costs()
    lethal = ~np.isfinite(costs)
    assert not probs[lethal].any()  # the fake never says water: the plain sum applies
    want = np.tensordot(np.where(lethal, 0.0, costs), probs, axes=1) \
        + lam * p.prediction.uncertainty
    assert np.allclose(cost, want)
    # where the samples disagree, the expected cost lies strictly between 1 and 10
    u = unsure_on_short_way()
    mixed = (probs.max(0) < 1) & u
    assert mixed.any()
    base = risk_cost(p, 0.0, "expected")
    assert ((base[mixed] > 1) & (base[mixed] < 10)).all()
    r = plan_route(img, START, GOAL, lam=lam, risk="expected", perception="raw", samples=10,
                   seed=2, models=Models(segmenter=FakeSegmenter(u)))
    assert r.risk == "expected"
    assert r.path.cost == pytest.approx(planning.route_cost(r.path.cells, r.cost))


def test_expected_cost_keeps_lethal_classes_lethal_only_where_most_likely():
    k = len(default_costs())
    costs = default_costs().copy()
    costs[id_of("building")] = np.inf
    p = np.zeros((k, 1, 3), np.float32)
    p[id_of("road"), 0] = [0.9, 0.4, 1.0]
    p[id_of("building"), 0] = [0.1, 0.6, 0.0]
    c = planning.expected_cost(p, class_costs=costs)
    # a faint chance of a lethal class is dropped; a likely one forbids the cell
    assert c[0, 0] == pytest.approx(1.0) and np.isinf(c[0, 1]) and c[0, 2] == 1.0
    with pytest.raises(SkyrouteError, match="classes"):
        planning.expected_cost(p[:3], class_costs=costs)
    with pytest.raises(SkyrouteError, match="lam"):
        planning.expected_cost(p, lam=-1)


def test_the_pipeline_is_the_packages_public_face():
    import skyroute
    import skyroute.pipeline as pipeline

    assert skyroute.plan_route is pipeline.plan_route
    assert skyroute.perceive is pipeline.perceive
    assert set(skyroute.__all__) >= {"plan_route", "plan_routes", "perceive", "route_on"}


def test_a_segmenter_without_the_new_arguments_runs_on_orthographic_and_tiled_photos():
    """The nadir goes only to a model that reads one (`reads_nadir`), the offset only to a
    tile: a user's stand-in with the oldest `predict` signature still works."""
    from skyroute.pipeline import Models

    class Oldest(FakeSegmenter):
        reads_nadir = False

        def predict(self, image, samples=20, seed=None, keep_samples=False):
            return super().predict(image, samples, seed, keep_samples)

    photo = colorize(loop_city()[0])
    for nadir in ("centre", None, (3.0, 4.0)):
        for mode in ("raw", "amodal"):
            seg = Oldest()
            p = perceive(photo, perception=mode, samples=2, nadir=nadir,
                         models=Models(segmenter=seg, amodal=seg))
            assert p.prediction.labels.shape == photo.shape[:2]
    # one that reads the nadir gets it, as given, in every pass
    seen = FakeSegmenter()
    perceive(photo, perception="amodal", samples=2, nadir=None,
             models=Models(segmenter=seen, amodal=seen))
    assert seen.nadirs == [None, None]


def test_a_network_loaded_on_demand_gets_the_callers_threads(monkeypatch):
    """Auto loads the amodal network only when it runs it, with the threads the caller
    gave `load_models` for the others."""
    import skyroute.pipeline.models as models_module

    asked = []

    def fake_load(name, threads=None, **kw):
        asked.append((name, threads))
        return FakeSegmenter()

    monkeypatch.setattr(models_module, "load_segmenter", fake_load)
    models = Models(segmenter=FakeSegmenter(), threads=1)
    photo = np.zeros((32, 32, 3), np.uint8)
    p = perceive(photo, perception="auto", samples=2, seed=0, models=models)
    assert p.perception == "amodal" and asked == [("amodal", 1)]
