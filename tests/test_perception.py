"""Perception: MC-dropout prediction, its maps, input checks and weights loading."""

import json

import numpy as np
import pytest
import torch

from skyroute.classes import NAMES, NUM_CLASSES
from skyroute.errors import SkyrouteError
from skyroute.io.weights import save_weights, sha256_of
from skyroute.perception import Prediction, Segmenter, as_rgb, load_segmenter
from skyroute.perception.network import NetConfig, SegNet

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY = NetConfig(widths=(4, 4, 8, 8, 8), branch_width=4, dropout=0.3)




def tiny_segmenter(seed: int = 0, **kw) -> Segmenter:
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = SegNet(TINY)
        # give BatchNorm real statistics (as training would) and the branch some weight,
        # so that dropout changes the probabilities visibly
        with torch.no_grad():
            net.ctx_head.weight.normal_(0.0, 2.0)
            for _ in range(3):
                net(torch.rand(2, 3, 32, 32) * 2 - 1, generator=torch.Generator())
    net.eval()
    return Segmenter(net, {"config": TINY.to_dict(), "classes": list(NAMES)}, **kw)


@pytest.fixture(scope="module")
def seg():
    return tiny_segmenter()


@pytest.fixture(scope="module")
def image():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    img[:, :20] = (120, 120, 120)  # a flat region beside a noisy one
    return img


def test_prediction_maps_have_the_documented_shapes_and_ranges(seg, image):
    p = seg.predict(image, samples=6, seed=3)
    assert isinstance(p, Prediction)
    assert p.mean_probs.shape == (NUM_CLASSES, 37, 53) and p.mean_probs.dtype == np.float32
    assert p.labels.shape == (37, 53) and p.labels.dtype == np.uint8
    for m in (p.uncertainty, p.entropy, p.mutual_information):
        assert m.shape == (37, 53) and m.dtype == np.float32 and np.all(m >= 0)
    np.testing.assert_allclose(p.mean_probs.sum(0), 1.0, atol=1e-5)
    np.testing.assert_array_equal(p.labels, p.mean_probs.argmax(0))
    assert np.all(p.mutual_information <= p.entropy + 1e-5)
    assert p.sample_probs is None and p.samples is None
    assert p.uncertainty.max() > 1e-6  # dropout really samples


def test_uncertainty_is_the_papers_variance_over_samples_averaged_over_classes(seg, image):
    p = seg.predict(image, samples=7, seed=11, keep_samples=True)
    s = p.sample_probs
    assert s.shape == (7, NUM_CLASSES, 37, 53) and s.dtype == np.float32
    np.testing.assert_allclose(p.mean_probs, s.mean(0), atol=1e-6)
    np.testing.assert_allclose(p.uncertainty, np.var(s, axis=0).mean(axis=0), atol=1e-7)
    mean = s.mean(0)
    ent = -(mean * np.log(np.clip(mean, 1e-30, None))).sum(0)
    np.testing.assert_allclose(p.entropy, ent, atol=1e-4)
    per_sample = -(s * np.log(np.clip(s, 1e-30, None))).sum(1).mean(0)
    np.testing.assert_allclose(p.mutual_information, np.clip(ent - per_sample, 0, None),
                               atol=1e-4)


def test_one_sample_has_no_variance(seg, image):
    p = seg.predict(image, samples=1, seed=0)
    assert np.all(p.uncertainty == 0)
    assert np.all(p.mutual_information < 1e-5)


def test_same_seed_same_samples_and_no_global_rng_use(seg, image):
    torch_state = torch.get_rng_state()
    np_state = np.random.get_state()[1].copy()  # noqa: NPY002 (checking it is untouched)
    a = seg.predict(image, samples=4, seed=5, keep_samples=True)
    b = seg.predict(image, samples=4, seed=5, keep_samples=True)
    c = seg.predict(image, samples=4, seed=6, keep_samples=True)
    seg.predict(image, samples=2)  # seed=None: fresh OS randomness, still no global state
    np.testing.assert_array_equal(a.sample_probs, b.sample_probs)
    np.testing.assert_array_equal(a.uncertainty, b.uncertainty)
    assert not np.array_equal(a.sample_probs, c.sample_probs)
    assert torch.equal(torch.get_rng_state(), torch_state)
    np.testing.assert_array_equal(np.random.get_state()[1], np_state)  # noqa: NPY002


