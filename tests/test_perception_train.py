"""Perception: augmentation, metrics, a tiny training run and the CLI (the dataset reader is
tested in test_datasets.py)."""

import json

import numpy as np
import pytest
import torch
from PIL import Image

from fakes import TINY, make_folder
from skyroute.classes import NUM_CLASSES
from skyroute.cli import main
from skyroute.datasets.segmentation import open_folder
from skyroute.errors import SkyrouteError
from skyroute.perception import load_segmenter
from skyroute.perception.metrics import CalibrationBins, auroc, confusion, iou_from_confusion
from skyroute.perception.network import NetConfig
from skyroute.training.augment import augment_crop
from skyroute.training.segmenter import TrainConfig, train_segmenter

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# -- augmentation -------------------------------------------------------------------------------
def test_augmented_crops_keep_labels_and_image_range():
    rng = np.random.default_rng(0)
    labels = np.zeros((60, 50), np.uint8)
    labels[10:30, 5:40] = 3
    image = np.repeat((labels * 60)[..., None], 3, axis=2).astype(np.uint8)
    seen = set()
    for _ in range(20):
        img, lab = augment_crop(image, labels, 32, rng)
        assert img.shape == (3, 32, 32) and img.dtype == torch.float32
        assert lab.shape == (32, 32) and lab.dtype == torch.int64
        assert 0 <= float(img.min()) and float(img.max()) <= 255
        seen |= set(torch.unique(lab).tolist())
    assert seen == {0, 3}
    # smaller than the crop: scaled up, not an error
    img, lab = augment_crop(image[:20, :20], labels[:20, :20], 32, rng)
    assert img.shape == (3, 32, 32) and lab.shape == (32, 32)


def test_augmentation_is_seeded():
    labels = np.random.default_rng(1).integers(0, NUM_CLASSES, (40, 40)).astype(np.uint8)
    image = np.random.default_rng(2).integers(0, 256, (40, 40, 3)).astype(np.uint8)
    a = augment_crop(image, labels, 16, np.random.default_rng(7))
    b = augment_crop(image, labels, 16, np.random.default_rng(7))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


# -- metrics ------------------------------------------------------------------------------------
def test_iou_from_a_known_confusion():
    truth = np.array([0, 0, 1, 1, 2])
    pred = np.array([0, 1, 1, 1, 0])
    cm = confusion(truth, pred, k=4)
    assert cm.sum() == 5 and cm[0, 1] == 1 and cm[2, 0] == 1
    iou = iou_from_confusion(cm)
    np.testing.assert_allclose(iou[:3], [1 / 3, 2 / 3, 0.0])
    assert np.isnan(iou[3])


def test_ece_is_zero_when_calibrated_and_large_when_overconfident():
    truth = np.array([[0, 0, 0, 1]])
    probs = np.zeros((2, 1, 4))
    probs[0], probs[1] = 0.75, 0.25  # says class 0 with 75%, right 3 of 4 times
    cb = CalibrationBins()
    cb.add(probs, truth)
    assert cb.ece() == pytest.approx(0.0, abs=1e-12)
    probs[0], probs[1] = 1.0, 0.0
    cb = CalibrationBins()
    cb.add(probs, truth)
    assert cb.ece() == pytest.approx(0.25)


def test_auroc_matches_pairwise_counting_with_ties():
    rng = np.random.default_rng(0)
    scores = rng.integers(0, 5, 200).astype(float)
    pos = rng.random(200) < 0.3
    p, n = scores[pos], scores[~pos]
    brute = ((p[:, None] > n[None]).sum() + 0.5 * (p[:, None] == n[None]).sum()) / (
        p.size * n.size
    )
    assert auroc(scores, pos) == pytest.approx(brute)
    assert auroc(np.arange(10.0), np.arange(10) >= 5) == 1.0
    assert auroc(-np.arange(10.0), np.arange(10) >= 5) == 0.0
    assert np.isnan(auroc(np.ones(3), np.zeros(3, bool)))


# -- training -----------------------------------------------------------------------------------
def tiny_config(**kw):
    base = dict(epochs=2, batch=2, crop=32, steps_per_epoch=3, lr=1e-2, precision="fp32",
                val_limit=2, calib_samples=2)
    return TrainConfig(**{**base, **kw})


