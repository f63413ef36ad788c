"""Real photos: colour-mask datasets read through a mapping file, the partial-label loss,
training on synthetic and real together, coarse-class evaluation, and older networks."""

import json
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image

from fakes import TINY, make_folder
from skyroute.classes import NUM_CLASSES, id_of
from skyroute.cli import main
from skyroute.datasets.colourmasks import (
    coarse_confusion,
    masks_to_sets,
    open_colour_dataset,
    read_mapping,
    sets_of_labels,
)
from skyroute.errors import SkyrouteError
from skyroute.perception.network import NetConfig, SegNet, grow_classes
from skyroute.training.augment import augment_crop, photometric_jitter
from skyroute.training.losses import partial_label_loss
from skyroute.training.segmenter import TrainConfig, train_segmenter

pytestmark = pytest.mark.usefixtures("one_torch_thread")

BUILDING, LAND, ROAD, VEG, WATER, UNLAB = ((60, 16, 152), (132, 41, 246), (110, 193, 228),
                                           (254, 221, 58), (226, 169, 41), (155, 155, 155))
WATER_ID = id_of("water")


def make_real(root, groups=("g1", "g2"), n=2, size=(48, 56), palette=False, seed=0):
    """A colour-mask dataset in the Dubai layout: a road band, a building, land, water."""
    rng = np.random.default_rng(seed)
    for g in groups:
        (root / g / "images").mkdir(parents=True)
        (root / g / "masks").mkdir()
        for i in range(n):
            mask = np.empty((*size, 3), np.uint8)
            mask[:] = LAND
            r = int(rng.integers(0, size[0] - 10))
            mask[r:r + 8] = ROAD
            mask[:12, :12] = BUILDING
            mask[-10:, -10:] = WATER
            mask[0, -1] = UNLAB
            mask[-1, 0] = (0, 0, 0)
            img = np.zeros((*size, 3), np.uint8)
            for colour, shade in ((LAND, 200), (ROAD, 70), (BUILDING, 140), (WATER, 20)):
                img[(mask == colour).all(-1)] = shade
            name = f"image_part_{i:03d}"
            Image.fromarray(img).save(root / g / "images" / f"{name}.jpg", quality=95)
            m = Image.fromarray(mask)
            (m.quantize(8) if palette else m).save(root / g / "masks" / f"{name}.png")
    return root


# -- mapping files and colour masks -------------------------------------------------------------
def test_shipped_mapping_turns_colours_into_class_sets():
    m = read_mapping("dubai")
    assert m.sets[ROAD] == (1 << id_of("road")) | (1 << id_of("lane_marking"))
    assert m.sets[VEG] == (1 << id_of("vegetation")) | (1 << id_of("tree"))
    assert m.sets[LAND] == 1 << id_of("bare_ground") and m.sets[WATER] == 1 << WATER_ID
    assert m.sets[UNLAB] == 0 and m.sets[(0, 0, 0)] == 0



def test_unknown_colours_and_bad_mappings_are_clear_errors(tmp_path):
    m = read_mapping("dubai")
    mask = np.zeros((2, 3, 3), np.uint8)
    mask[0, 0] = (1, 2, 3)
    with pytest.raises(SkyrouteError, match=r"1 pixels have colours .*#010203"):
        masks_to_sets(mask, m)
    bad = tmp_path / "bad.toml"
    for text, match in ((
            '[colours]\n"#12345" = "road"\n', "#RRGGBB"),
            ('[colours]\n"#123456" = "lava"\n', "unknown class 'lava'"),
            ('[colours]\n"#123456" = 3\n', "must name a class"),
            ('name = "x"\n', r"\[colours\]"),
            ("[colours\n", "not valid TOML")):
        bad.write_text(text)
        with pytest.raises(SkyrouteError, match=match):
            read_mapping(bad)
    with pytest.raises(SkyrouteError, match="no shipped mapping named 'nope'"):
        read_mapping("nope")


