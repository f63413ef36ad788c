import numpy as np
import pytest

from fakes import FakeSegmenter, loop_city, unsure_on_short_way
from skyroute import planning
from skyroute.classes import default_costs, id_of, navigable
from skyroute.errors import SkyrouteError
from skyroute.pipeline import (
    MASK_SAMPLES,
    Models,
    perceive,
    plan_route,
    plan_routes,
    route_on,
)

START, GOAL = (12, 30), (52, 52)


def _models(unsure=True):
    return Models(segmenter=FakeSegmenter(unsure_on_short_way() if unsure else None))


def _on_road(cells, lab):
    return navigable()[lab[cells[:, 0], cells[:, 1]]].all()


def test_baseline_plans_on_the_raw_image():
    lab, img = loop_city()
    m = _models()
    r = plan_route(img, START, GOAL, lam=0.0, inpainter="none", samples=6, risk="mean-var",
                   models=m)
    assert m.segmenter.calls == [6]  # no mask pass without inpainting
    assert not r.mask.any() and np.array_equal(r.inpainted, img)
    cells = r.path.cells
    assert tuple(cells[0]) == START and tuple(cells[-1]) == GOAL and _on_road(cells, lab)
    # Eq. 1 at λ = 0, by hand: 1 on navigable labels, 10 on the rest
    expect = np.where(navigable()[r.prediction.labels], 1.0, 10.0)
    assert np.array_equal(r.cost, expect)
    assert r.path.cost == pytest.approx(planning.route_cost(cells, expect))
    assert {"load_models", "segment", "cost", "plan"} <= set(r.timings)
    assert r.perception.models["segmenter"]["name"] == "fake-segmenter"


def test_lambda_turns_the_route_away_from_uncertainty():
    _, img = loop_city()
    unsure = unsure_on_short_way()
    bold = plan_route(img, START, GOAL, lam=0.0, inpainter="none", samples=10, models=_models())
    safe = plan_route(img, START, GOAL, lam=1000.0, inpainter="none", samples=10,
                      models=_models())
    on_unsure = [unsure[c[:, 0], c[:, 1]].any() for c in (bold.path.cells, safe.path.cells)]
    assert on_unsure == [True, False]
    assert safe.path.length > bold.path.length
    # the cautious route is the cheapest one under its own cost map
    assert safe.path.cost <= planning.route_cost(bold.path.cells, safe.cost) + 1e-9


def test_auto_mask_and_inpainting():
    lab, img = loop_city()
    m = _models(unsure=False)
    r = plan_route(img, START, GOAL, lam=10.0, inpainter="telea", samples=5, seed=3, models=m)
    assert m.segmenter.calls == [min(5, MASK_SAMPLES), 5]
    building = lab == id_of("building")
    # the paper's mask: buildings near lane markings (default kernel 151 reaches all here)
    assert np.array_equal(r.mask, building)
    assert (r.inpainted[~r.mask] == img[~r.mask]).all()
    assert (r.inpainted[r.mask] != img[r.mask]).any(axis=-1).mean() > 0.5
    assert {"segment_for_mask", "mask", "inpaint", "segment"} <= set(r.timings)
    # a kernel too small to reach the building gives an empty mask and no inpainting
    m2 = _models(unsure=False)
    r2 = perceive(img, inpainter="telea", samples=5, kernel=3, models=m2)
    assert not r2.mask.any() and np.array_equal(r2.inpainted, img)
    assert "inpaint" not in r2.timings


def test_auto_mask_options():
    lab, img = loop_city()
    lab2 = lab.copy()
    lab2[11:14, 40:44] = 6  # a vehicle on the road, near the lane marking
    from skyroute.classes import colorize

    img2 = colorize(lab2)
    plain = perceive(img2, inpainter="telea", samples=2, models=_models(False))
    cars = perceive(img2, masker="auto-vehicles", inpainter="telea", samples=2,
                    models=_models(False))
    vehicle = lab2 == 6
    assert not plain.mask[vehicle].any() and cars.mask[vehicle].all()
    assert cars.masker == "auto-vehicles"


