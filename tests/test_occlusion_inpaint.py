"""The one inpainting signature: classical methods, pconv through it, and bad input."""

import numpy as np
import pytest

from skyroute.classes import id_of
from skyroute.errors import SkyrouteError
from skyroute.occlusion import INPAINTERS, inpaint
from skyroute.occlusion.inpainter import Inpainter
from skyroute.occlusion.pconv import build

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ROAD_RGB = (90, 90, 95)
GRASS_RGB = (60, 140, 50)




@pytest.fixture(scope="module")
def tiny_net():
    """An untrained network: enough to test the plumbing without shipped weights."""
    import torch

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        return Inpainter.from_module(build({"channels": [8, 8, 8, 8, 8]}))


def scene():
    """A 64x64 grass image with a road band on rows 24-39 and its labels; the hole sits on
    the road (cols 20-35)."""
    img = np.empty((64, 64, 3), np.uint8)
    img[:] = GRASS_RGB
    img[24:40] = ROAD_RGB
    labels = np.full((64, 64), id_of("vegetation"), np.uint8)
    labels[24:40] = id_of("road")
    hole = np.zeros((64, 64), bool)
    hole[20:44, 20:36] = True
    img[hole] = (200, 30, 30)  # whatever hides the road
    return img, labels, hole


def methods_with(net):
    return [(m, {"inpainter": net} if m == "pconv" else {}) for m in INPAINTERS]


def test_every_method_fills_only_the_hole(tiny_net):
    img, labels, hole = scene()
    for method, kw in methods_with(tiny_net):
        out = inpaint(img, hole, method, seed=0, **kw)
        assert out.dtype == np.uint8 and out.shape == img.shape, method
        np.testing.assert_array_equal(out[~hole], img[~hole], err_msg=method)
        assert not np.array_equal(out[hole], img[hole]), method


def test_mean_fill_uses_the_mean_road_colour():
    img, labels, hole = scene()
    out = inpaint(img, hole, "mean", labels=labels)
    assert (out[hole] == ROAD_RGB).all()
    # Without labels, road is found by its asphalt look (low saturation, mid grey).
    assert (inpaint(img, hole, "mean")[hole] == ROAD_RGB).all()


def test_patch_fill_pastes_road():
    img, labels, hole = scene()
    img = img.copy()
    rng = np.random.default_rng(0)
    img[24:40] = np.clip(np.array(ROAD_RGB) + rng.integers(-5, 6, (16, 64, 3)), 0, 255)
    img[hole] = (200, 30, 30)
    out = inpaint(img, hole, "patch", labels=labels)
    road = img[24:40][~hole[24:40]]
    assert np.abs(out[hole].astype(int) - road.mean(0)).max() <= 8  # road-coloured everywhere
    assert len(np.unique(out[hole].reshape(-1, 3), axis=0)) > 1  # a texture, not a flat fill


def test_opencv_methods_continue_a_flat_surface():
    img = np.full((40, 40, 3), 120, np.uint8)
    hole = np.zeros((40, 40), bool)
    hole[10:30, 10:30] = True
    img[hole] = 0
    for method in ("navier-stokes", "telea"):
        out = inpaint(img, hole, method)
        assert np.abs(out[hole].astype(int) - 120).max() <= 4, method


def test_empty_mask_returns_the_image_unchanged(tiny_net):
    img, _, _ = scene()
    empty = np.zeros(img.shape[:2], bool)
    for method, kw in methods_with(tiny_net):
        out = inpaint(img, empty, method, **kw)
        np.testing.assert_array_equal(out, img)
        assert out is not img


def test_mask_covering_everything_is_an_error(tiny_net):
    img, _, _ = scene()
    full = np.ones(img.shape[:2], bool)
    for method, kw in methods_with(tiny_net):
        with pytest.raises(SkyrouteError, match="whole image"):
            inpaint(img, full, method, **kw)
    with pytest.raises(SkyrouteError, match="whole image"):
        tiny_net.inpaint(img, full, seed=0)


def test_integer_masks_are_accepted_as_0_1_or_0_255():
    img, _, hole = scene()
    ref = inpaint(img, hole, "telea")
    np.testing.assert_array_equal(inpaint(img, hole.astype(np.uint8), "telea"), ref)
    np.testing.assert_array_equal(inpaint(img, hole.astype(np.uint8) * 255, "telea"), ref)


@pytest.mark.parametrize("case, match", [
    ("size", "mask is 64x32 pixels but the image is 64x64"),
    ("float_image", "image must be uint8"),
    ("grey_image", r"shape \(H,W,3\)"),
    ("float_mask", "mask must be bool"),
    ("mask_values", "integer mask must hold only 0 and 1"),
    ("mask_3d", r"mask must have shape \(H,W\)"),
    ("method", "unknown inpainting method 'photoshop'"),
    ("labels_shape", "labels shape"),
])
def test_bad_input_is_a_clear_error(case, match):
    img, labels, hole = scene()
    kwargs = {}
    method = "mean"
    if case == "size":
        hole = hole[:32]
    elif case == "float_image":
        img = img.astype(np.float32) / 255
    elif case == "grey_image":
        img = img[..., 0]
    elif case == "float_mask":
        hole = hole.astype(np.float32)
    elif case == "mask_values":
        hole = hole.astype(np.uint8) * 3
    elif case == "mask_3d":
        hole = np.dstack([hole] * 3)
    elif case == "method":
        method = "photoshop"
    elif case == "labels_shape":
        kwargs["labels"] = labels[:10]
    with pytest.raises(SkyrouteError, match=match):
        inpaint(img, hole, method, **kwargs)


def test_pconv_samples_are_seeded_and_differ(tiny_net):
    import torch

    img, _, hole = scene()
    state = torch.get_rng_state()
    a = tiny_net.inpaint(img, hole, seed=1)
    b = tiny_net.inpaint(img, hole, seed=1)
    c = tiny_net.inpaint(img, hole, seed=2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)  # test-time dropout: another seed, another sample
    many = tiny_net.inpaint(img, hole, seed=1, samples=3)
    assert many.shape == (3, *img.shape)
    assert not np.array_equal(many[0], many[1])
    np.testing.assert_array_equal(many[:, ~hole], np.repeat(img[None], 3, 0)[:, ~hole])
    assert torch.equal(state, torch.get_rng_state())  # no global RNG touched
    np.testing.assert_array_equal(inpaint(img, hole, "pconv", seed=1, inpainter=tiny_net), a)
    with pytest.raises(SkyrouteError):
        tiny_net.inpaint(img, hole, samples=0)


def test_pconv_handles_sizes_that_are_not_a_multiple_of_its_stride(tiny_net):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (45, 70, 3), dtype=np.uint8)
    hole = np.zeros((45, 70), bool)
    hole[10:20, 30:50] = True
    out = tiny_net.inpaint(img, hole, seed=0)
    assert out.shape == img.shape
    np.testing.assert_array_equal(out[~hole], img[~hole])