def test_tiny_training_run_saves_a_loadable_best_checkpoint(tmp_path):
    data = make_folder(tmp_path / "train", n=6)
    val = make_folder(tmp_path / "val", n=2, seed=5)
    out = tmp_path / "w" / "seg.safetensors"
    card = train_segmenter(data, out, val=val, config=tiny_config(), net_config=TINY,
                           command="skyroute train segment (test)", progress=False,
                           log=lambda m: None)
    assert out.is_file() and out.with_suffix(".json").is_file()
    saved = json.loads(out.with_suffix(".json").read_text())
    assert saved["command"] == "skyroute train segment (test)"
    assert [h["epoch"] for h in saved["history"]] == [1, 2]
    assert saved["training"]["train_images"] == 6 and saved["training"]["val_images"] == 2
    assert 0.4 <= saved["metrics"]["temperature"] <= 3.0
    best = max(h["val_miou"] for h in saved["history"])
    assert saved["metrics"]["val_miou_deterministic"] == pytest.approx(best, abs=1e-4)
    assert card["metrics"] == saved["metrics"]
    seg = load_segmenter(out)
    assert float(seg.net.temperature) == pytest.approx(saved["metrics"]["temperature"])
    image, _ = open_folder(val).load(0)
    p = seg.predict(image, samples=3, seed=0)
    assert p.labels.shape == image.shape[:2]


def _with_seeds(root, seeds):
    """Give a folder's scenes synthetic seeds (scenes/NAME.json), as `dataset make` does."""
    names = open_folder(root).names
    (root / "scenes").mkdir()
    for name, seed in zip(names, seeds, strict=True):
        (root / "scenes" / f"{name}.json").write_text(json.dumps({"seed": seed}))
    return root


