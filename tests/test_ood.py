"""The out-of-domain check: the feature Gaussian, the sanity checks, the files, and how a
segmenter and the pipeline carry the score (skyroute.perception.ood)."""

import json

import numpy as np
import pytest

from fakes import tiny_segmenter_file
from skyroute.classes import colorize, id_of
from skyroute.errors import SkyrouteError
from skyroute.io.weights import resolve
from skyroute.perception import Segmenter, load_segmenter
from skyroute.perception.ood import (
    MAX_HIDDEN_FRACTION,
    MAX_MASK_FRACTION,
    WINDOW_CELLS,
    FeatureGaussian,
    OODScore,
    check_domain,
    fit_gaussian,
    load_gaussian,
    pick_threshold,
    pick_thresholds,
    save_gaussian,
    stats_path,
    window_features,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")



def test_fitted_gaussian_scores_its_own_data_near_one_and_outliers_far():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6))
    cov = a @ a.T + np.eye(6)
    x = rng.multivariate_normal(np.arange(6.0), cov, size=4000)
    mean, precision = fit_gaussian(x, shrink=1e-3)
    np.testing.assert_allclose(mean, np.arange(6.0), atol=0.15)
    np.testing.assert_allclose(np.linalg.inv(precision), cov, rtol=0.15, atol=0.3)
    g = FeatureGaussian(mean, precision, ((1, 1.5),))
    d = g.distances(rng.multivariate_normal(np.arange(6.0), cov, size=2000))
    assert 0.9 < float(np.mean(d ** 2)) < 1.1  # E[d²/D] = 1 for the fitted distribution
    far = g.score((np.arange(6.0) + 10 * np.sqrt(np.diag(cov)))[None])
    assert far.score > 5 and not far.in_domain and far.windows == 1
    assert g.score(np.arange(6.0)[None]).in_domain


def test_shrinkage_keeps_few_samples_invertible():
    x = np.random.default_rng(1).normal(size=(5, 20))  # fewer samples than dimensions
    _, precision = fit_gaussian(x, shrink=0.1)
    assert np.isfinite(precision).all()
    with pytest.raises(SkyrouteError, match="shrink"):
        fit_gaussian(x, shrink=0.0)
    with pytest.raises(SkyrouteError, match="at least 2"):
        fit_gaussian(x[:1])
    with pytest.raises(SkyrouteError, match=r"\(N, 20\)"):
        FeatureGaussian(np.zeros(20), np.eye(20), ((1, 1.0),)).distances(np.zeros((3, 5)))


def test_threshold_is_the_validation_quantile():
    scores = np.arange(1, 101, dtype=float)
    assert pick_threshold(scores, 0.9) == pytest.approx(np.quantile(scores, 0.9))
    with pytest.raises(SkyrouteError):
        pick_threshold(np.array([1.0, np.nan]))


def test_small_photos_get_their_own_more_lenient_threshold():
    rng = np.random.default_rng(0)
    windows = np.repeat([1, 4, 16], 200)
    noise = rng.normal(size=600) / np.sqrt(windows)  # the mean of fewer windows is noisier
    table = pick_thresholds(1.0 + 0.1 * noise, windows, 0.99)
    assert [k for k, _ in table] == [1, 4, 16]
    t1, t4, t16 = (t for _, t in table)
    assert t1 > t4 > t16 > 1.0
    g = FeatureGaussian(np.zeros(2), np.eye(2), table)
    assert g.threshold == t16 and g.threshold_for(9) == t4 and g.threshold_for(40) == t16
    assert g.score(np.zeros((2, 2))).threshold == t1  # 2 windows: held to the 1-window one
    # never stricter for fewer windows, even when the data say so by chance
    flat = pick_thresholds(np.array([1.0, 1.0, 2.0, 2.0]), np.array([1, 1, 4, 4]), 0.5)
    assert flat == ((1, 2.0), (4, 2.0))


def test_windows_average_the_features_over_128_px():
    w = WINDOW_CELLS
    f4 = np.arange(2 * 3 * w * 2 * w, dtype=np.float32).reshape(1, 2, 3 * w, 2 * w)
    f3 = np.ones((1, 5, 6 * w, 4 * w), np.float32)
    v = window_features(f3, f4)
    assert v.shape == (6, 7)  # 3 x 2 windows, 2 + 5 channels
    np.testing.assert_allclose(v[1, :2], f4[0, :, :w, w:].mean((1, 2)))
    np.testing.assert_allclose(v[:, 2:], 1.0)
    # a partial window at the edge still gives one vector
    assert window_features(f3[..., :20, :20], f4[..., :10, :10]).shape == (4, 7)