def test_dataset_reads_groups_palette_masks_and_refuses_gaps(tmp_path):
    root = make_real(tmp_path / "r", palette=True)
    ds = open_colour_dataset(root, "dubai")
    assert ds.names == ("g1/image_part_000", "g1/image_part_001", "g2/image_part_000",
                        "g2/image_part_001")
    assert len(open_colour_dataset(root, "dubai", ["g2"])) == 2
    image, sets = ds.load(0)
    assert image.shape == (48, 56, 3) and sets.dtype == np.uint16
    assert sets[0, 0] == 1 << id_of("building") and sets[-1, -1] == 1 << WATER_ID
    assert sets[0, -1] == 0 and sets[-1, 0] == 0  # unlabeled and black are ignored
    with pytest.raises(SkyrouteError, match="no group 'g9'"):
        open_colour_dataset(root, "dubai", ["g9"])
    (root / "g1" / "masks" / "image_part_001.png").unlink()
    with pytest.raises(SkyrouteError, match="has no mask"):
        open_colour_dataset(root, "dubai")


def test_coarse_confusion_groups_fine_classes_and_skips_ignored_pixels():
    sets = sets_of_labels(np.array([[id_of("road"), id_of("tree"), id_of("sidewalk")]]))
    sets = np.concatenate([sets, np.zeros((1, 3), np.uint16)])
    pred = np.array([[id_of("lane_marking"), id_of("vegetation"), id_of("road")],
                     [id_of("road")] * 3], np.uint8)
    cm = coarse_confusion(sets, pred)
    assert cm.sum() == 3  # the ignored row does not count
    assert cm[0, 0] == 1 and cm[2, 2] == 1  # road as lane marking, tree as vegetation: right
    assert cm[-1, 0] == 1  # sidewalk belongs to no coarse class


# -- the partial-label loss -------------------------------------------------------------------
def test_partial_label_loss_is_weighted_cross_entropy_for_single_classes():
    rng = np.random.default_rng(0)
    logits = torch.tensor(rng.normal(size=(2, NUM_CLASSES, 5, 4)), dtype=torch.float32)
    labels = torch.tensor(rng.integers(0, NUM_CLASSES, (2, 5, 4)))
    w = torch.tensor(rng.uniform(0.5, 2, NUM_CLASSES), dtype=torch.float32)
    got = partial_label_loss(logits, 1 << labels, w)
    assert got.item() == pytest.approx(F.cross_entropy(logits, labels, weight=w).item(),
                                       rel=1e-5)


def test_partial_label_loss_sums_the_probability_of_the_allowed_classes():
    logits = torch.zeros(1, NUM_CLASSES, 1, 3)
    logits[0, id_of("tree"), 0, 0] = 3.0
    veg = (1 << id_of("vegetation")) | (1 << id_of("tree"))
    sets = torch.tensor([[[veg, 1 << id_of("vegetation"), 0]]])
    p = torch.softmax(logits[0, :, 0, 0], 0)
    want0 = -math.log(p[id_of("vegetation")] + p[id_of("tree")])
    want1 = -math.log(1 / NUM_CLASSES)
    got = partial_label_loss(logits, sets, torch.ones(NUM_CLASSES))
    assert got.item() == pytest.approx((want0 + want1) / 2, rel=1e-5)  # ignored pixel out
    # a coarse label does not care how its classes split: more tree, same loss
    logits2 = logits.clone()
    logits2[0, id_of("tree"), 0, 0], logits2[0, id_of("vegetation"), 0, 0] = 0.0, 3.0
    assert partial_label_loss(logits2[..., :1], sets[..., :1], torch.ones(NUM_CLASSES)) \
        .item() == pytest.approx(want0, rel=1e-5)


def test_photometric_jitter_is_seeded_and_keeps_the_range():
    img = torch.rand(3, 32, 32) * 255
    a = photometric_jitter(img, np.random.default_rng(4), 1.5)
    b = photometric_jitter(img, np.random.default_rng(4), 1.5)
    assert torch.equal(a, b) and a.shape == img.shape
    assert float(a.min()) >= 0 and float(a.max()) <= 255
    assert not torch.equal(a, img)
    # strength 0 leaves augment_crop's draws as they were (old commands reproduce)
    image = np.random.default_rng(1).integers(0, 255, (40, 40, 3), dtype=np.uint8)
    labels = np.zeros((40, 40), np.uint8)
    x0 = augment_crop(image, labels, 16, np.random.default_rng(2))[0]
    x1 = augment_crop(image, labels, 16, np.random.default_rng(2), photometric=0.0)[0]
    assert torch.equal(x0, x1)