def test_manual_mask():
    lab, img = loop_city()
    mask = np.zeros(lab.shape, bool)
    mask[30:40, 20:24] = True
    p = perceive(img, masker=mask, inpainter="mean", samples=3, models=_models())
    assert np.array_equal(p.mask, mask) and p.masker == "manual"
    with pytest.raises(SkyrouteError, match='mask is 64x10 pixels but the image is 64x64'):
        perceive(img, masker=mask[:10], inpainter="mean", samples=3, models=_models())


def test_cvar_is_the_cvar_of_the_samples_without_keeping_them():
    _, img = loop_city()
    r = plan_route(img, START, GOAL, risk="cvar", alpha=0.2, inpainter="none", samples=10,
                   models=_models())
    assert r.prediction.sample_probs is None  # not needed: the mean gives the same map
    kept = perceive(img, inpainter="none", samples=10, keep_samples=True, models=_models())
    assert np.allclose(r.cost, planning.cvar_cost(kept.prediction.sample_probs, alpha=0.2))
    assert not unsure_on_short_way()[r.path.cells[:, 0], r.path.cells[:, 1]].any()


def test_plan_routes_segments_once_and_searches_once_per_source(monkeypatch):
    _, img = loop_city()
    pairs = [(START, GOAL), (START, (31, 31)), ((52, 12), GOAL)]
    lams = [0.0, 1000.0]
    calls = []
    real = planning.plan_paths

    def spy(cost, sources, goals, **kw):
        calls.append((len(sources), len(goals)))
        return real(cost, sources, goals, **kw)

    monkeypatch.setattr(planning, "plan_paths", spy)
    m = _models()
    res = plan_routes(img, pairs, lams, inpainter="none", samples=6, models=m)
    assert m.segmenter.calls == [6]
    assert sorted(calls) == sorted([(1, 2), (1, 1)] * 2)
    assert len(res) == 6
    for i, lam in enumerate(lams):
        for j, (s, g) in enumerate(pairs):
            one = plan_route(img, s, g, lam=lam, inpainter="none", samples=6, models=_models())
            r = res[i * len(pairs) + j]
            assert r.lam == lam and r.start == s and r.goal == g
            assert r.path.cost == pytest.approx(one.path.cost)
    # a PerceptionResult can be reused directly
    again = plan_routes(res[0].perception, pairs[:1], [0.0])
    assert again[0].path.cost == pytest.approx(res[0].path.cost)


@pytest.mark.parametrize("kw, match", [
    ({"lam": -1.0}, "lambda"),
    ({"lam": float("nan")}, "lambda"),
    ({"samples": 0}, "samples"),
    ({"inpainter": "magic"}, "unknown inpainter"),
    ({"risk": "worst"}, "unknown risk"),
    ({"masker": "hand"}, "unknown masker"),
])
def test_bad_options_fail_before_any_network(kw, match):
    _, img = loop_city()
    m = _models()
    with pytest.raises(SkyrouteError, match=match):
        plan_route(img, START, GOAL, models=m, **kw)
    assert m.segmenter.calls == []


@pytest.mark.parametrize("start, match", [((64, 3), "outside"), ((-1, 3), "outside"),
                                          ((1.5, 3), "integers")])
def test_start_outside(start, match):
    _, img = loop_city()
    m = _models()
    with pytest.raises(SkyrouteError, match=match):
        plan_route(img, start, GOAL, models=m)
    assert m.segmenter.calls == []


