"""`skyroute train ood` and `skyroute evaluate ood`, on tiny inputs, and the example photos."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fakes import tiny_segmenter_file
from skyroute.cli import main
from skyroute.perception import load_segmenter
from skyroute.perception.ood import stats_path

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ROOT = Path(__file__).resolve().parent.parent
@pytest.fixture
def tiny_weights(tmp_path):
    return tiny_segmenter_file(tmp_path / "seg.safetensors", name="tiny")


def test_train_ood_writes_statistics_the_segmenter_then_loads(tiny_weights, tmp_path, capsys):
    photos = tmp_path / "own"
    photos.mkdir()
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 256, (96, 96, 3), dtype=np.uint8)).save(photos / "a.png")
    rc = main(["train", "ood", "--weights", str(tiny_weights), "--train-scenes", "3",
               "--val-scenes", "3", "--size", "128", "--val-sizes", "128,256",
               "--train-images", str(photos), "--quiet", "--threads", "1"])
    assert rc == 0, capsys.readouterr().err
    card = json.loads(stats_path(tiny_weights).with_suffix(".json").read_text())
    assert card["segmenter_sha256"] == json.loads(tiny_weights.with_suffix(".json")
                                                  .read_text())["sha256"]
    assert card["train"]["photos"] == 4 and card["train"]["synthetic_seeds"]["max"] == 2
    assert card["threshold_data"]["photos"] == 6  # 3 seeds at 2 sizes
    assert set(card["thresholds_by_windows"]) == {"1", "4"}
    assert card["thresholds_by_windows"]["1"] >= card["thresholds_by_windows"]["4"]
    assert card["val_scores"]["min"] <= card["threshold"] <= card["val_scores"]["max"]
    seg = load_segmenter(tiny_weights)
    assert seg.ood is not None and seg.ood.threshold == card["threshold"]


@pytest.mark.parametrize("args, match", [
    (["--val-scenes", "0"], "need validation photos"),
    (["--train-scenes", "0"], "need training photos"),
    (["--train-images", "/no/such/folder"], "image folder not found"),
    (["--out", "x.safetensors"], "must end in .ood.safetensors"),
    (["--val-sizes", "32"], "--val-sizes must be sides >= 64"),
])
def test_train_ood_bad_options(tiny_weights, capsys, args, match):
    rc = main(["train", "ood", "--weights", str(tiny_weights), "--size", "64", "--quiet",
               *args])
    assert rc == 2 and match in capsys.readouterr().err


def _dubai_like(root: Path) -> None:
    """A one-photo tile in the Dubai layout: left half road, right half water."""
    (root / "tile9/images").mkdir(parents=True)
    (root / "tile9/masks").mkdir(parents=True)
    photo = np.full((128, 128, 3), 90, np.uint8)
    photo[:, 64:] = (20, 30, 60)
    mask = np.zeros((128, 128, 3), np.uint8)
    mask[:, :64] = (110, 193, 228)
    mask[:, 64:] = (226, 169, 41)
    Image.fromarray(photo).save(root / "tile9/images/image_part_001.jpg")
    Image.fromarray(mask).save(root / "tile9/masks/image_part_001.png")


def test_evaluate_ood_counts_who_is_flagged(tmp_path):
    from skyroute.experiments.ood import chart, evaluate_ood, format_report
    from skyroute.pipeline import load_models

    _dubai_like(tmp_path)
    models = load_models("none")
    charts = [("not aerial: charts", f"chart {k}", chart(k)) for k in ("bars", "text")]
    r = evaluate_ood(models=models, perception="raw", samples=2, test_seeds=[200_011],
                     sizes=(128,), real=tmp_path, real_tiles=(9,), not_aerial=charts)
    assert [row["group"] for row in r["rows"]] == [
        "synthetic test 128²", "real aerial (Dubai tiles 9)", "not aerial: charts",
        "not aerial: charts"]
    g = r["groups"]["not aerial: charts"]
    flagged = sum(row["in_domain"] is False for row in r["rows"][2:])
    assert g["photos"] == 2 and g["flagged"] == flagged and g["share_flagged"] == flagged / 2
    assert g["flagged"] == 2  # charts look nothing like a city
    assert {row["perception"] for row in r["rows"]} == {"raw"}  # the mode that ran
    assert r["groups"]["synthetic test 128²"]["flagged"] == 0
    real = r["real"]
    assert real["photos"] == 1 and 0.0 <= real["error_rate_planner"] <= 1.0
    assert 0.0 <= real["auroc_u_segmenter"] <= 1.0
    text = format_report(r)
    assert "| not aerial: charts | 2 | 100.0 % |" in text and "AUROC of U" in text


def test_ood_report_names_a_photo_without_a_score():
    """Without statistics for the segmenter (its .ood file missing, or not the shipped one)
    a photo has no feature score; the report says so instead of failing."""
    from skyroute.experiments.ood import format_report

    row = {"group": "not aerial: charts", "name": "chart bars", "in_domain": None,
           "ood_score": None, "threshold": None, "reasons": []}
    result = {"threshold": None, "rows": [row], "real": None,
              "groups": {"not aerial: charts": {"photos": 1, "flagged": 0,
                                                "feature_flagged": 0, "share_flagged": 0.0,
                                                "score_median": None, "score_min": None,
                                                "score_max": None}}}
    text = format_report(result)
    assert "no feature statistics" in text
    assert "not flagged although not aerial: chart bars (no score)" in text


def test_evaluate_ood_bad_real_folder(tmp_path, capsys):
    assert main(["evaluate", "ood", "--real", str(tmp_path), "--tiles", "3"]) == 2
    assert "has no images/ folder" in capsys.readouterr().err


def _examples():
    spec = importlib.util.spec_from_file_location("make_examples",
                                                  ROOT / "examples/make_examples.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_example_photos_match_their_points():
    from skyroute.classes import navigable
    from skyroute.io.images import read_image
    from skyroute.world import make_scene

    ex = _examples()
    scene = make_scene(ex.SYNTHETIC_SEED, ex.SYNTHETIC_SIZE)
    shipped = read_image(ROOT / "examples/synthetic.jpg").astype(int)
    assert np.abs(shipped - scene.image.astype(int)).mean() < 4  # the same scene, as JPEG
    nav = navigable()
    for r, c in ex.SYNTHETIC_POINTS:
        assert nav[scene.ground_labels[r, c]] and nav[scene.labels[r, c]]
    readme = (ROOT / "README.md").read_text()
    (r0, c0), (r1, c1) = ex.SYNTHETIC_POINTS
    assert f"--start {r0},{c0} --goal {r1},{c1}" in readme
    (r0, c0), (r1, c1) = ex.DUBAI_POINTS
    assert f"--start-xy {c0},{r0} --goal-xy {c1},{r1}" in readme
    h, w = read_image(ROOT / "examples/dubai.jpg").shape[:2]
    assert (h, w) == ex.DUBAI_CROP[2:]
    dubai = ROOT.parent / "shared/realdata/dubai"
    if dubai.is_dir():  # the mask is not shipped; check it where the data set is
        mask = np.asarray(Image.open(dubai / "tile8/masks/image_part_004.png").convert("RGB"))
        top, left = ex.DUBAI_CROP[:2]
        for r, c in ex.DUBAI_POINTS:
            assert tuple(mask[top + r, left + c]) == ex.DUBAI_ROAD