# -- networks from a shorter class table ---------------------------------------------------
def test_grown_network_predicts_what_the_old_one_did_and_never_a_new_class():
    old = SegNet(NetConfig(num_classes=NUM_CLASSES - 2, widths=TINY.widths,
                           branch_width=TINY.branch_width)).eval()
    t, cfg = grow_classes(old.state_dict(), old.config, NUM_CLASSES)
    new = SegNet(cfg).eval()
    new.load_state_dict(t)
    x = torch.rand(1, 3, 32, 32)
    with torch.no_grad():
        a, b = old(x, p=0.0), new(x, p=0.0)
    assert torch.allclose(torch.softmax(a, 1), torch.softmax(b, 1)[:, :NUM_CLASSES - 2],
                          atol=1e-6)
    assert torch.softmax(b, 1)[:, NUM_CLASSES - 2:].max() < 1e-9
    with pytest.raises(SkyrouteError, match="cannot shrink"):
        grow_classes(t, cfg, NUM_CLASSES - 1)


# -- training on synthetic and real together ------------------------------------------------
def test_training_with_a_real_set_learns_its_classes_and_records_it(tmp_path):
    syn = make_folder(tmp_path / "syn", n=4)
    real = make_real(tmp_path / "real", groups=("g1", "g2", "g3"), n=2)
    out = tmp_path / "m.safetensors"
    card = train_segmenter(syn, out, config=TrainConfig(
        epochs=4, batch=4, crop=32, steps_per_epoch=12, lr=1e-2, calibrate=False,
        photometric=0.5), net_config=TINY, real=real, real_groups=["g1", "g2"],
        real_val_groups=["g3"], progress=False, log=lambda m: None)
    assert card["training"]["real"][0]["train_images"] == 4
    assert card["training"]["real"][0]["val_groups"] == ["g3"]
    hist = card["history"]
    assert all("val_real_coarse_miou" in h for h in hist)
    assert hist[-1]["val_real_iou"]["bare_ground"] > 0.5  # land is learnt as bare ground
    with pytest.raises(SkyrouteError, match="both trains and validates"):
        train_segmenter(syn, tmp_path / "x.safetensors", net_config=TINY, real=real,
                        real_groups=["g1"], real_val_groups=["g1"], progress=False)


