"""The partial-convolution network, its losses, its trainer, weights and the CLI."""

import json

import numpy as np
import pytest
import torch

from skyroute.cli import main
from skyroute.io.weights import save_weights
from skyroute.occlusion import load_inpainter
from skyroute.occlusion.pconv import (
    PartialConv2d,
    build,
    reconstruction_losses,
    total_variation,
)
from skyroute.training import inpainter as tr

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY = {"channels": [8, 8, 8, 8, 8], "dropout": 0.1, "kernel_first": 5}




def test_partial_conv_ignores_what_is_under_the_hole():
    torch.manual_seed(0)
    layer = PartialConv2d(3, 4, 3)
    m = torch.ones(1, 1, 8, 8)
    m[..., 2:6, 2:6] = 0
    x = torch.rand(1, 3, 8, 8)
    y = x.clone()
    y[..., 2:6, 2:6] = torch.rand(1, 3, 4, 4) * 100  # garbage under the hole
    out_x, m_x = layer(x, m)
    out_y, m_y = layer(y, m)
    torch.testing.assert_close(out_x, out_y)
    # Mask update: a window that saw any valid pixel becomes valid; the hole shrinks by one.
    assert m_x[..., 3:5, 3:5].sum() == 0 and m_x.sum() == 64 - 4


def test_partial_conv_renormalises_by_the_valid_share():
    layer = PartialConv2d(1, 1, 3)
    with torch.no_grad():
        layer.conv.weight.fill_(1.0 / 9)
        layer.conv.bias.zero_()
    x = torch.full((1, 1, 6, 6), 0.7)
    m = torch.zeros(1, 1, 6, 6)
    m[..., :, :2] = 1  # only two valid columns
    out, new_m = layer(x, m)
    # Wherever the window saw a valid pixel, a constant input gives the same constant back.
    torch.testing.assert_close(out[new_m.bool()], torch.full_like(out[new_m.bool()], 0.7))
    assert (out[~new_m.bool()] == 0).all()


def test_losses():
    t = torch.full((2, 3, 16, 16), 0.4)
    hole = torch.zeros(2, 1, 16, 16)
    hole[..., 4:10, 4:10] = 1
    zero = reconstruction_losses(t, t, hole)
    assert all(float(v) == 0 for v in zero.values())
    off = t.clone()
    off[..., 4:10, 4:10] += 0.5  # wrong only inside the hole
    loss = reconstruction_losses(off, t, hole)
    assert float(loss["hole"]) == pytest.approx(0.5, abs=1e-6)
    assert float(loss["valid"]) == 0
    assert float(total_variation(torch.full((1, 3, 8, 8), 0.3), torch.ones(1, 1, 8, 8))) == 0
    assert float(loss["tv"]) > 0  # the composite has an edge at the hole's border