def test_trunk_runs_once_and_only_the_branch_is_sampled(image):
    seg = tiny_segmenter()
    calls = {"trunk": 0, "branch": []}
    trunk, branch = seg.net.trunk, seg.net.branch

    def counting_trunk(x):
        calls["trunk"] += 1
        return trunk(x)

    def counting_branch(f3, f4, n, gen, p=None):
        calls["branch"].append(n)
        return branch(f3, f4, n, gen, p)

    seg.net.trunk, seg.net.branch = counting_trunk, counting_branch
    seg.predict(image, samples=20, seed=0)
    assert calls == {"trunk": 1, "branch": [20]}


@pytest.mark.parametrize("shape", [(1, 1), (16, 16), (17, 31), (5, 64)])
def test_any_size_is_padded_and_cropped_back(seg, shape):
    img = np.full((*shape, 3), 90, np.uint8)
    p = seg.predict(img, samples=2, seed=0)
    assert p.mean_probs.shape == (NUM_CLASSES, *shape)


def test_grayscale_and_rgba_are_converted(seg, image):
    gray = image[:, :, 0]
    np.testing.assert_array_equal(as_rgb(gray), np.repeat(gray[:, :, None], 3, axis=2))
    np.testing.assert_array_equal(as_rgb(gray[:, :, None]), as_rgb(gray))
    rgba = np.concatenate([image, np.full((37, 53, 1), 7, np.uint8)], axis=2)
    np.testing.assert_array_equal(as_rgb(rgba), image)
    a = seg.predict(rgba, samples=3, seed=1)
    b = seg.predict(image, samples=3, seed=1)
    np.testing.assert_array_equal(a.mean_probs, b.mean_probs)
    assert seg.predict(gray, samples=1, seed=0).labels.shape == gray.shape


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((8, 8, 3), np.float32), "uint8"),
        (np.zeros((8, 8, 3), np.uint16), "uint8"),
        (np.zeros((8, 8, 2), np.uint8), "shape"),
        (np.zeros((2, 8, 8, 3), np.uint8), "shape"),
        (np.zeros((0, 8, 3), np.uint8), "empty"),
        ([[1, 2], [3, 4]], "numpy array"),
    ],
)
def test_bad_images_are_one_clear_error(seg, bad, match):
    with pytest.raises(SkyrouteError, match=match):
        seg.predict(bad)


@pytest.mark.parametrize("samples", [0, -3, 2.5, True, "20"])
def test_bad_sample_counts_are_refused(seg, image, samples):
    with pytest.raises(SkyrouteError, match="samples"):
        seg.predict(image, samples=samples)


def test_bad_seed_is_refused(seg, image):
    with pytest.raises(SkyrouteError, match="seed"):
        seg.predict(image, samples=2, seed="one")


