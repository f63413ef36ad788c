"""The inpainter on ONNX Runtime (`occlusion.inpainter`) computes what the torch
`PConvUNet` (training's network) does, dropout draws included.

The shipped networks are compared on an image whose sides are no multiple of the network's
stride (padding) with several samples (the dropout stream); random networks cover the other
heads and widths (no base: sigmoid; no dropout; another first kernel).
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import torch.nn.functional as F  # noqa: E402

from skyroute.errors import SkyrouteError  # noqa: E402
from skyroute.io.weights import load_weights, save_weights  # noqa: E402
from skyroute.occlusion import pconv  # noqa: E402
from skyroute.occlusion.inpainter import (  # noqa: E402
    Inpainter,
    dropout_keeps,
    dropout_stream,
    load_inpainter,
)
from skyroute.occlusion.pconv_layers import PConvSpec, base_fill  # noqa: E402
from skyroute.occlusion.pconv_onnx import inpainter_model  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TOL = 1e-5  # float32 rounding of two convolution implementations
SHIPPED = ("auto", "default", "random")


def torch_output(net: pconv.PConvUNet, image: np.ndarray, hole: np.ndarray, seed: int,
                 samples: int) -> np.ndarray:
    """`(samples,3,H,W)`: the torch network on the padded image, as training runs it, its
    dropout drawn from `torch.Generator().manual_seed(seed)`."""
    h, w = hole.shape
    k = net.multiple
    pads = (0, -w % k, 0, -h % k)
    x, m = pconv.to_tensor(image[None], hole[None])
    x, m = F.pad(x, pads), F.pad(m, pads)
    base = base_fill(image[None], hole[None], net.base)
    if base is not None:
        base = F.pad(pconv.rgb_tensor(base), pads)
    gen = torch.Generator().manual_seed(seed)
    with torch.inference_mode():
        out = torch.cat([net.eval()(x, m, gen, base) for _ in range(samples)])
    return out[:, :, :h, :w].numpy()


def photo_and_hole(seed: int = 0, shape: tuple[int, int] = (100, 130)):
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    hole = np.zeros(shape, bool)
    hole[20:60, 30:95] = True
    hole[70:80, 5:15] = True
    return image, hole


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_networks_match_torch(name):
    tensors, card = load_weights(f"inpainter-{name}")
    net = pconv.build(card["config"])
    net.load_state_dict(tensors)
    fast = load_inpainter(name, threads=1)
    image, hole = photo_and_hole()
    for seed in (0, 2**40 + 7):
        ours = fast.network_output(image, hole, seed, 3)
        theirs = torch_output(net, image, hole, seed, 3)
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=TOL)
        assert np.abs(ours[0] - ours[1]).max() > 1e-3  # the samples' dropout differs
    # the uint8 fills: the same but where a value sits on a rounding edge
    fill = fast.inpaint(image, hole, seed=5, samples=2)
    ref = np.clip(np.round(torch_output(net, image, hole, 5, 2) * 255.0), 0, 255)
    ref = ref.astype(np.uint8).transpose(0, 2, 3, 1)
    assert np.abs(fill[:, hole].astype(int) - ref[:, hole]).max() <= 1
    assert (fill[:, hole] != ref[:, hole]).mean() < 1e-3
    np.testing.assert_array_equal(fill[:, ~hole], np.repeat(image[None], 2, 0)[:, ~hole])


@pytest.mark.parametrize("config", [
    {"channels": [8, 12, 16], "dropout": 0.5, "kernel_first": 3},  # no base: sigmoid
    {"channels": [6, 6, 6, 6], "dropout": 0.0, "kernel_first": 5, "base": "telea"},
    {"channels": [4], "dropout": 0.2, "kernel_first": 7, "base": None},
])
def test_random_networks_match_torch(config):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(1)
        net = pconv.build(config)
        with torch.no_grad():  # a refining head starts at zero: give it weights
            net.head.weight.normal_(0.0, 0.3)
            net.head.bias.normal_(0.0, 0.1)
    fast = Inpainter.from_module(net, threads=1)
    image, hole = photo_and_hole(1, (45, 70))
    np.testing.assert_allclose(fast.network_output(image, hole, 9, 2),
                               torch_output(net, image, hole, 9, 2), rtol=0, atol=TOL)


def test_the_dropout_stream_is_torchs():
    """The words and keeps of `dropout_stream` are what `pconv.channel_dropout` draws."""
    spec = PConvSpec.from_config(None)
    for seed in (0, 1, 2**32 + 1, 2**64 - 1):
        gen = torch.Generator().manual_seed(seed)
        stream = dropout_stream(seed)
        for _ in range(2):  # two forward passes: the stream goes on
            keeps = dropout_keeps(stream, spec)
            for i, layer in enumerate(spec.decoder()):
                ones = torch.ones(1, layer.cout, 1, 1)
                want = pconv.channel_dropout(ones, spec.dropout, gen) * (1 - spec.dropout)
                np.testing.assert_allclose(keeps[f"keep{i}"], want.numpy(), atol=1e-6)
    a, b = dropout_stream(None).random_raw(4), dropout_stream(None).random_raw(4)
    assert not np.array_equal(a, b)  # no seed: fresh entropy


@pytest.mark.parametrize("config", [None, {"channels": [8, 8, 8, 8, 8]},
                                    {"channels": [3, 5], "kernel_first": 3, "base": "telea"}])
def test_the_spec_is_the_torch_networks(config):
    """One description: the spec's tensors are the torch module's, name and shape."""
    spec = PConvSpec.from_config(config)
    net = pconv.build(config)
    assert spec.param_shapes() == {k: tuple(v.shape) for k, v in net.state_dict().items()}
    assert net.multiple == spec.multiple and net.base == spec.base


def test_the_graph_passes_the_onnx_checker():
    onnx = pytest.importorskip("onnx")
    for config in (None, {"channels": [4, 4], "dropout": 0.0, "base": None}):
        spec = PConvSpec.from_config(config)
        t = {k: np.zeros(s, np.float32) for k, s in spec.param_shapes().items()}
        proto = onnx.load_from_string(inpainter_model(spec, t))
        onnx.checker.check_model(proto, full_check=True)


@pytest.mark.parametrize("config, words", [
    ({"channels": "wide"}, "channels must be a non-empty list"),
    ({"channels": [8, 0]}, "channels must be a non-empty list"),
    ({"dropout": 1.5}, "dropout must be a number in [0, 1)"),
    ({"kernel_first": 2.5}, "kernel_first must be a positive integer"),
    ({"base": "magic"}, "unknown base 'magic'"),
    ([1, 2], "config must be a JSON object"),
])
def test_a_card_that_describes_no_network_is_one_error(tmp_path, config, words):
    path = save_weights(pconv.build().state_dict(), tmp_path / "inpainter-x.safetensors",
                        {"config": config})
    with pytest.raises(SkyrouteError, match="describes no valid network") as e:
        load_inpainter(path)
    assert words in str(e.value) and "\n" not in str(e.value)