def test_sanity_checks_and_their_reasons():
    labels = np.full((20, 20), id_of("road"), np.uint8)
    ok = check_domain(OODScore(0.3, 0.5, 4), labels, np.zeros((20, 20), bool))
    assert ok.in_domain is True and ok.reasons == () and ok.warning() is None
    unknown = check_domain(None, labels, None)
    assert unknown.in_domain is None and unknown.score is None
    far = check_domain(OODScore(0.9, 0.5, 4), labels, None)
    assert far.in_domain is False and "0.900 > threshold 0.500" in far.reasons[0]
    mask = np.zeros((20, 20), bool)
    mask[: int(20 * (MAX_MASK_FRACTION + 0.1))] = True
    masked = check_domain(None, labels, mask, what_mask="hidden-ground estimate")
    assert masked.in_domain is False and "hidden-ground estimate covers" in masked.reasons[0]
    mask[:] = False
    mask[:12] = True  # 60 %: usual for an inpainting mask, not for a hidden-ground estimate
    assert check_domain(None, labels, mask).in_domain is None
    assert check_domain(None, labels, mask, max_mask=MAX_HIDDEN_FRACTION).in_domain is False
    walls = np.full((512, 512), id_of("building"), np.uint8)
    no_road = check_domain(OODScore(0.3, 0.5, 4), walls, None)
    assert no_road.in_domain is False and "predicted road" in no_road.reasons[0]
    # a small view may hold no road at all: not a reason on its own
    assert check_domain(OODScore(0.3, 0.5, 4), walls[:256], None).in_domain is True
    text = no_road.warning()
    assert "unlike anything the models were trained on" in text and "--resolution" in text
    assert "\n" not in text
    assert no_road.to_dict()["in_domain"] is False


def _tiny(path, seed=0) -> tuple[Segmenter, str]:
    seg = load_segmenter(tiny_segmenter_file(path, seed, name="tiny"))
    return seg, seg.card["sha256"]


def test_statistics_load_with_their_segmenter_and_score_every_prediction(tmp_path):
    weights = tmp_path / "seg.safetensors"
    seg, sha = _tiny(weights)
    assert seg.ood is None and "no out-of-domain statistics" in seg.ood_problem
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (64, 96, 3), dtype=np.uint8) for _ in range(3)]
    x = np.concatenate([seg.features(im) for im in images])
    assert x.shape == (3 * 1 * 1, 8 + 8)  # a 64x96 photo is one (partial) 128 px window
    mean, precision = fit_gaussian(x, shrink=0.5)
    save_gaussian(stats_path(weights), mean, precision,
                  {"threshold": 2.0, "segmenter_sha256": sha})
    seg = load_segmenter(weights)
    assert seg.ood is not None and seg.ood_problem is None
    pred = seg.predict(images[0], samples=2, seed=0)
    # the score comes from the same features, computed during the prediction
    expect = seg.ood.score(seg.features(images[0]))
    assert pred.ood.score == pytest.approx(expect.score, rel=1e-5)
    assert pred.ood.threshold == 2.0
    # large images are tiled: the windows of every tile are scored
    big = Segmenter(seg.net, seg.card, tile=64, overlap=16, ood=seg.ood)
    large = rng.integers(0, 256, (70, 140, 3), dtype=np.uint8)
    scored = big.predict(large, samples=1, seed=0).ood
    assert scored.windows == 2 * 3
    # one trunk pass knows the score before any sample is drawn, and hands it on
    once = big.trunk_pass(large)
    assert once.ood == scored and once.predict(samples=3, seed=0).ood == scored


def test_statistics_of_another_segmenter_are_refused(tmp_path):
    weights = tmp_path / "seg.safetensors"
    _tiny(weights)
    save_gaussian(stats_path(weights), np.zeros(16), np.eye(16),
                  {"threshold": 1.0, "segmenter_sha256": "f" * 64})
    seg = load_segmenter(weights)
    assert seg.ood is None and "fitted to another segmenter" in seg.ood_problem
    save_gaussian(tmp_path / "x.ood.safetensors", np.zeros(4), np.eye(4), {})  # no threshold
    with pytest.raises(SkyrouteError, match="incomplete"):
        load_gaussian(tmp_path / "x.ood.safetensors")


def test_shipped_statistics_belong_to_the_shipped_segmenter():
    weights, _ = resolve("segmenter-default")
    card = json.loads(stats_path(weights).with_suffix(".json").read_text())
    seg_card = json.loads(weights.with_suffix(".json").read_text())
    assert card["segmenter_sha256"] == seg_card["sha256"], \
        "segmenter changed: refit with `skyroute train ood`"
    assert card["command"].startswith("skyroute train ood")
    assert card["train"]["synthetic_seeds"]["max"] < 100_000  # training seeds only
    assert 100_000 <= card["threshold_data"]["synthetic_seeds"]["min"]
    assert card["threshold_data"]["synthetic_seeds"]["max"] < 200_000  # validation only
    seg = load_segmenter("default")
    assert seg.ood is not None and seg.ood.threshold == card["threshold"]


def test_shipped_check_passes_a_test_scene_and_flags_a_chart():
    from skyroute.experiments.ood import chart
    from skyroute.world import make_scene

    seg = load_segmenter("default")
    scene = make_scene(200_011, 256)
    assert seg.predict(scene.image, samples=1, seed=0).ood.in_domain
    assert not seg.predict(chart("bars"), samples=1, seed=0).ood.in_domain