def test_tiles_blend_back_to_the_untiled_answer(monkeypatch):
    """With a per-pixel model, tiling (any tile/overlap) must reproduce the whole-image maps."""
    seg = tiny_segmenter(tile=32, overlap=8)

    def tile_pixels(self, x, tile, nadir, windows):  # the "trunk" hands on the tile's pixels
        r0, c0, r1, c1 = tile
        return x[..., r0:r1, c0:c1]

    def per_pixel(self, trunk, tile, n, noise, keep):
        img = np.asarray(trunk[0], np.float64)  # (3,h,w) in 0..255
        k = NUM_CLASSES
        logits = np.stack([np.cos(img[0] / 40.0 + j) + img[1] / 255.0 * j for j in range(k)])
        p = np.exp(logits) / np.exp(logits).sum(0)
        u = (img[2] / 255.0).astype(np.float32) * 0.01
        ment = (img[0] / 255.0).astype(np.float32) * 0.1
        sp = np.repeat(p[None], n, 0).astype(np.float32) if keep else None
        return ((p.astype(np.float32), u, ment, sp),)  # one head

    monkeypatch.setattr(Segmenter, "_trunk", tile_pixels)
    monkeypatch.setattr(Segmenter, "_sample", per_pixel)
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (70, 101, 3), dtype=np.uint8)
    tiled = seg.predict(img, samples=2, seed=0, keep_samples=True)
    whole = Segmenter(seg.net, tile=128, overlap=0).predict(img, samples=2, seed=0,
                                                           keep_samples=True)
    for name in ("mean_probs", "uncertainty", "entropy", "mutual_information", "sample_probs"):
        np.testing.assert_allclose(getattr(tiled, name), getattr(whole, name), atol=1e-5,
                                   err_msg=name)


def test_in_memory_tiles_leave_their_inner_margin_to_the_neighbour(monkeypatch):
    """Each tile answers its own constant: pixels within `MARGIN` of a tile's inner edge take
    the neighbour's answer, as the tiled path blends (docs/pipeline.md, seams)."""
    from skyroute.perception.tiles import MARGIN

    overlap = 2 * MARGIN + 64  # a 64 px ramp between the two margins
    tile = overlap + 128
    seg = tiny_segmenter(tile=tile, overlap=overlap)
    calls = []

    def constant(self, trunk, tile, n, noise, keep):
        calls.append(tile[:2])
        h, w = tile[2] - tile[0], tile[3] - tile[1]
        u = np.full((h, w), float(len(calls)), np.float32)
        p = np.full((NUM_CLASSES, h, w), 1.0 / NUM_CLASSES, np.float32)
        return ((p, u, np.zeros((h, w), np.float32), None),)  # one head

    monkeypatch.setattr(Segmenter, "_trunk", lambda self, x, tile, nadir, windows: None)
    monkeypatch.setattr(Segmenter, "_sample", constant)
    img = np.zeros((64, tile + 128, 3), np.uint8)  # two tiles side by side
    u = seg.predict(img, samples=2, seed=0).uncertainty
    assert calls == [(0, 0), (0, 128)]  # tile 1: columns 0..tile-1, tile 2: 128..tile+127
    np.testing.assert_allclose(u[:, tile - MARGIN:tile], 2.0, atol=1e-4)
    np.testing.assert_allclose(u[:, 128:128 + MARGIN], 1.0, atol=1e-4)
    mid = u[0, 128 + MARGIN:tile - MARGIN]
    assert mid.size == 64 and (np.diff(mid) >= 0).all() and 1.0 < mid.mean() < 2.0


@pytest.mark.parametrize("resolution", [None, 0.1], ids=["as-is", "resampled"])
def test_one_trunk_pass_gives_predict_at_every_sample_count(resolution):
    """`trunk_pass(...).predict(n, ...)` is `predict(..., n, ...)`, tiled or not, resampled
    or not, offset or not: auto draws a few samples or many from one trunk pass."""
    seg = tiny_segmenter(tile=32, overlap=8)
    seg.card["gsd_range_m"] = [0.2, 0.3]
    img = np.random.default_rng(3).integers(0, 256, (150, 170, 3), dtype=np.uint8)
    as_is = seg.predict(img, samples=2, seed=7, offset=(16, 32)).mean_probs
    resampled = seg.predict(img, samples=2, seed=7, offset=(16, 32), resolution=resolution)
    assert np.array_equal(as_is, resampled.mean_probs) == (resolution is None)  # 0.1: halved
    once = seg.trunk_pass(img, resolution=resolution, offset=(16, 32))
    for n, keep in ((2, False), (5, True)):
        got = once.predict(samples=n, seed=7, keep_samples=keep)
        want = seg.predict(img, samples=n, seed=7, keep_samples=keep, resolution=resolution,
                           offset=(16, 32))
        assert got.mean_probs.shape == (NUM_CLASSES, 150, 170)
        for name in ("mean_probs", "uncertainty", "entropy", "mutual_information",
                     "sample_probs"):
            a, b = getattr(got, name), getattr(want, name)
            assert (a is None) == (b is None) == (name == "sample_probs" and not keep)
            if a is not None:
                np.testing.assert_array_equal(a, b, err_msg=name)
    with pytest.raises(SkyrouteError, match="samples must be an integer"):
        once.predict(samples=0)