def test_lethal_start_and_snap():
    lab, img = loop_city()
    costs = default_costs()
    costs[id_of("building")] = np.inf
    on_building = (19, 24)
    with pytest.raises(SkyrouteError, match="lethal"):
        plan_route(img, on_building, GOAL, class_costs=costs, inpainter="none", samples=2,
                   models=_models(False))
    # with default costs a building is dear but allowed: planned from there, with a note
    r0 = plan_route(img, on_building, GOAL, inpainter="none", samples=2, models=_models(False))
    assert r0.start == on_building and "not navigable" in r0.notes[0]
    r = plan_route(img, on_building, GOAL, class_costs=costs, inpainter="none", samples=2,
                   snap=True, models=_models(False))
    assert r.requested_start == on_building and r.start != on_building
    assert navigable()[lab[r.start]] and len(r.notes) == 1 and "start moved" in r.notes[0]
    # nearest road cell: the top road's bottom row (14) is 5 rows up from row 19
    assert r.start == (14, 24)
    # snapping an already fine point changes nothing
    r2 = plan_route(img, START, GOAL, inpainter="none", samples=2, snap=True,
                    models=_models(False))
    assert r2.start == START and r2.notes == ()


def test_unreachable_goal():
    _, img = loop_city()
    costs = default_costs()
    costs[id_of("vegetation")] = np.inf
    with pytest.raises(planning.NoPathError, match="no route"):
        plan_route(img, START, (31, 31), class_costs=costs, inpainter="none", samples=2,
                   models=_models(False))


def test_route_on_reuses_perception():
    _, img = loop_city()
    m = _models()
    p = perceive(img, inpainter="none", samples=6, models=m)
    a = route_on(p, START, GOAL, lam=0.0)
    b = route_on(p, START, GOAL, lam=1000.0)
    assert m.segmenter.calls == [6] and a.path.length < b.path.length
    assert a.perception is b.perception


def test_automated_masks_are_filled_by_the_network_trained_for_them():
    from skyroute.occlusion import load_inpainter
    from skyroute.pipeline import pconv_weights

    assert pconv_weights("auto") == pconv_weights("auto-trees-vehicles") == "auto"
    assert pconv_weights(np.zeros((4, 4), bool)) == "default"
    # Both are shipped, both paired-trained; they differ in the holes they learned from.
    auto, manual = load_inpainter("auto"), load_inpainter("default")
    assert auto.card["mode"] == manual.card["mode"] == "paired"
    assert "--holes hidden" in manual.card["command"]
    assert "--holes" not in auto.card["command"]  # both kinds of hole, the default
    assert auto.card["sha256"] != manual.card["sha256"]


def test_resegment_is_the_last_stage_at_another_sample_count():
    from skyroute.pipeline import resegment

    _, img = loop_city()
    m = _models()
    mask = np.zeros(img.shape[:2], bool)
    mask[30:40, 20:24] = True
    few = perceive(img, masker=mask, inpainter="mean", samples=3, seed=4, models=m)
    many = perceive(img, masker=mask, inpainter="mean", samples=9, seed=4, models=m)
    again = resegment(few, m.segmenter, 9)
    assert again.samples == 9 and np.array_equal(again.inpainted, few.inpainted)
    np.testing.assert_array_equal(again.prediction.uncertainty, many.prediction.uncertainty)
    assert resegment(few, m.segmenter, 3) is few
    with pytest.raises(SkyrouteError, match="samples must be a positive integer"):
        resegment(few, m.segmenter, 0)


def test_on_perceived_sees_the_perception_before_the_route_is_searched():
    """`plan_route(on_perceived=…)` is called once, between the halves (`skyroute plan`
    warns of an out-of-domain photo there): a route that then fails cannot hide it."""
    lab, img = loop_city()
    seen = []
    r = plan_route(img, START, GOAL, inpainter="none", samples=2, models=_models(),
                   on_perceived=seen.append)
    assert seen == [r.perception]
    walled = default_costs().copy()
    walled[:] = np.inf  # no cell may be entered: the search fails after the hook ran
    seen.clear()
    with pytest.raises(SkyrouteError):
        plan_route(img, START, GOAL, inpainter="none", samples=2, models=_models(),
                   class_costs=walled, snap=True, on_perceived=seen.append)
    assert len(seen) == 1
    m = _models()
    with pytest.raises(SkyrouteError, match="on_perceived must be a function"):
        plan_route(img, START, GOAL, inpainter="none", samples=2, models=m, on_perceived=3)
    assert m.segmenter.calls == []  # refused before any network ran