def test_pipeline_carries_the_check(monkeypatch):
    import skyroute.pipeline as pipeline
    from fakes import FakeSegmenter, loop_city

    lab, img = loop_city()
    seg = FakeSegmenter()
    models = pipeline.Models(segmenter=seg, amodal=seg)
    seen = pipeline.perceive(img, perception="raw", samples=2, models=models)
    assert seen.ood.in_domain is None and seen.ood.score is None  # the fake has no features
    r = pipeline.route_on(seen, (12, 30), (52, 52))
    assert r.ood is seen.ood
    walls = colorize(np.full((512, 512), id_of("building"), np.uint8))
    walls[12, 30:53] = colorize(np.array([[id_of("road")]]))[0, 0]
    seen = pipeline.perceive(walls, perception="raw", samples=2, models=models)
    assert seen.ood.in_domain is False and "predicted road" in seen.ood.reasons[0]


class ScoringFake:
    """The contract-keeping fake, with a 'feature' (the mean colour) and statistics, so that
    its score tells which image it was computed on."""

    def __init__(self):
        from fakes import FakeSegmenter

        self.inner = FakeSegmenter()
        self.card = self.inner.card
        self.ood = FeatureGaussian(np.zeros(3), np.eye(3) * 3.0, ((1, 1e9),))

    def features(self, image):
        return np.asarray(image, np.float64).reshape(-1, 3).mean(0, keepdims=True)

    def predict(self, image, samples=20, seed=None, keep_samples=False):
        from dataclasses import replace

        pred = self.inner.predict(image, samples, seed, keep_samples)
        return replace(pred, ood=self.ood.score(self.features(image)))


def test_the_photo_itself_is_scored_in_every_mode():
    import skyroute.pipeline as pipeline
    from fakes import loop_city

    _, img = loop_city()
    seg = ScoringFake()
    photo = seg.ood.score(seg.features(img)).score
    models = pipeline.Models(segmenter=seg, amodal=seg)
    hand = np.zeros(img.shape[:2], bool)
    hand[10:15, 38:45] = True
    for kw in ({"perception": "raw"}, {"perception": "amodal"},
               {"perception": "inpaint", "inpainter": "mean", "masker": "auto-trees"},
               {"perception": "inpaint", "inpainter": "mean", "masker": hand}):
        seen = pipeline.perceive(img, samples=2, models=models, **kw)
        assert seen.ood.score == pytest.approx(photo), kw  # not the inpainted image's
        assert seen.ood.in_domain is True
    filled = seg.ood.score(seg.features(seen.inpainted)).score  # the hand-drawn mask's fill
    assert filled != pytest.approx(photo, rel=1e-3)


@pytest.mark.parametrize("threshold, want", [(1e-6, "raw"), (1e6, "amodal")])
def test_auto_runs_the_segmenters_trunk_once_and_gives_the_mode_it_chose(tmp_path,
                                                                         threshold, want):
    """Auto decides from the trunk's score, then draws a few samples (the visible labels
    beside the amodal network) or all of them (raw) from the same trunk pass: exactly what
    the chosen mode gives, for one trunk run instead of two; the amodal network is loaded
    only when auto runs it."""
    from fakes import FakeSegmenter
    from skyroute.pipeline import Models, perceive

    weights = tmp_path / "seg.safetensors"
    seg, sha = _tiny(weights)
    rng = np.random.default_rng(4)
    photo = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    mean, precision = fit_gaussian(np.concatenate(
        [seg.features(rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)) for _ in range(3)]),
        shrink=0.5)
    save_gaussian(stats_path(weights), mean, precision,
                  {"threshold": threshold, "segmenter_sha256": sha})
    seg = load_segmenter(weights)
    trunks = []
    run_trunk = seg.runtime.trunk
    seg.runtime.trunk = lambda xp: (trunks.append(xp.shape), run_trunk(xp))[1]
    models = Models(segmenter=seg, amodal=FakeSegmenter() if want == "amodal" else None)
    p = perceive(photo, samples=6, seed=3, models=models)
    assert p.perception == want and len(trunks) == 1
    if want == "raw":  # nothing loaded that does not run
        assert models.amodal is None and "amodal" not in p.models
    # the trunk's time counts where its outputs went: the visible labels, or raw's segment
    assert ("segment_visible" in p.timings) == (want == "amodal") and "segment" in p.timings
    same = perceive(photo, perception=want, samples=6, seed=3, models=models)
    for name in ("mean_probs", "uncertainty", "entropy"):
        np.testing.assert_array_equal(getattr(p.prediction, name),
                                      getattr(same.prediction, name))
    assert p.ood == same.ood
    if want == "amodal":
        np.testing.assert_array_equal(p.visible.mean_probs, same.visible.mean_probs)
        np.testing.assert_array_equal(p.mask, same.mask)