def test_large_images_are_tiled_with_a_real_network():
    seg = tiny_segmenter(tile=32, overlap=8)
    img = np.random.default_rng(2).integers(0, 256, (50, 75, 3), dtype=np.uint8)
    a = seg.predict(img, samples=3, seed=4, keep_samples=True)
    b = seg.predict(img, samples=3, seed=4)
    assert a.mean_probs.shape == (NUM_CLASSES, 50, 75)
    np.testing.assert_allclose(a.mean_probs.sum(0), 1.0, atol=1e-5)
    np.testing.assert_allclose(a.sample_probs.mean(0), a.mean_probs, atol=1e-5)
    np.testing.assert_array_equal(a.uncertainty, b.uncertainty)


def test_bad_tile_settings_are_refused():
    with pytest.raises(SkyrouteError, match="tile"):
        tiny_segmenter(tile=40)
    with pytest.raises(SkyrouteError, match="overlap"):
        tiny_segmenter(tile=32, overlap=32)


# -- weights ------------------------------------------------------------------------------------
def _save(seg: Segmenter, path, **card):
    return save_weights(seg.net.state_dict(), path,
                        {"config": TINY.to_dict(), "classes": list(NAMES), **card})


def test_saved_weights_load_back_to_the_same_predictions(tmp_path, seg, image):
    path = _save(seg, tmp_path / "seg.safetensors", note="test")
    loaded = load_segmenter(path, runtime="torch")
    assert loaded.card["note"] == "test" and "sha256" in loaded.card
    a = seg.predict(image, samples=3, seed=9)
    b = loaded.predict(image, samples=3, seed=9)
    np.testing.assert_array_equal(a.mean_probs, b.mean_probs)
    fast = load_segmenter(path).predict(image, samples=3, seed=9)  # ONNX Runtime
    np.testing.assert_allclose(fast.mean_probs, a.mean_probs, atol=1e-5)


def test_checksum_mismatch_is_a_clear_error(tmp_path, seg):
    path = _save(seg, tmp_path / "seg.safetensors")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x55
    path.write_bytes(bytes(data))
    with pytest.raises(SkyrouteError, match="checksum mismatch"):
        load_segmenter(path)


def test_truncated_weights_are_a_clear_error(tmp_path, seg):
    path = _save(seg, tmp_path / "seg.safetensors")
    path.write_bytes(path.read_bytes()[:100])
    card_path = path.with_suffix(".json")
    card = json.loads(card_path.read_text())
    card["sha256"] = sha256_of(path)  # even a matching checksum cannot make it readable
    card_path.write_text(json.dumps(card))
    with pytest.raises(SkyrouteError, match="cannot read weights"):
        load_segmenter(path)


def test_weights_for_another_network_are_a_clear_error(tmp_path, seg):
    path = _save(seg, tmp_path / "seg.safetensors")
    card_path = path.with_suffix(".json")
    card = json.loads(card_path.read_text())
    card["config"]["widths"] = [8, 8, 8, 8, 8]
    card_path.write_text(json.dumps(card))
    with pytest.raises(SkyrouteError, match="do not fit"):
        load_segmenter(path)
    card["config"] = {"widths": "wide"}
    card_path.write_text(json.dumps(card))
    with pytest.raises(SkyrouteError, match="network config"):
        load_segmenter(path)
    card["config"] = TINY.to_dict()
    card["classes"] = ["road", "not-road"]
    card_path.write_text(json.dumps(card))
    with pytest.raises(SkyrouteError, match="classes"):
        load_segmenter(path)


