"""The visible head: an amodal network that also labels what the camera sees
(`NetConfig.visible_head`, `training.visible_head`, `skyroute train visible-head`)."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from fakes import TINY_NET, tiny_segmenter_file
from skyroute.cli import main
from skyroute.errors import SkyrouteError
from skyroute.io.weights import load_weights, save_weights
from skyroute.perception import load_segmenter
from skyroute.perception.netconfig import NetConfig, param_shapes, without_visible_head
from skyroute.perception.network import SegNet, grow_classes
from skyroute.perception.noise import NoiseField
from skyroute.perception.predict import VISIBLE_SAMPLES, Segmenter
from skyroute.training.visible_head import add_visible_head, train_visible_head
from skyroute.world.dataset import make_dataset

pytestmark = pytest.mark.usefixtures("one_torch_thread")

VIS = replace(TINY_NET, visible_head=True, lean_field=True)


def settled(config, seed=0):
    """A random network of `config` with batch-norm statistics of two passes."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = SegNet(config)
        with torch.no_grad():
            for _ in range(2):
                net(torch.rand(2, config.in_channels, 32, 32) * 2 - 1,
                    generator=torch.Generator())
            net.ctx_head.weight.normal_(0.0, 2.0)
    return net.eval()


def mirrored(net):
    """`net`'s visible head set to compute its ground head exactly: `vis_dec` passes the
    (non-negative, post-ReLU) decoder features through, the two heads copy the ground's."""
    with torch.no_grad():
        c = net.vis_dec.weight.shape[0]
        net.vis_dec.weight.zero_()
        net.vis_dec.weight[:, :, 1, 1] = torch.eye(c)
        net.vis_dec.bias.zero_()
        net.vis_head.load_state_dict(net.head.state_dict())
        net.vis_ctx_head.load_state_dict(net.ctx_head.state_dict())
    return net


def test_config_round_trip_and_older_cards():
    assert NetConfig.from_dict(VIS.to_dict()) == VIS
    assert "visible_head" not in TINY_NET.to_dict()  # older cards stay as they were
    assert NetConfig.from_dict(TINY_NET.to_dict()).visible_head is False
    with pytest.raises(SkyrouteError, match="visible_head must be true or false"):
        NetConfig.from_dict({**VIS.to_dict(), "visible_head": "yes"})
    assert VIS.outputs == 2 * VIS.num_classes and TINY_NET.outputs == TINY_NET.num_classes
    shapes = param_shapes(VIS)
    assert set(shapes) - set(param_shapes(TINY_NET)) == {
        f"{h}.{p}" for h in ("vis_dec", "vis_head", "vis_ctx_head") for p in ("weight", "bias")}
    assert shapes == {k: tuple(v.shape) for k, v in SegNet(VIS).state_dict().items()}