def test_held_out_seeds_are_refused_unless_allowed(tmp_path, capsys):
    train = _with_seeds(make_folder(tmp_path / "train", n=3), [5, 6, 200_007])
    reserved = _with_seeds(make_folder(tmp_path / "val", n=2, seed=5), [1_000_000, 7])
    clean = _with_seeds(make_folder(tmp_path / "clean", n=3, seed=2), [1, 2, 100_003])
    out = tmp_path / "m.safetensors"
    kw = dict(config=tiny_config(epochs=1, calibrate=False), net_config=TINY, progress=False,
              log=lambda m: None)
    with pytest.raises(SkyrouteError, match=r"training data .* held-out seeds \(e.g. 200007"):
        train_segmenter(train, out, **kw)
    with pytest.raises(SkyrouteError, match=r"validation data .* \(e.g. 1000000, outside"):
        train_segmenter(clean, out, val=reserved, **kw)
    assert not out.exists()
    rc = main(["train", "segment", "--data", str(train), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--allow-test-seeds" in err[0] and not out.exists()
    card = train_segmenter(train, out, val=reserved, allow_test_seeds=True, **kw)
    assert card["training"]["allow_test_seeds"] is True
    assert card["training"]["held_out_scenes"] == 2  # 200007 in training, 1000000 in val
    saved = json.loads(out.with_suffix(".json").read_text())["training"]
    assert saved["allow_test_seeds"] is True and saved["held_out_scenes"] == 2
    card = train_segmenter(clean, out, **kw)  # validation seeds are fine for training
    assert card["training"]["allow_test_seeds"] is False
    assert card["training"]["held_out_scenes"] == 0


def test_training_is_seeded_and_learns_something(tmp_path):
    data = make_folder(tmp_path / "train", n=6)
    cfg = tiny_config(epochs=1, steps_per_epoch=2, calibrate=False)
    outs = []
    for i, seed in enumerate((3, 3, 4)):
        out = tmp_path / f"m{i}.safetensors"
        train_segmenter(data, out, config=TrainConfig(**{**cfg.__dict__, "seed": seed}),
                        net_config=TINY, progress=False, log=lambda m: None)
        outs.append(load_segmenter(out).net.state_dict())
    assert all(torch.equal(outs[0][k], outs[1][k]) for k in outs[0])
    assert not all(torch.equal(outs[0][k], outs[2][k]) for k in outs[0])
    # a few more steps on this easy data separate the two classes
    out = tmp_path / "longer.safetensors"
    card = train_segmenter(data, out, config=tiny_config(epochs=3, steps_per_epoch=8,
                                                         calibrate=False),
                           net_config=TINY, progress=False, log=lambda m: None)
    assert card["history"][-1]["loss"] < card["history"][0]["loss"]


def test_training_can_start_from_a_checkpoint(tmp_path):
    data = make_folder(tmp_path / "train", n=4)
    first = tmp_path / "first.safetensors"
    cfg = tiny_config(epochs=1, steps_per_epoch=2, calibrate=False)
    train_segmenter(data, first, config=cfg, net_config=TINY, command="stage 1",
                    progress=False, log=lambda m: None)
    # lr so small that one step leaves the weights where they started
    card = train_segmenter(data, tmp_path / "second.safetensors",
                           config=tiny_config(epochs=1, steps_per_epoch=1, lr=1e-12,
                                              calibrate=False),
                           init=first, progress=False, log=lambda m: None)
    assert card["training"]["init"]["command"] == "stage 1"
    assert card["training"]["init"]["sha256"] == json.loads(
        first.with_suffix(".json").read_text())["sha256"]
    a = load_segmenter(first).net.state_dict()
    b = load_segmenter(tmp_path / "second.safetensors").net.state_dict()
    conv = "enc2.1.0.weight"
    assert torch.allclose(a[conv], b[conv], atol=1e-8)
    with pytest.raises(SkyrouteError, match="network config"):
        train_segmenter(data, tmp_path / "third.safetensors", config=cfg, init=first,
                        net_config=NetConfig(), progress=False, log=lambda m: None)


def test_bad_training_settings_are_clear_errors(tmp_path):
    data = make_folder(tmp_path / "train", n=2)
    with pytest.raises(SkyrouteError, match="multiple of 16"):
        train_segmenter(data, tmp_path / "m.safetensors", config=tiny_config(crop=30))
    with pytest.raises(SkyrouteError, match=".safetensors"):
        train_segmenter(data, tmp_path / "m.pt", config=tiny_config())
    one = make_folder(tmp_path / "one", n=1)
    with pytest.raises(SkyrouteError, match="at least 2"):
        train_segmenter(one, tmp_path / "m.safetensors", config=tiny_config())


def add_ground(root, hidden_rows=slice(0, 8)):
    """Make a folder synthetic-like: ground_labels with the squares' top rows hidden road,
    and occluded/ masks marking them."""
    (root / "ground_labels").mkdir()
    (root / "occluded").mkdir()
    for p in sorted((root / "labels").iterdir()):
        lab = np.asarray(Image.open(p)).copy()
        occ = np.zeros(lab.shape, np.uint8)
        rows, cols = np.nonzero(lab == 5)
        r0 = rows.min()
        band = (slice(r0, r0 + 4), slice(cols.min(), cols.max() + 1))
        occ[band] = 255
        lab[band] = 0  # under the top of the square lies road
        Image.fromarray(lab).save(root / "ground_labels" / p.name)
        Image.fromarray(occ).save(root / "occluded" / p.name)
    return root


def test_amodal_training_reads_ground_labels_and_scores_hidden_ground(tmp_path):
    data = add_ground(make_folder(tmp_path / "train", n=4))
    val = add_ground(make_folder(tmp_path / "val", n=2, seed=5))
    folder = open_folder(data, "ground_labels")
    _, ground = folder.load(0)
    _, seen = open_folder(data).load(0)
    occ = folder.load_occluded(0)
    assert occ.any() and (ground[occ] == 0).all() and (seen[occ] == 5).all()
    out = tmp_path / "amodal.safetensors"
    card = train_segmenter(data, out, val=val,
                           config=tiny_config(target="ground_labels", hidden_weight=3.0),
                           net_config=TINY, progress=False, log=lambda m: None)
    assert card["kind"] == "amodal" and card["target"] == "ground_labels"
    assert card["training"]["hidden_weight"] == 3.0
    hist = card["history"]
    assert all(0.0 <= h["val_hidden_nav_iou"] <= 1.0 for h in hist)
    assert card["metrics"]["val_hidden_nav_iou"] in [h["val_hidden_nav_iou"] for h in hist]
    with pytest.raises(SkyrouteError, match="no ground_labels/"):
        open_folder(make_folder(tmp_path / "plain", n=1), "ground_labels")
    with pytest.raises(SkyrouteError, match="hidden_weight"):
        train_segmenter(data, out, config=tiny_config(hidden_weight=0.0))


def test_augmentation_moves_an_extra_map_with_the_labels():
    rng_a, rng_b = np.random.default_rng(4), np.random.default_rng(4)
    labels = np.random.default_rng(1).integers(0, NUM_CLASSES, (40, 40)).astype(np.uint8)
    image = np.random.default_rng(2).integers(0, 256, (40, 40, 3)).astype(np.uint8)
    img, lab, extra = augment_crop(image, labels, 16, rng_a, extra=labels)
    img2, lab2 = augment_crop(image, labels, 16, rng_b)
    assert torch.equal(extra, lab) and torch.equal(lab, lab2) and torch.equal(img, img2)


# -- CLI ----------------------------------------------------------------------------------------
def test_cli_trains_and_evaluates(tmp_path, capsys):
    data = make_folder(tmp_path / "train", n=4)
    test = make_folder(tmp_path / "test", n=2, seed=9)
    out = tmp_path / "cli.safetensors"
    rc = main(["train", "segment", "--data", str(data), "--out", str(out), "--epochs", "1",
               "--steps-per-epoch", "2", "--batch", "2", "--crop", "32", "--precision", "fp32",
               "--quiet", "--threads", "1"])
    assert rc == 0 and out.is_file()
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["command"].startswith("skyroute ") and card["config"]["widths"]
    report = tmp_path / "r.json"
    rc = main(["evaluate", "segment", "--data", str(test), "--weights", str(out),
               "--samples", "3", "--no-timing", "--quiet", "--json", str(report),
               "--write-card", "--threads", "1", "--figure", str(tmp_path / "f.png")])
    text = capsys.readouterr().out
    assert rc == 0 and "mIoU" in text and "AUROC" in text and "building" in text
    assert (tmp_path / "f.png").stat().st_size > 0
    r = json.loads(report.read_text())
    assert r["images"] == 2 and 0.0 <= r["miou"] <= 1.0 and 0.0 <= r["ece"] <= 1.0
    assert json.loads(out.with_suffix(".json").read_text())["test_metrics"]["miou"] == r["miou"]
    load_segmenter(out)  # writing the figures into the card keeps the weights loadable


def test_cli_errors_are_one_line(tmp_path, capsys):
    rc = main(["train", "segment", "--data", str(tmp_path / "none"), "--out",
               str(tmp_path / "x.safetensors"), "--quiet"])
    assert rc == 2 and "skyroute: error: dataset folder not found" in capsys.readouterr().err
    rc = main(["evaluate", "segment", "--data", str(tmp_path), "--weights",
               str(tmp_path / "none.safetensors"), "--quiet"])
    assert rc == 2 and "weights file not found" in capsys.readouterr().err


def test_context_blocks_grow_a_trained_network_without_changing_it(tmp_path):
    from dataclasses import replace

    from skyroute.perception.network import SegNet

    data = make_folder(tmp_path / "train", n=4)
    first = tmp_path / "first.safetensors"
    train_segmenter(data, first, config=tiny_config(epochs=1, steps_per_epoch=1,
                                                    calibrate=False),
                    net_config=TINY, progress=False, log=lambda m: None)
    small = load_segmenter(first).net
    big = SegNet(replace(TINY, context_blocks=2)).eval()
    missing, unexpected = big.load_state_dict(small.state_dict(), strict=False)
    assert missing and all(k.startswith("context.") for k in missing) and not unexpected
    x = torch.rand(1, 3, 32, 32)
    with torch.inference_mode():
        assert torch.allclose(small(x, p=0.0), big(x, p=0.0), atol=1e-6)
    # and training from it records the grown config
    card = train_segmenter(data, tmp_path / "grown.safetensors",
                           config=tiny_config(epochs=1, steps_per_epoch=1, calibrate=False),
                           net_config=replace(TINY, context_blocks=2), init=first,
                           progress=False, log=lambda m: None)
    assert card["config"]["context_blocks"] == 2
    assert load_segmenter(tmp_path / "grown.safetensors").net.config.context_blocks == 2


def test_amodal_training_keeps_a_checkpoint_when_validation_shows_no_hidden_ground(tmp_path):
    data = add_ground(make_folder(tmp_path / "train", n=4))
    val = add_ground(make_folder(tmp_path / "val", n=2, seed=5))
    for p in (val / "occluded").iterdir():  # nothing hidden: the hidden IoU is undefined
        Image.fromarray(np.zeros((40, 48), np.uint8)).save(p)
    out = tmp_path / "amodal.safetensors"
    card = train_segmenter(data, out, val=val,
                           config=tiny_config(target="ground_labels", calibrate=False),
                           net_config=TINY, progress=False, log=lambda m: None)
    assert out.is_file() and card["metrics"]["best_epoch"] in (1, 2)
    assert all(np.isnan(h["val_hidden_nav_iou"]) for h in card["history"])


# -- lean field: each pixel's offset from the nadir ---------------------------------------------
@pytest.mark.parametrize("seed", range(8))
def test_lean_field_follows_the_crop_geometry(seed):
    from skyroute.perception.network import LEAN_SCALE

    # labels encode each pixel's original position, so the crop says where it came from
    h, w = 48, 64
    pos = (np.arange(h)[:, None] * w + np.arange(w)[None, :]).astype(np.int64)
    image = np.zeros((h, w, 3), np.uint8)
    nadir = (10.0, 41.0)
    for scale, crop in (((1.0, 1.0), 32), ((2.0, 2.0), 48)):
        rng = np.random.default_rng(seed)
        _, lab, field = augment_crop(image, pos, crop, rng, scale, nadir=nadir)
        r, c = np.divmod(lab.numpy(), w)
        f = crop / max(8, min(round(crop / scale[0]), h, w))  # how much the window grew
        dist_before = np.hypot(r - nadir[0], c - nadir[1]) * f
        dist_after = np.hypot(*field.numpy()) * LEAN_SCALE
        # the same distance from the nadir after crop, flip and rotation (nearest-pixel
        # labels place a pixel within half an input pixel)
        assert np.abs(dist_after - dist_before).max() <= 0.75 * f + 1e-4
        # and a pure translation of the pixel grid, as `lean_field` gives at prediction
        gx, gy = np.gradient(field[0].numpy(), axis=1), np.gradient(field[1].numpy(), axis=0)
        assert np.allclose(gx, 1 / LEAN_SCALE) and np.allclose(gy, 1 / LEAN_SCALE)


def test_lean_field_draws_nothing_random_and_grows_a_trained_network(tmp_path):
    from dataclasses import replace

    from skyroute.perception.network import grow_inputs, lean_field, with_field

    image = np.random.default_rng(0).integers(0, 255, (40, 40, 3), dtype=np.uint8)
    labels = np.zeros((40, 40), np.int64)
    a = augment_crop(image, labels, 16, np.random.default_rng(3))
    b = augment_crop(image, labels, 16, np.random.default_rng(3), nadir=(20.0, 20.0))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]) and len(b) == 3

    data = make_folder(tmp_path / "train", n=4)
    (data / "scenes").mkdir()  # whole synthetic photos: what --lean-field trains on
    for k, image in enumerate(sorted((data / "images").iterdir())):
        (data / "scenes" / f"{image.stem}.json").write_text(json.dumps({"seed": k}))
    first = tmp_path / "first.safetensors"
    train_segmenter(data, first, config=tiny_config(epochs=1, steps_per_epoch=1,
                                                    calibrate=False),
                    net_config=TINY, progress=False, log=lambda m: None)
    small = load_segmenter(first).net
    from skyroute.perception.network import SegNet

    tensors, cfg = grow_inputs(small.state_dict(), small.config)
    big = SegNet(cfg).eval()
    big.load_state_dict(tensors)
    x = torch.rand(1, 3, 32, 32)
    field = lean_field((32, 32), (5.0, 30.0))
    with torch.inference_mode():  # zero weights on the new inputs: the same network
        assert torch.allclose(small(x, p=0.0), big(with_field(x, cfg, field), p=0.0),
                              atol=1e-6)
    card = train_segmenter(data, tmp_path / "lean.safetensors",
                           config=tiny_config(epochs=1, steps_per_epoch=2, calibrate=False),
                           net_config=replace(TINY, lean_field=True), init=first,
                           progress=False, log=lambda m: None)
    assert card["config"]["lean_field"] is True
    with pytest.raises(SkyrouteError, match="no scenes/ records"):  # a user's own photos
        train_segmenter(make_folder(tmp_path / "own", n=3), tmp_path / "x.safetensors",
                        config=tiny_config(epochs=1, steps_per_epoch=1, calibrate=False),
                        net_config=replace(TINY, lean_field=True), progress=False,
                        log=lambda m: None)
    seg = load_segmenter(tmp_path / "lean.safetensors")
    photo = np.random.default_rng(1).integers(0, 255, (48, 40, 3), dtype=np.uint8)
    persp = seg.predict(photo, samples=2, seed=0)
    ortho = seg.predict(photo, samples=2, seed=0, nadir=None)
    corner = seg.predict(photo, samples=2, seed=0, nadir=(0.0, 0.0))
    assert persp.mean_probs.shape == ortho.mean_probs.shape == (seg.num_classes, 48, 40)
    assert np.abs(persp.mean_probs - ortho.mean_probs).max() > 1e-5  # the field is read
    assert np.abs(persp.mean_probs - corner.mean_probs).max() > 1e-5
    centre = seg.predict(photo, samples=2, seed=0, nadir=(23.5, 19.5))
    np.testing.assert_array_equal(persp.mean_probs, centre.mean_probs)
    # a list is a point too, also where the photo is resampled first (resolution)
    big = np.random.default_rng(2).integers(0, 255, (160, 192, 3), dtype=np.uint8)
    assert seg.resample_factor(0.1) < 0.75  # so 0.1 m/px is segmented at a smaller size
    for res in (None, 0.1):
        a_ = seg.predict(big, samples=2, seed=0, nadir=(5.0, 6.0), resolution=res)
        b_ = seg.predict(big, samples=2, seed=0, nadir=[5.0, 6.0], resolution=res)
        np.testing.assert_array_equal(a_.mean_probs, b_.mean_probs)
    with pytest.raises(SkyrouteError, match="nadir must be"):
        seg.predict(photo, samples=2, nadir=("a", "b"), resolution=0.1)
    with pytest.raises(SkyrouteError, match="nadir must be"):
        seg.predict(photo, samples=2, nadir="middle")
    # a network without the field ignores the nadir
    plain = load_segmenter(first)
    assert np.array_equal(plain.predict(photo, samples=2, seed=0).mean_probs,
                          plain.predict(photo, samples=2, seed=0, nadir=None).mean_probs)