def test_missing_weights_and_bad_names_are_clear_errors(tmp_path):
    with pytest.raises(SkyrouteError, match="not found"):
        load_segmenter(tmp_path / "none.safetensors")
    with pytest.raises(SkyrouteError, match="not found"):
        load_segmenter("no-such-model")
    with pytest.raises(SkyrouteError, match=".safetensors"):
        load_segmenter(tmp_path / "model.pt")


def test_keyed_dropout_gives_a_tile_the_masks_of_the_whole_image():
    """Dropout is a field over the image: a tile cut at column 64 (on the 16-grid) and told
    its offset agrees with the whole image away from its edge; told nothing, it draws other
    masks and differs by MC noise."""
    from skyroute.world import make_scene

    seg = tiny_segmenter()
    img = make_scene(200007, size=192).image[:64]
    whole = seg.predict(img, samples=4, seed=3)
    tile = seg.predict(img[:, 64:], samples=4, seed=3, offset=(0, 64))
    other = seg.predict(img[:, 64:], samples=4, seed=3)
    far = np.s_[..., 48:]  # 48 px from the cut: the tiny network's context is inside
    same = np.abs(whole.mean_probs[..., 64:][far] - tile.mean_probs[far]).max()
    mc = np.abs(whole.mean_probs[..., 64:][far] - other.mean_probs[far]).max()
    assert mc > 1e-3 and same < 0.01 * mc
    np.testing.assert_allclose(whole.uncertainty[:, 112:], tile.uncertainty[:, 48:],
                               atol=0.01 * np.abs(whole.uncertainty[:, 112:]
                                                  - other.uncertainty[:, 48:]).max())


def test_the_torch_runtime_trunk_computes_the_plain_trunk():
    """The torch runtime runs the trunk on channels-last input for speed and divides the
    fine logits by the temperature; it must give what the plain pass gives, and the windows
    the OOD statistics fit must be the ones `predict` scores (numpy pooling = torch's)."""
    import torch.nn.functional as F

    from skyroute.perception.network import network_input
    from skyroute.perception.ood import window_features

    torch.manual_seed(0)
    net = SegNet(NetConfig(num_classes=NUM_CLASSES)).eval()
    net.temperature.fill_(0.8)
    seg = Segmenter(net)
    x = torch.randn(1, 3, 64, 96)
    fast = seg.runtime.trunk(x.numpy())
    with torch.inference_mode():
        plain = net.trunk(x)
    plain = (plain[0] / 0.8,) + plain[1:]
    for a, b in zip(fast, plain, strict=True):
        assert a.flags.c_contiguous and a.shape == tuple(b.shape)
        assert np.allclose(a, b.numpy(), atol=1e-5, rtol=1e-5)
    rgb = np.random.default_rng(1).integers(0, 256, (64, 96, 3), dtype=np.uint8)
    with torch.inference_mode():
        xp = network_input(torch.tensor(rgb).permute(2, 0, 1)[None].float(), net.config)
        f3, f4 = net.trunk(xp)[1:]
        want = torch.cat([F.avg_pool2d(f4, 8, ceil_mode=True),
                          F.avg_pool2d(f3, 16, ceil_mode=True)], 1)
    want = want.permute(0, 2, 3, 1).reshape(-1, want.shape[1]).double().numpy()
    assert np.allclose(window_features(f3.numpy(), f4.numpy()), want, atol=1e-5)
    assert np.allclose(seg.features(rgb), want, atol=1e-5)