def test_cli_evaluates_real_photos_in_coarse_classes(tmp_path, capsys):
    syn = make_folder(tmp_path / "syn", n=3)
    real = make_real(tmp_path / "real", groups=("g1", "g2"), n=1)
    w = tmp_path / "m.safetensors"
    assert main(["train", "segment", "--data", str(syn), "--out", str(w), "--epochs", "1",
                 "--steps-per-epoch", "2", "--crop", "32", "--batch", "2", "--threads", "1",
                 "--real", str(real), "--real-groups", "g1", "--no-calibrate",
                 "--quiet"]) == 0
    capsys.readouterr()
    fig, js = tmp_path / "f.png", tmp_path / "r.json"
    assert main(["evaluate", "segment", "--data", str(real), "--mapping", "dubai", "--groups",
                 "g2", "--weights", str(w), "--samples", "2", "--figure", str(fig),
                 "--json", str(js), "--quiet", "--threads", "1"]) == 0
    text = capsys.readouterr().out
    assert "road" in text and "goal" in text
    doc = json.loads(js.read_text())
    assert doc["groups"] == ["g2"] and doc["images"] == 1
    assert set(doc["iou"]) == {"road", "building", "vegetation", "water", "bare_ground"}
    assert doc["iou"]["vegetation"] is None  # absent from the truth
    assert Image.open(fig).size[0] > 4 * 300
    assert main(["evaluate", "segment", "--data", str(real), "--groups", "g2"]) == 2
    assert "--groups needs --mapping" in capsys.readouterr().err
    # what a route sees: the pipeline's labels; raw is the segmenter's own, and an amodal
    # network that knows every class is left alone by the pipeline
    for mode in ("raw", "amodal"):
        js2 = tmp_path / f"{mode}.json"
        amodal = ["--amodal", str(w)] if mode == "amodal" else []
        assert main(["evaluate", "segment", "--data", str(real), "--mapping", "dubai",
                     "--groups", "g2", "--weights", str(w), *amodal,
                     "--perception", mode, "--samples", "2", "--json", str(js2), "--quiet",
                     "--threads", "1"]) == 0
        assert f"plan --perception {mode}" in capsys.readouterr().out
        got = json.loads(js2.read_text())
        assert got["perception"] == mode and got["iou"] == doc["iou"]
    assert main(["evaluate", "segment", "--data", str(real), "--mapping", "dubai",
                 "--weights", str(w), "--perception", "nope", "--quiet"]) == 2
    assert "unknown perception 'nope'" in capsys.readouterr().err
    assert main(["evaluate", "segment", "--data", str(real), "--perception", "raw"]) == 2
    assert "--perception needs --mapping" in capsys.readouterr().err
    assert main(["evaluate", "segment", "--data", str(real), "--mapping", "dubai",
                 "--perception", "raw", "--amodal", str(w)]) == 2
    assert "--amodal needs --perception auto or amodal" in capsys.readouterr().err
    assert main(["train", "segment", "--data", str(syn), "--out", str(w),
                 "--real-groups", "g1"]) == 2
    assert "need --real" in capsys.readouterr().err


def test_training_reads_several_dataset_folders_as_one(tmp_path, capsys):
    """The command joins folders given with commas (their reader: test_datasets.py)."""
    a, b = make_folder(tmp_path / "a", n=2), make_folder(tmp_path / "b", n=3, seed=1)
    w = tmp_path / "m.safetensors"
    assert main(["train", "segment", "--data", f"{a},{b}", "--out", str(w), "--epochs", "1",
                 "--steps-per-epoch", "1", "--crop", "32", "--batch", "2", "--threads", "1",
                 "--no-calibrate", "--quiet"]) == 0
    card = json.loads(w.with_suffix(".json").read_text())
    assert card["training"]["train_images"] + card["training"]["val_images"] == 5


# -- ground sampling distance ----------------------------------------------------------------
def test_predict_resamples_a_photo_outside_the_networks_gsd_range():
    from skyroute.perception.predict import Segmenter

    torch.manual_seed(0)
    seg = Segmenter(SegNet(TINY), {"gsd_range_m": [0.2, 0.5]})
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (60, 84, 3), dtype=np.uint8)
    plain = seg.predict(image, samples=3, seed=1)
    inside = seg.predict(image, samples=3, seed=1, resolution=0.3)
    assert np.array_equal(plain.mean_probs, inside.mean_probs)  # in range: untouched
    coarse = seg.predict(image, samples=3, seed=1, resolution=1.0, keep_samples=True)
    assert coarse.mean_probs.shape == plain.mean_probs.shape  # the input's pixels
    assert coarse.sample_probs.shape == (3, NUM_CLASSES, 60, 84)
    np.testing.assert_allclose(coarse.mean_probs.sum(0), 1.0, atol=1e-5)
    assert not np.allclose(coarse.mean_probs, plain.mean_probs)  # it saw a 2x larger photo
    with pytest.raises(SkyrouteError, match="resolution must be > 0"):
        seg.predict(image, samples=1, resolution=-1.0)


def test_gsd_range_defaults_to_the_synthetic_camera_and_training_scales():
    from skyroute.perception.predict import Segmenter

    seg = Segmenter(SegNet(TINY), {"training": {"scale_min": 0.5, "scale_max": 1.25}})
    assert seg.gsd_range == pytest.approx((0.2, 0.5))
    assert seg.resample_factor(None) == 1.0 and seg.resample_factor(0.1) == pytest.approx(0.5)


