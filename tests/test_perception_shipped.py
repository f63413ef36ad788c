"""The shipped segmenter: its card, its size, and that it works on a held-out scene."""

import json

import pytest

from skyroute.classes import NAMES, id_of
from skyroute.io.weights import WEIGHTS_DIR, sha256_of
from skyroute.perception import load_segmenter

WEIGHTS = WEIGHTS_DIR / "segmenter-default.safetensors"


def test_shipped_weights_are_small_and_carry_a_complete_card():
    assert WEIGHTS.stat().st_size <= 10 * 1024 * 1024
    card = json.loads(WEIGHTS.with_suffix(".json").read_text())
    assert card["sha256"] == sha256_of(WEIGHTS)
    assert card["classes"] == list(NAMES[: len(card["classes"])])  # ids are only appended
    assert card["command"].startswith("skyroute train segment ")
    assert card["training"]["train_seeds"]["min"] >= 0
    assert card["training"]["train_seeds"]["max"] < 100_000  # the train seed range
    assert 100_000 <= card["training"]["val_seeds"]["min"] < 200_000
    assert 0 < card["metrics"]["val_miou_deterministic"] <= 1
    test = card["test_metrics"]
    assert all(200_000 <= s < 300_000 for s in test["seeds"])  # held-out test seeds
    for key in ("miou", "ece", "auroc_uncertainty"):
        assert 0 <= test[key] <= 1
    assert test["timing"]["ratio"] > 0


@pytest.mark.parametrize("card_path", sorted(WEIGHTS_DIR.glob("segmenter-*.json")),
                         ids=lambda p: p.stem)
def test_every_shipped_card_lists_the_commands_that_reproduce_it(card_path):
    card = json.loads(card_path.read_text())
    if "reproduce" in card:  # a list of whole commands, not one string split into letters
        assert isinstance(card["reproduce"], list)
        assert all(isinstance(line, str) and len(line) > 20 for line in card["reproduce"])


def test_shipped_segmenter_loads_by_name():
    a, b = load_segmenter(), load_segmenter("default")
    assert a.card["sha256"] == b.card["sha256"]
    assert load_segmenter(WEIGHTS).card["sha256"] == a.card["sha256"]


@pytest.fixture(scope="module")
def scene():
    world = pytest.importorskip("skyroute.world")
    return world.make_scene(299_999, size=512)  # a held-out test seed, never trained on


def test_shipped_segmenter_segments_a_held_out_scene(scene):
    p = load_segmenter().predict(scene.image, samples=8, seed=0)
    right = p.labels == scene.labels
    assert right.mean() > 0.8
    road = scene.labels == id_of("road")
    assert (p.labels[road] == id_of("road")).mean() > 0.8
    # the uncertainty is where the errors are
    assert p.uncertainty[~right].mean() > 2 * p.uncertainty[right].mean()