@pytest.mark.parametrize("shape", [(37, 50), (8, 8), (1, 3)])
def test_fused_moments_are_the_per_sample_fusion(shape):
    """One pass per pixel (`_moments.fused_moments`) gives what fusing each sample with
    torch gives: ×8 bilinear upsampling (edges clamped), crop, log-softmax, moments."""
    import torch.nn.functional as F

    from skyroute.perception._moments import fused_moments

    rng = np.random.default_rng(2)
    h, w = shape
    hc, wc = -(-h // 8), -(-w // 8)
    coarse = rng.normal(0, 3, (6, 5, hc, wc)).astype(np.float32)
    fine = rng.normal(0, 3, (5, h, w)).astype(np.float32)
    keep = np.empty((6, 5, h, w), np.float32)
    mean_p, u, ment = fused_moments(coarse, fine, keep)
    logits = F.interpolate(torch.from_numpy(coarse), size=(8 * hc, 8 * wc), mode="bilinear")
    logp = torch.log_softmax(logits[..., :h, :w] + torch.from_numpy(fine), 1)
    p = logp.exp()
    np.testing.assert_allclose(keep, p.numpy(), atol=1e-6)
    np.testing.assert_allclose(mean_p, p.mean(0).numpy(), atol=1e-6)
    np.testing.assert_allclose(u, p.var(0, unbiased=False).mean(0).numpy(), atol=1e-7)
    np.testing.assert_allclose(ment, -(p * logp).sum(1).mean(0).numpy(), atol=1e-5)
    none = np.empty((0, 5, h, w), np.float32)
    np.testing.assert_array_equal(fused_moments(coarse, fine, none)[0], mean_p)


def test_fused_moments_stay_accurate_over_many_samples():
    """Sums over up to MAX_SAMPLES samples: against float64, U and the mean entropy stay
    within what the float32 samples themselves carry."""
    import torch.nn.functional as F

    from skyroute.limits import MAX_SAMPLES
    from skyroute.perception._moments import fused_moments

    rng = np.random.default_rng(5)
    n, k, h, w = MAX_SAMPLES, 19, 16, 24
    coarse = rng.normal(0, 4, (n, k, 2, 3)).astype(np.float32)
    fine = rng.normal(0, 4, (k, h, w)).astype(np.float32)
    mean_p, u, ment = fused_moments(coarse, fine, np.empty((0, k, h, w), np.float32))
    logits = F.interpolate(torch.from_numpy(coarse).double(), size=(16, 24), mode="bilinear")
    logp = torch.log_softmax(logits + torch.from_numpy(fine).double(), 1)
    p = logp.exp()
    np.testing.assert_allclose(mean_p, p.mean(0).numpy(), atol=2e-7)  # float32 sums: 9e-7
    want_u = p.var(0, unbiased=False).mean(0).numpy()
    np.testing.assert_allclose(u, want_u, rtol=2e-5, atol=1e-8)
    np.testing.assert_allclose(ment, -(p * logp).sum(1).mean(0).numpy(), atol=3e-6)


def test_labels_and_entropy_are_numpys():
    from skyroute.perception._moments import labels_and_entropy

    rng = np.random.default_rng(4)
    mp = rng.dirichlet(np.full(6, 0.3), (30, 40)).transpose(2, 0, 1).astype(np.float32)
    mp[:, 0, 0] = [0.5, 0.5, 0, 0, 0, 0]  # a tie: the first class
    mp[:, 0, 1] = [0, 0, 1, 0, 0, 0]  # 0 log 0 = 0
    labels, ent = labels_and_entropy(mp)
    np.testing.assert_array_equal(labels, np.argmax(mp, axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        want = -np.nansum(mp.astype(np.float64) * np.log(mp), axis=0)
    np.testing.assert_allclose(ent, want, atol=1e-6)
    assert ent[0, 1] == 0.0
    with pytest.raises(SkyrouteError, match="need \\(K, H, W\\)"):
        labels_and_entropy(mp[0])


def test_fused_moments_refuses_shapes_that_would_read_out_of_bounds():
    from skyroute.perception._moments import fused_moments

    coarse = np.zeros((2, 3, 2, 2), np.float32)
    for fine, keep in ((np.zeros((4, 8, 8), np.float32), None),   # another K
                       (np.zeros((3, 17, 8), np.float32), None),  # taller than 8 hc
                       (np.zeros((3, 8, 8), np.float32), np.empty((1, 3, 8, 8), np.float32))):
        with pytest.raises(SkyrouteError, match="fused_moments"):
            fused_moments(coarse, fine, keep if keep is not None
                          else np.empty((0,) + fine.shape, np.float32))


def test_keep_cells_is_the_numpy_hash():
    """The compiled full-size step of the dropout masks computes the uint32 arithmetic."""
    from skyroute.perception._moments import keep_cells

    rng = np.random.default_rng(6)
    a = rng.integers(0, 2**32, (3, 4, 5), dtype=np.uint32)
    b = rng.integers(0, 2**32, 7, dtype=np.uint32)
    x = np.bitwise_xor(a[..., None], b)
    with np.errstate(over="ignore"):
        x = x * np.uint32(0x7FEB352D)
        x ^= x >> np.uint32(15)
        x = x * np.uint32(0x846CA68B)
    for threshold in (0, 1 << 31, 1288490189, 1 << 32):
        np.testing.assert_array_equal(keep_cells(a, b, threshold), x >= threshold)


def test_filling_unlearnt_classes_gives_probabilities_the_risk_measures_accept():
    """An older network's small mass on the classes it never learnt (here 2 %) must not
    leave the mixture short of 1: CVaR and the expected cost refuse such samples."""
    from skyroute.classes import default_costs
    from skyroute.perception.prediction import fill_classes, moments_to_maps
    from skyroute.planning.risk import class_weights

    rng = np.random.default_rng(0)
    k, known = NUM_CLASSES, NUM_CLASSES - 2
    own = rng.random((5, k, 4, 3)).astype(np.float32)
    own[:, known:] = 0.0
    own[:, :known] *= 0.98 / own[:, :known].sum(axis=1, keepdims=True)
    own[:, known:] = 0.01  # what the network says of water and bare ground
    zero = np.zeros((4, 3), np.float32)
    pred = moments_to_maps(own.mean(axis=0), zero, zero, own)
    other_p = rng.random((k, 4, 3)).astype(np.float32)
    other_p /= other_p.sum(axis=0, keepdims=True)
    other = moments_to_maps(other_p, zero, zero, None)
    out = fill_classes(pred, other, known)
    np.testing.assert_allclose(out.mean_probs.sum(axis=0), 1.0, atol=1e-5)
    np.testing.assert_allclose(out.sample_probs.sum(axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(out.mean_probs, out.sample_probs.mean(axis=0), atol=1e-6)
    np.testing.assert_allclose(out.mean_probs[known:], other_p[known:], atol=1e-6)
    # the known classes keep their proportions
    ratio = out.mean_probs[0] / out.mean_probs[1]
    np.testing.assert_allclose(ratio, own[:, 0].mean(0) / own[:, 1].mean(0), rtol=1e-4)
    w = class_weights(out.sample_probs, len(default_costs()))
    np.testing.assert_allclose(w.sum(axis=0), 1.0, atol=1e-6)


def test_half_precision_weights_are_half_the_bytes_and_load_as_float32(tmp_path, seg, image):
    from skyroute.io.weights import load_weights

    state = seg.net.state_dict()
    full = save_weights(state, tmp_path / "full.safetensors", {"config": seg.config.to_dict()})
    half = save_weights(state, tmp_path / "half.safetensors", {"config": seg.config.to_dict()},
                        half=True)
    assert half.stat().st_size < 0.65 * full.stat().st_size  # the header stays as it is
    for framework in ("torch", "numpy"):
        t, _ = load_weights(half, framework=framework)
        w = t["head.weight"]
        assert str(w.dtype).endswith("float32")
        ref = state["head.weight"].numpy()
        np.testing.assert_allclose(np.asarray(w), ref, rtol=1e-3, atol=1e-4)
    a = Segmenter(SegNet(seg.config))
    a.net.load_state_dict(load_weights(half)[0])
    p, q = a.predict(image, samples=2, seed=0), seg.predict(image, samples=2, seed=0)
    assert np.abs(p.mean_probs - q.mean_probs).max() < 0.02