def test_onnx_runtime_gives_the_torch_networks_two_heads(tmp_path):
    pytest.importorskip("onnxruntime")
    net = settled(VIS)
    with torch.no_grad():
        net.temperature.fill_(1.3)
    path = tmp_path / "vis.safetensors"
    save_weights(net.state_dict(), path, {"config": VIS.to_dict(), "target": "ground_labels"})
    x = np.random.default_rng(0).normal(size=(1, 5, 48, 64)).astype(np.float32)
    onnx = load_segmenter(path, runtime="onnx").runtime
    ref = load_segmenter(path, runtime="torch").runtime
    a, b = onnx.trunk(x), ref.trunk(x)
    assert a[0].shape == (1, 2 * VIS.num_classes, 48, 64)
    for got, want in zip(a, b, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(onnx.branch(a[1], a[2], 3, NoiseField(2)),
                               ref.branch(b[1], b[2], 3, NoiseField(2)), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("how", ["whole", "tiled", "resampled", "trunk pass"])
def test_a_head_that_mirrors_the_ground_gives_the_ground_as_visible(how):
    """The visible maps are the ground's of the first `VISIBLE_SAMPLES` samples (a
    dropout sample is keyed to its index, so they are the ground's of a shorter draw)."""
    net = mirrored(add_visible_head(settled(replace(VIS, visible_head=False))))
    seg = Segmenter(net, {"config": net.config.to_dict(), "gsd_range_m": [0.2, 0.3]},
                    **({"tile": 32, "overlap": 8} if how == "tiled" else {}))
    img = np.random.default_rng(1).integers(0, 256, (50, 70, 3), dtype=np.uint8)
    kw = {"resolution": 0.4} if how == "resampled" else {}
    n = VISIBLE_SAMPLES + 3
    if how == "trunk pass":
        once = seg.trunk_pass(img, **kw)
        pred, short = once.predict(n, 5, True), once.predict(VISIBLE_SAMPLES, 5)
    else:
        pred = seg.predict(img, samples=n, seed=5, keep_samples=True, **kw)
        short = seg.predict(img, samples=VISIBLE_SAMPLES, seed=5, **kw)
    vis = pred.visible
    assert vis is not None and vis.sample_probs is None and vis.visible is None
    assert pred.samples == n
    for name in ("mean_probs", "uncertainty", "entropy", "mutual_information"):
        np.testing.assert_allclose(getattr(vis, name), getattr(short, name), atol=1e-5,
                                   err_msg=name)
        assert not np.allclose(getattr(pred, name), getattr(short, name), atol=1e-5), name
    assert (vis.labels == short.labels).mean() > 0.999  # ties may fall either way


def test_adding_or_removing_a_head_leaves_the_ground_as_it_was():
    base = settled(replace(VIS, visible_head=False))
    big = add_visible_head(base, seed=3)
    img = np.random.default_rng(2).integers(0, 256, (40, 40, 3), dtype=np.uint8)
    a = Segmenter(base, {"config": base.config.to_dict()}).predict(img, samples=4, seed=1)
    b = Segmenter(big, {"config": big.config.to_dict()}).predict(img, samples=4, seed=1)
    assert a.visible is None and b.visible is not None
    np.testing.assert_array_equal(a.mean_probs, b.mean_probs)
    np.testing.assert_array_equal(a.uncertainty, b.uncertainty)
    assert not np.allclose(b.visible.mean_probs, b.mean_probs)  # a head of its own
    t, cfg = without_visible_head(big.state_dict(), big.config)
    assert cfg == base.config and t.keys() == base.state_dict().keys()
    with pytest.raises(SkyrouteError, match="already has a visible head"):
        add_visible_head(big)


def test_growing_the_class_table_grows_both_heads():
    net = SegNet(replace(VIS, num_classes=7))
    grown, cfg = grow_classes(net.state_dict(), net.config, 9)
    assert cfg.num_classes == 9 and cfg.visible_head
    for name in ("head", "ctx_head", "vis_head", "vis_ctx_head"):
        assert tuple(grown[f"{name}.weight"].shape)[0] == 9
    SegNet(cfg).load_state_dict(grown, strict=True)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("vh")
    make_dataset(root / "train", [0, 1, 2], size=64, progress=False)
    make_dataset(root / "val", [100000, 100001], size=64, progress=False)
    amodal = tiny_segmenter_file(root / "amodal.safetensors", seed=1, target="ground_labels",
                                 reproduce=["train it"])
    return root, amodal


def test_training_learns_the_visible_labels_and_writes_a_card(scenes):
    root, amodal = scenes
    out = root / "vis.safetensors"
    rec = train_visible_head(amodal, root / "train", root / "val", out, images=3, steps=60,
                             crop=32, batch=2, lr=1e-2, val_images=2, every=20,
                             command="skyroute train visible-head …")
    assert rec["history"][0]["step"] == 0 and rec["best_step"] > 0
    assert rec["val_miou"] > rec["history"][0]["val_miou"]  # better than where it began
    assert rec["fine_temperature"] > 0 and rec["branch_temperature"] > 0
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["visible_head"] == rec and card["config"]["visible_head"] is True
    assert card["reproduce"] == ["train it", "skyroute train visible-head …"]
    before, after = load_weights(amodal)[0], load_weights(out)[0]
    for key, value in before.items():  # the network itself is untouched
        torch.testing.assert_close(after[key], value)
    seg = load_segmenter(out)
    assert seg.config.visible_head and seg.predict(
        np.zeros((64, 64, 3), np.uint8), samples=2, seed=0).visible is not None
    again = root / "again.safetensors"  # from a file with a head: the head is replaced
    train_visible_head(out, root / "train", root / "val", again, images=3, steps=2, crop=32,
                       batch=1, val_images=1, every=1)
    assert load_segmenter(again).config.visible_head


def test_the_heads_temperatures_are_folded_under_the_networks_own(scenes, tmp_path,
                                                                  monkeypatch):
    """The runtimes divide every logit by the network's temperature (1.7 here); the head's
    own pair must come out as raw / 2 (fine) and raw / 0.5 (coarse). Two seeded runs give
    the same head; one folds (1.7, 1.7), which leaves raw / 1.7."""
    import skyroute.training.visible_head as vh

    root, _ = scenes
    amodal = tiny_segmenter_file(tmp_path / "t.safetensors", seed=1, temperature=1.7,
                                 target="ground_labels")
    outs = {}
    for pair in ((1.7, 1.7), (2.0, 0.5)):
        monkeypatch.setattr(vh, "_fit", lambda *a, pair=pair: (*pair, 1.0, 0.9))
        outs[pair] = tmp_path / f"{pair[1]}.safetensors"
        train_visible_head(amodal, root / "train", root / "val", outs[pair], images=2,
                           steps=3, crop=32, batch=1, val_images=1, every=3)
    k = VIS.num_classes
    x = np.random.default_rng(0).normal(size=(1, 3, 32, 48)).astype(np.float32)
    got = {}
    for pair, path in outs.items():
        rt = load_segmenter(path).runtime
        fine, f3, f4 = rt.trunk(x)
        got[pair] = fine, rt.branch(f3, f4, 2, NoiseField(3))
    (fine_a, coarse_a), (fine_b, coarse_b) = got[(1.7, 1.7)], got[(2.0, 0.5)]
    np.testing.assert_allclose(fine_b[:, :k], fine_a[:, :k], rtol=1e-5, atol=1e-6)  # ground
    np.testing.assert_allclose(fine_b[:, k:], fine_a[:, k:] * 1.7 / 2.0, rtol=1e-3, atol=1e-5)
    np.testing.assert_allclose(coarse_b[:, k:], coarse_a[:, k:] * 1.7 / 0.5, rtol=1e-3,
                               atol=1e-5)
    assert np.abs(coarse_a[:, k:]).max() > 0.1  # not all zeros


def test_the_command_refuses_what_it_cannot_use(scenes, tmp_path, capsys):
    root, amodal = scenes
    seg = tiny_segmenter_file(tmp_path / "seg.safetensors")  # predicts labels
    args = ["train", "visible-head", "--data", str(root / "train"), "--quiet",
            "--out", str(tmp_path / "o.safetensors"), "--steps", "1", "--crop", "32"]
    assert main([*args, "--weights", str(seg), "--val", str(root / "val")]) == 2
    assert "a visible head goes on an amodal network" in capsys.readouterr().err
    test = tmp_path / "test"
    make_dataset(test, [200000], size=64, progress=False)
    assert main([*args, "--weights", str(amodal), "--val", str(test)]) == 2
    assert "held-out (test) seeds" in capsys.readouterr().err
    assert main([*args, "--weights", str(amodal), "--val", str(root / "val"),
                 "--crop", "128"]) == 2
    assert "larger than an image" in capsys.readouterr().err
    args[3] = str(test)  # training on test scenes
    assert main([*args, "--weights", str(amodal), "--val", str(root / "val")]) == 2
    assert "held-out seeds" in capsys.readouterr().err
    assert not (tmp_path / "o.safetensors").exists()


def test_calibrate_refuses_a_network_with_a_head(scenes, tmp_path):
    """Calibration would rescale the ground's temperature under the head's folded one."""
    root, amodal = scenes
    from skyroute.training.calibrate import calibrate_file

    out = tmp_path / "vis.safetensors"
    train_visible_head(amodal, root / "train", root / "val", out, images=3, steps=2,
                       crop=32, batch=1, val_images=1, every=1)
    with pytest.raises(SkyrouteError, match="has a visible head"):
        calibrate_file(out, root / "val", tmp_path / "c.safetensors")


@pytest.mark.parametrize("mode", ["amodal", "auto"])
@pytest.mark.parametrize("unseen", [False, True])
def test_the_pipeline_takes_the_amodal_networks_own_view(tmp_path, mode, unseen):
    """With a visible head the amodal network's pass gives both maps. Auto then draws no
    segmenter samples, unless the amodal network never learnt some classes (the shipped
    one: water, bare ground), whose visible labels are then the segmenter's, as its
    ground labels are; the amodal mode's segmenter pass (tile by tile) scores the photo."""
    from skyroute.classes import NAMES
    from skyroute.pipeline import MASK_SAMPLES, Models, perceive

    seg = load_segmenter(tiny_segmenter_file(tmp_path / "seg.safetensors", seed=2))
    base = settled(replace(VIS, visible_head=False), seed=4)
    card = {"config": VIS.to_dict(), "target": "ground_labels"}
    if unseen:
        card |= {"classes": list(NAMES), "unseen_classes": ["water", "bare_ground"]}
    vis = Segmenter(add_visible_head(base, seed=1), card)
    with torch.no_grad():  # a head that says something of its own: the ground's, shifted
        net = mirrored(vis.net)
        net.vis_head.bias[NAMES.index("vegetation")] += 0.5
    branches = []
    run_branch = seg.runtime.branch
    seg.runtime.branch = lambda *a: (branches.append(a[2]), run_branch(*a))[1]
    photo = np.random.default_rng(4).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    r = perceive(photo, perception=mode, samples=4, seed=3,
                 models=Models(segmenter=seg, amodal=vis))
    own = vis.predict(photo, samples=4, seed=3)
    assert r.perception == "amodal"
    assert branches == ([] if mode == "auto" and not unseen else [MASK_SAMPLES])
    assert r.prediction.visible is None  # one place for it: the result's `visible`
    np.testing.assert_array_equal(r.mask, r.prediction.labels != r.visible.labels)
    assert r.mask.any() and not r.mask.all()
    if not unseen:
        np.testing.assert_array_equal(r.prediction.mean_probs, own.mean_probs)
        np.testing.assert_array_equal(r.visible.mean_probs, own.visible.mean_probs)
    else:  # the head's word on the classes it learnt, the segmenter's on the others
        k = NAMES.index("water")
        seen = seg.predict(photo, samples=MASK_SAMPLES, seed=3)
        np.testing.assert_allclose(r.visible.mean_probs[k:], seen.mean_probs[k:], atol=1e-6)
        learnt = r.visible.mean_probs[:k]
        np.testing.assert_allclose(learnt / learnt.sum(0), own.visible.mean_probs[:k]
                                   / own.visible.mean_probs[:k].sum(0), atol=1e-5)


def test_a_stand_in_amodal_network_needs_no_visible_field(tmp_path):
    """The protocol's Prediction has no `visible`: a user's own amodal network that returns
    only the protocol's fields still runs, with the segmenter's view beside it."""
    from types import SimpleNamespace

    from skyroute.pipeline import Models, perceive

    seg = load_segmenter(tiny_segmenter_file(tmp_path / "seg.safetensors", seed=2))

    class Bare:
        card = {}

        def predict(self, image, samples=20, seed=None, keep_samples=False, **kw):
            p = seg.predict(image, samples=samples, seed=seed)
            return SimpleNamespace(mean_probs=p.mean_probs, labels=p.labels,
                                   uncertainty=p.uncertainty, entropy=p.entropy,
                                   mutual_information=p.mutual_information,
                                   sample_probs=None, ood=None)

    photo = np.random.default_rng(5).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    r = perceive(photo, perception="amodal", samples=4, seed=3,
                 models=Models(segmenter=seg, amodal=Bare()))
    assert r.visible is not None and r.visible.labels.shape == photo.shape[:2]
