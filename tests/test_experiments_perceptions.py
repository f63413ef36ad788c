"""`skyroute evaluate perception`: every perception planned on the same routes and scored,
on two tiny held-out scenes with the contract-keeping fake segmenter (fast)."""

import numpy as np
import pytest

from fakes import FakeSegmenter
from skyroute.experiments import perceptions as ex
from skyroute.pipeline import Models

SEEDS = (200_001, 200_002)


@pytest.fixture(scope="module")
def result():
    seg = FakeSegmenter()
    config = ex.PerceptionConfig(samples=2, points=3, fills=("telea",), lams=(0.0, 100.0),
                                 alphas=(0.5,), size=96)
    return ex.run(SEEDS, Models(segmenter=seg, amodal=seg), config, progress=False), config


def test_every_perception_risk_and_parameter_is_planned(result):
    res, config = result
    names = {"raw", "amodal", "inpaint (telea)", "oracle"}
    keys = {(r["image"], r["risk"], r["param"]) for r in res["rows"]}
    want = {(n, risk, lam) for n in names for risk in ("mean-var", "expected")
            for lam in config.lams} | {(n, "cvar", 0.5) for n in names}
    assert keys == want
    # 3 points: 6 ordered pairs per scene, for every (perception, risk, parameter)
    assert len(res["rows"]) == len(want) * 6 * len(SEEDS)
    # the true labels as a certain prediction route optimally
    assert all(r["regret"] == pytest.approx(1.0) for r in res["rows"] if r["image"] == "oracle")


def test_summary_pairs_scenes_with_raw(result):
    res, _ = result
    regret = ex.scene_means(res["rows"])
    for rec in res["summary"]:
        key = (rec["perception"], rec["risk"], rec["param"])
        per_scene = np.array([regret[key][s] for s in SEEDS])
        assert rec["scenes"] == 2 and rec["regret"] == pytest.approx(per_scene.mean())
        assert rec["regret_lo"] <= rec["regret"] + 1e-12 <= rec["regret_hi"] + 2e-12
        if rec["perception"] == "raw":
            assert "vs_raw_p" not in rec
        else:
            base = np.array([regret[("raw", rec["risk"], rec["param"])][s] for s in SEEDS])
            assert rec["vs_raw_diff"] == pytest.approx((per_scene - base).mean())


def test_ground_scores_and_report(result):
    res, config = result
    scores = {s["perception"]: s for s in res["score_summary"]}
    assert scores["oracle"]["hidden_nav_iou"] == 1.0 and scores["oracle"]["hidden_ece"] == 0.0
    assert 0.0 <= scores["raw"]["hidden_nav_iou"] <= 1.0
    assert "raw" not in [r["perception"] for r in res["scores"] if "hidden_mask_iou" in r]
    md = ex.markdown_report(res, risk="expected", lam=100.0)
    assert "| amodal |" in md and f"Seeds {SEEDS[0]}–{SEEDS[1]}" in md
    from skyroute.experiments.masking import mask_scores

    scene, perceptions = res["first_scene"]
    assert scene.seed == SEEDS[0] and set(perceptions) >= {"raw", "amodal", "oracle"}
    for name in ("amodal", "inpaint (telea)"):  # each perception's own mask against the truth
        row = next(r for r in res["scores"] if r["seed"] == scene.seed
                   and r["perception"] == name)
        want = mask_scores(perceptions[name].mask, scene)["iou"]
        assert row["hidden_mask_iou"] == pytest.approx(want)
    assert perceptions["inpaint (telea)"].mask.any()
    fig = ex.routes_figure(scene, perceptions, config, lam=100.0, risk="expected")
    assert fig.ndim == 3 and fig.shape[2] == 3


def test_pooled_ece_is_the_ece_of_all_scenes_pixels_together(result):
    """Pooling the scenes' bins is the ECE of their pixels as one set; one scene's bins give
    that scene's ECE back, and the interval holds the pooled figure."""
    from skyroute.perception.metrics import CalibrationBins

    res, _ = result
    rows = [r for r in res["scores"] if r["perception"] == "amodal" and "hidden_bins" in r]
    assert len(rows) == len(SEEDS)
    one = ex.pooled_ece([rows[0]["hidden_bins"]])
    assert one[0] == pytest.approx(rows[0]["hidden_ece"]) and one[1] == one[2] == one[0]
    both = CalibrationBins()
    for r in rows:
        both.count += np.asarray(r["hidden_bins"][0], np.int64)
        both.conf += r["hidden_bins"][1]
        both.correct += r["hidden_bins"][2]
    got = {s["perception"]: s for s in res["score_summary"]}["amodal"]
    assert got["hidden_ece_pooled"] == pytest.approx(both.ece())
    assert got["hidden_ece_pooled_lo"] <= got["hidden_ece_pooled"] <= got["hidden_ece_pooled_hi"]
    assert "all scenes' pixels pooled" in ex.markdown_report(res, risk="expected", lam=100.0)


def test_bootstrap_interval_is_seeded_and_drops_nan():
    v = np.array([1.0, 1.2, np.nan, 1.1])
    assert ex.bootstrap_ci(v) == ex.bootstrap_ci(v)
    lo, hi = ex.bootstrap_ci(v)
    assert 1.0 <= lo <= 1.1 <= hi <= 1.2
    assert all(np.isnan(ex.bootstrap_ci(np.array([np.nan]))))


@pytest.mark.parametrize("args, match", [
    (["--seed", "5"], "not training ones"),
    (["--seed", "100000", "--fills", "magic"], "unknown inpainter 'magic'"),
    (["--seed", "100000", "--points", "1"], "--points must be >= 2"),
    (["--seed", "100000", "--amodal", "no-such.safetensors"], "no-such"),
])
def test_cli_refuses_before_any_network(tmp_path, capsys, args, match):
    from skyroute.cli import main

    rc = main(["evaluate", "perception", *args, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and match in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