def test_plan_resamples_with_resolution_and_keeps_input_pixels(tmp_path):
    """`plan --resolution` reaches the networks; every output stays in input pixels."""
    from skyroute.pipeline import perceive

    rng = np.random.default_rng(3)
    image = rng.integers(0, 255, (96, 80, 3), dtype=np.uint8)
    seen = perceive(image, perception="raw", samples=2, resolution=2.0)
    assert seen.prediction.mean_probs.shape == (NUM_CLASSES, 96, 80)
    plain = perceive(image, perception="raw", samples=2, models=None)
    assert not np.array_equal(seen.prediction.mean_probs, plain.prediction.mean_probs)
    with pytest.raises(SkyrouteError, match="resolution must be >= 0.0001"):  # as --resolution
        perceive(image, perception="raw", samples=2, resolution=0.0)


def test_amodal_network_from_an_older_table_takes_water_from_the_segmenter():
    """An amodal network that never learnt water (a 7-class card) gets the segmenter's
    water; one that knows every class is left alone."""
    from fakes import FakeSegmenter
    from skyroute.classes import colorize
    from skyroute.pipeline import Models, perceive

    lab = np.full((32, 32), id_of("road"), np.uint8)
    lab[:, 20:] = WATER_ID
    image = colorize(lab)

    class OldAmodal(FakeSegmenter):
        card = {"name": "old-amodal", "classes": ["road", "lane_marking", "sidewalk",
                                                  "vegetation", "tree", "building", "vehicle"]}

        def predict(self, image, **kw):
            p = super().predict(image, **kw)
            mp = p.mean_probs.copy()
            mp[WATER_ID:] = 0.0
            mp[id_of("road")] = 1.0 - mp[: WATER_ID].sum(0) + mp[id_of("road")]
            from skyroute.perception.prediction import moments_to_maps
            return moments_to_maps(mp, p.uncertainty, p.entropy - p.mutual_information, None)

    seen = perceive(image, perception="amodal", samples=2,
                    models=Models(segmenter=FakeSegmenter(), amodal=OldAmodal()))
    assert (seen.prediction.labels[:, 20:] == WATER_ID).all()
    assert (seen.prediction.labels[:, :20] == id_of("road")).all()
    np.testing.assert_allclose(seen.prediction.mean_probs.sum(0), 1.0, atol=1e-5)
    plain = perceive(image, perception="amodal", samples=2,
                     models=Models(segmenter=FakeSegmenter(), amodal=FakeSegmenter()))
    assert np.array_equal(plain.prediction.labels, lab)  # knows water itself: untouched


def test_a_set_with_nothing_labelled_is_refused_not_scored_nan(tmp_path):
    """Masks whose every colour the mapping ignores leave nothing to score: an error naming
    the set, not an mIoU of NaN (and a JSON report with a bare NaN in it)."""
    from fakes import tiny_segmenter_file
    from skyroute.experiments.segmentation import evaluate_real
    from skyroute.perception.load import load_segmenter

    root = make_real(tmp_path / "r", groups=("g1",), n=1)
    mask = root / "g1" / "masks" / "image_part_000.png"
    Image.fromarray(np.full((48, 56, 3), UNLAB, np.uint8)).save(mask)
    seg = load_segmenter(tiny_segmenter_file(tmp_path / "s.safetensors"))
    with pytest.raises(SkyrouteError, match="no labelled pixel to score"):
        evaluate_real(seg, str(root), samples=1, progress=False)


def test_a_file_where_a_dataset_folder_should_be_is_named_as_such(tmp_path):
    (tmp_path / "photo.png").write_bytes(b"x")
    with pytest.raises(SkyrouteError, match="photo.png is a file, not a dataset folder"):
        open_colour_dataset(tmp_path / "photo.png", "dubai")
    from skyroute.io.weights import resolve

    with pytest.raises(SkyrouteError, match="not a weights file"):
        resolve(tmp_path / "photo.png")