def test_a_tile_gets_the_lean_field_of_its_place_in_the_photo():
    from dataclasses import replace

    from skyroute.perception.network import network_input

    cfg = replace(TINY, lean_field=True)
    x = torch.rand(1, 3, 64, 96) * 255
    nadir = (31.5, 47.5)
    whole = network_input(x, cfg, nadir)
    for r0, c0 in ((0, 0), (16, 32), (32, 64)):
        tile = network_input(x[..., r0:r0 + 32, c0:c0 + 32], cfg, nadir, (r0, c0))
        torch.testing.assert_close(tile, whole[..., r0:r0 + 32, c0:c0 + 32])
    assert network_input(x, cfg, None)[:, 3:].abs().max() == 0  # orthographic: no lean


def test_card_names_the_classes_training_never_saw_and_the_pipeline_fills_them(tmp_path):
    from types import SimpleNamespace

    from skyroute.classes import NAMES
    from skyroute.pipeline.modes.amodal import trained_classes

    data = make_folder(tmp_path / "train", n=3)  # road (0) and building (5) only
    card = train_segmenter(data, tmp_path / "m.safetensors",
                           config=tiny_config(epochs=1, steps_per_epoch=1, calibrate=False),
                           net_config=TINY, progress=False, log=lambda m: None)
    assert card["unseen_classes"] == [n for k, n in enumerate(NAMES) if k not in (0, 5)]
    # only a trailing run of unseen classes can come from another model (ids are appended)
    assert trained_classes(load_segmenter(tmp_path / "m.safetensors")) == 6
    late = SimpleNamespace(card={"classes": list(NAMES), "unseen_classes": ["water"]})
    assert trained_classes(late) == len(NAMES)  # bare_ground, the last, was seen
    both = SimpleNamespace(card={"classes": list(NAMES),
                                 "unseen_classes": ["water", "bare_ground"]})
    assert trained_classes(both) == len(NAMES) - 2
    assert trained_classes(SimpleNamespace()) == len(NAMES)