def synthetic_samples(n=3, size=64, paired=False):
    rng = np.random.default_rng(0)
    out = []
    for _ in range(n):
        target = np.full((size, size, 3), (60, 140, 50), np.uint8)
        target[size // 3 : size // 2] = (90, 90, 95)
        image = target.copy()
        hole = np.zeros((size, size), bool)
        hole[size // 4 : size // 2, 10:30] = True
        image[hole] = rng.integers(150, 255, 3)
        out.append(tr.Sample(image, target, (hole,)) if paired else tr.Sample(target, target))
    return out


@pytest.mark.parametrize("mode", ["random", "paired"])
def test_training_is_seeded_and_leaves_global_rng_alone(mode):
    cfg = tr.TrainConfig(mode=mode, batch=2, crop=32, net=dict(TINY), gan_start=0.5)
    samples = synthetic_samples(paired=mode == "paired")
    state = torch.get_rng_state()
    a, hist = tr.train(samples, cfg, steps=4)
    b, _ = tr.train(samples, cfg, steps=4)
    assert torch.equal(state, torch.get_rng_state())
    assert hist["steps_done"] == 4 and "adv" in hist["losses"][-1]  # GAN on from step 2
    assert all(np.isfinite(v) for v in hist["losses"][-1].values())
    for k in a:
        torch.testing.assert_close(a[k], b[k])
    c, _ = tr.train(samples, tr.TrainConfig(**{**cfg.__dict__, "seed": 1}), steps=4)
    assert any(not torch.equal(a[k], c[k]) for k in a)
    build(TINY).load_state_dict(a)


def test_training_learns_a_flat_fill():
    """A few dozen steps on one colour must beat the untrained network inside the hole."""
    img = np.full((32, 32, 3), 100, np.uint8)
    samples = [tr.Sample(img, img)]
    cfg = tr.TrainConfig(mode="random", batch=4, crop=32, net=dict(TINY), w_adv=0, lr=3e-3)
    _, hist = tr.train(samples, cfg, steps=1)
    _, hist2 = tr.train(samples, cfg, steps=60)
    assert hist2["losses"][-1]["hole"] < 0.5 * hist["losses"][-1]["hole"]


def test_train_refuses_unknown_mode():
    with pytest.raises(Exception, match="mode"):
        tr.train(synthetic_samples(), tr.TrainConfig(mode="magic"), steps=1)


def test_weights_roundtrip_through_safetensors(tmp_path):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        net = build(TINY)
    path = save_weights(net.state_dict(), tmp_path / "inp.safetensors",
                        {"config": TINY, "mode": "random"})
    loaded = load_inpainter(path)
    assert loaded.card["mode"] == "random"
    for k, v in net.state_dict().items():
        np.testing.assert_array_equal(loaded.tensors[k], v.numpy())


def test_shipped_default_weights():
    """The default weights ship with the package, with a full model card."""
    inp = load_inpainter("default")
    for key in ("mode", "command", "seed", "data", "config", "history"):
        assert key in inp.card, key
    assert inp.card["mode"] in ("random", "paired")
    assert inp.card["command"].startswith("skyroute train inpaint")
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    hole = np.zeros((64, 64), bool)
    hole[20:40, 20:40] = True
    out = inp.inpaint(img, hole, seed=0)
    np.testing.assert_array_equal(out[~hole], img[~hole])


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from skyroute.world.dataset import make_dataset

    root = tmp_path_factory.mktemp("data")
    make_dataset(root / "train", [1, 2], size=64, progress=False)
    make_dataset(root / "test", [200000, 200001], size=64, progress=False)
    return root


def test_cli_train_and_evaluate(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "inp.safetensors"
    folders = [str(tiny_dataset / "train"), str(tiny_dataset / "test")]  # two, as allowed
    args = ["train", "inpaint", "--data", *folders, "--out", str(out), "--mode", "paired",
            "--steps", "3", "--batch", "2", "--crop", "64",
            "--val", str(tiny_dataset / "test"), "--val-scenes", "2", "--threads", "1"]
    # the test folder holds held-out seeds: refused before training, unless asked for
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "held-out seeds (e.g. 200000" in err[0] and not out.exists()
    code = main([*args, "--allow-test-seeds"])
    assert code == 0
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["allow_test_seeds"] is True and card["held_out_scenes"] == 4  # 2 data, 2 val
    assert card["command"].endswith(" --allow-test-seeds")
    assert card["history"]["steps_done"] == 3
    assert card["data"] == {"folders": folders, "scenes": 4, "seeds": [1, 200001]}
    assert f"--data {folders[0]} {folders[1]} " in card["command"]
    assert "--mode paired" in card["command"] and "--steps 3" in card["command"]
    assert np.isfinite(card["metrics_val"]["l1"])
    capsys.readouterr()
    code = main(["evaluate", "inpaint", "--data", str(tiny_dataset / "test"), "--weights",
                 str(out), "--segmenter", "none", "--methods", "none,mean,telea,pconv",
                 "--figure", str(tmp_path / "fig.png"), "--json", str(tmp_path / "r.json"),
                 "--threads", "1"])
    text = capsys.readouterr().out
    assert code == 0
    for m in ("none", "mean", "telea", "pconv"):
        assert f"\n{m} " in text
    rows = json.loads((tmp_path / "r.json").read_text())["rows"]
    assert [r["method"] for r in rows] == ["none", "mean", "telea", "pconv"]
    assert (tmp_path / "fig.png").stat().st_size > 1000
    code = main(["evaluate", "mask", "--data", str(tiny_dataset / "test"), "--kernels",
                 "camera,31", "--trees"])
    text = capsys.readouterr().out
    assert code == 0 and "recall" in text and "camera" in text


def test_cli_errors(tiny_dataset, tmp_path, capsys):
    assert main(["train", "inpaint", "--data", str(tiny_dataset / "train"), "--out",
                 str(tmp_path / "w.pt"), "--steps", "1"]) == 2
    assert "safetensors" in capsys.readouterr().err
    assert main(["evaluate", "mask", "--data", str(tiny_dataset / "test"), "--kernels",
                 "big"]) == 2
    assert main(["evaluate", "inpaint", "--data", str(tmp_path), "--segmenter", "none"]) == 2


def test_a_fresh_refining_network_starts_from_the_telea_fill():
    import cv2

    from skyroute.occlusion.inpainter import Inpainter

    net = Inpainter.from_module(build({**TINY, "base": "telea"}))
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    hole = np.zeros((64, 64), bool)
    hole[20:40, 10:50] = True
    telea = cv2.inpaint(img, hole.astype(np.uint8), 5, cv2.INPAINT_TELEA)
    np.testing.assert_array_equal(net.inpaint(img, hole, seed=0), np.where(
        hole[..., None], telea, img))
    # Trained a few steps, it moves away from the diffusion fill.
    cfg = tr.TrainConfig(mode="random", batch=2, crop=32, net={**TINY, "base": "telea"},
                         w_adv=0, lr=3e-3)
    state, _ = tr.train(synthetic_samples(), cfg, steps=5)
    trained = build({**TINY, "base": "telea"})
    trained.load_state_dict(state)
    fill = Inpainter.from_module(trained).inpaint(img, hole, seed=0)
    assert not np.array_equal(fill[hole], telea[hole])


def test_fine_tuning_starts_from_init_and_a_critic_adds_its_loss():
    cfg = tr.TrainConfig(mode="paired", batch=2, crop=32, net=dict(TINY), w_adv=0, lr=0.0,
                         w_seg=1.0)
    samples = [tr.Sample(s.image, s.target, s.holes, np.full(s.image.shape[:2], 3, np.uint8))
               for s in synthetic_samples(paired=True)]
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(5)
        start = build(TINY).state_dict()
        critic_net = torch.nn.Conv2d(3, 7, 1)
    state, hist = tr.train(samples, cfg, steps=2, init=start, critic=critic_net)
    for k in start:  # lr 0: the weights stay those it started from
        torch.testing.assert_close(state[k], start[k])
    seg = hist["losses"][-1]["seg"]
    assert np.isfinite(seg) and seg > 0
    _, plain = tr.train(samples, cfg, steps=2, init=start)
    assert "seg" not in plain["losses"][-1]


def test_random_mode_scores_the_critic_on_orthographic_labels():
    from types import SimpleNamespace

    img = np.full((32, 32, 3), 90, np.uint8)
    scene = SimpleNamespace(ortho_image=img, ortho_labels=np.zeros((32, 32), np.uint8))
    sample = tr.random_sample(scene)
    np.testing.assert_array_equal(sample.labels, scene.ortho_labels)
    cfg = tr.TrainConfig(mode="random", batch=2, crop=32, net=dict(TINY), w_adv=0, w_seg=1.0)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(5)
        critic_net = torch.nn.Conv2d(3, 7, 1)
    _, hist = tr.train([sample], cfg, steps=2, critic=critic_net)
    assert np.isfinite(hist["losses"][-1]["seg"])
    # A scene without labels gives the critic nothing to judge, and no NaN.
    bare = tr.random_sample(SimpleNamespace(ortho_image=img))
    _, hist = tr.train([bare], cfg, steps=2, critic=critic_net)
    assert "seg" not in hist["losses"][-1] and np.isfinite(hist["losses"][-1]["hole"])


def test_navigable_loss_ignores_confusions_a_route_does_not_care_about():
    from skyroute.classes import id_of

    road, lane, side, grass = (id_of(n) for n in ("road", "lane_marking", "sidewalk",
                                                   "vegetation"))
    logits = torch.full((1, 7, 1, 3), -10.0)
    logits[0, lane, 0, 0] = 10.0  # says marking where the truth is road: still navigable
    logits[0, side, 0, 1] = 10.0  # says sidewalk where the truth is grass: still not
    logits[0, road, 0, 2] = 10.0  # says road where the truth is grass: wrong
    lab = torch.tensor([[[road, grass, grass]]])
    per_pixel = [float(tr.navigable_loss(logits[..., i:i + 1], lab[..., i:i + 1]))
                 for i in range(3)]
    assert per_pixel[0] < 1e-3 and per_pixel[1] < 1e-3 and per_pixel[2] > 10
    ignored = torch.tensor([[[road, grass, 255]]])
    assert float(tr.navigable_loss(logits, ignored)) < 1e-3  # the wrong pixel is not judged
    # The 7-class loss, by contrast, charges the harmless confusions too.
    ce = torch.nn.functional.cross_entropy(logits[..., :2], lab[..., :2])
    assert float(ce) > 10


def test_paired_sample_holes_choice():
    from skyroute.world import make_scene

    scene = make_scene(3, size=64)
    both = tr.paired_sample(scene)
    hidden = tr.paired_sample(scene, holes="hidden")
    auto = tr.paired_sample(scene, holes="auto")
    assert len(both.holes) == 2 and len(hidden.holes) == len(auto.holes) == 1
    np.testing.assert_array_equal(hidden.holes[0], both.holes[0])
    np.testing.assert_array_equal(auto.holes[0], both.holes[1])
    from skyroute.classes import id_of

    truth = scene.occluded & (scene.ground_labels != id_of("building"))
    np.testing.assert_array_equal(hidden.holes[0], truth)
    with pytest.raises(Exception, match="holes"):
        tr.paired_sample(scene, holes="some")
