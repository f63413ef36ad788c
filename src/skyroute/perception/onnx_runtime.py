"""The segmentation network on ONNX Runtime, without torch (fast inference for `skyroute plan`).

Why. `skyroute plan` must answer in 3 s on a 512² photo, and `import torch` alone takes
2.5–3.3 s on a small machine (`import onnxruntime` 0.1–0.25 s). So the network's two inference
steps (`network.SegNet.trunk`, and `SegNet.branch` with `NoiseField` masks; the per-sample
fusion after them is `_moments.fused_moments`, shared with torch) are built here as ONNX
graphs from the `NetConfig` and the weights as numpy arrays. The model bytes come from our
own protobuf writer (`io.onnx_proto`): `import onnx` costs 1.6 s more, and nothing here
imports it.

What differs from the torch module, on purpose:

* every BatchNorm (eval mode) is folded into the convolution before it, in float64;
* the softmax temperature is folded into `head` and `ctx_head`, so the graphs give
  logits / T, what inference uses;
* the dropout masks are graph inputs (`NoiseField.keep_array` × 1/(1 − p)), so the same
  seed gives the same samples as the torch network, and a tile the whole image's masks.

The decoder's bilinear ×2 upsampling is ONNX `Resize` (mode "linear", "half_pixel"):
torch's `F.interpolate(mode="bilinear")` with `align_corners=False` for an integer factor
(both clamp source coordinates below 0 to the first pixel).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.io import onnx_proto as pb
from skyroute.ort import cpu_session
from skyroute.perception.lite import LITE0, LITE_BN_EPS, STEM_PADS, TAPS, lite0_blocks
from skyroute.perception.netconfig import STRIDE, NetConfig, check_input, check_tensors
from skyroute.perception.noise import NoiseField

if TYPE_CHECKING:
    from skyroute.perception.network import SegNet

BN_EPS = 1e-5  # torch's BatchNorm2d default, what SegNet uses


class _Graph(pb.Graph):
    """A graph of the segmentation network, with its folded layers read from `tensors`."""

    def __init__(self, tensors: Mapping[str, np.ndarray]) -> None:
        super().__init__()
        self.t = tensors

    def _f64(self, name: str) -> np.ndarray:
        return np.asarray(self.t[name], dtype=np.float64)

    def conv_bn(self, x: str, conv: str, bn: str, stride: int = 1, dilation: int = 1,
                relu: bool = True, eps: float = BN_EPS, pads: tuple[int, int] | None = None,
                group: int = 1) -> str:
        """Conv (no bias) + eval BatchNorm folded into one Conv, then ReLU."""
        gamma, beta = self._f64(f"{bn}.weight"), self._f64(f"{bn}.bias")
        mean, var = self._f64(f"{bn}.running_mean"), self._f64(f"{bn}.running_var")
        scale = gamma / np.sqrt(var + eps)
        w = self._f64(f"{conv}.weight") * scale[:, None, None, None]
        y = self.conv(x, w, beta - mean * scale, conv, stride, dilation, pads=pads,
                      group=group)
        return self.op("Relu", [y]) if relu else y

    def relu6(self, x: str) -> str:
        lo = self.const("zero", np.array(0.0, np.float32))
        hi = self.const("six", np.array(6.0, np.float32))
        return self.op("Clip", [x, lo, hi])

    def lite_conv_bn(self, x: str, prefix: str, stride: int = 1, dilation: int = 1,
                     pads: tuple[int, int] = (0, 0), group: int = 1, relu6: bool = True
                     ) -> str:
        """`network._lite_conv_bn` module `prefix`, then ReLU6 when `relu6`."""
        y = self.conv_bn(x, f"{prefix}.0", f"{prefix}.1", stride, dilation, relu=False,
                         eps=LITE_BN_EPS, pads=pads, group=group)
        return self.relu6(y) if relu6 else y

    def lite_encoder(self, x: str, in_channels: int) -> list[str]:
        """`network.LiteEncoder` on the photo's three channels of `x`: the four taps."""
        if in_channels > 3:
            x = self.op("Slice", [x, self.const("c0", np.array([0], np.int64)),
                                  self.const("c3", np.array([3], np.int64)),
                                  self.const("c_axis", np.array([1], np.int64))])
        y = self.lite_conv_bn(x, "backbone.stem", stride=2, pads=STEM_PADS)
        taps = []
        for i, b in enumerate(lite0_blocks()):
            p = f"backbone.blocks.{i}"
            h = self.lite_conv_bn(y, f"{p}.expand") if b.expand != 1 else y
            h = self.lite_conv_bn(h, f"{p}.dw", b.stride, b.dilation, b.pads(), b.hidden)
            h = self.lite_conv_bn(h, f"{p}.project", relu6=False)
            y = self.op("Add", [y, h]) if b.residual else h
            if i in TAPS:
                taps.append(y)
        return taps

    def seq(self, x: str, prefix: str, stride: int = 1) -> str:
        """`network.conv_bn` module `prefix` (its conv at `.0`, its BN at `.1`)."""
        return self.conv_bn(x, f"{prefix}.0", f"{prefix}.1", stride)

    def linear(self, x: str, name: str, scale: float = 1.0, out: str | None = None) -> str:
        """A 1×1 convolution with bias, weights and bias times `scale` (the temperature)."""
        return self.conv(x, self._f64(f"{name}.weight") * scale,
                         self._f64(f"{name}.bias") * scale, name, out=out)

    def up(self, x: str, factor: int) -> str:
        """Bilinear ×`factor`, torch's `F.interpolate(mode="bilinear")` (align_corners=False)."""
        scales = self.const(f"scales{factor}", np.array([1, 1, factor, factor], np.float32))
        return self.op("Resize", [x, "", scales], mode="linear",
                       coordinate_transformation_mode="half_pixel")


def _inv_t(tensors: Mapping[str, np.ndarray]) -> float:
    return 1.0 / float(np.asarray(tensors["temperature"], dtype=np.float64))


def trunk_model(config: NetConfig, tensors: Mapping[str, np.ndarray]) -> bytes:
    """ONNX model of `SegNet.trunk`: `x` (1,Cin,H,W) → `fine` (1,K,H,W) logits / T,
    `f3` (1,C3,H/8,W/8), `f4` (1,C4,H/16,W/16); H and W dynamic (multiples of 16)."""
    g = _Graph(tensors)
    f0 = g.seq("x", "enc0")
    if config.encoder == LITE0:
        f1, f2, f3, f4 = (g.seq(t, f"adapt{i}") for i, t in
                          enumerate(g.lite_encoder("x", config.in_channels), start=1))
    else:
        f1 = g.seq(g.seq(f0, "enc1.0", 2), "enc1.1")
        f2 = g.seq(g.seq(f1, "enc2.0", 2), "enc2.1")
        f3 = g.seq(g.seq(f2, "enc3.0", 2), "enc3.1")
        f4 = g.seq(g.seq(f3, "enc4.0", 2), "enc4.1")
    for i in range(config.context_blocks):
        d, c = 2 ** i, f"context.{i}"
        y = g.conv_bn(f4, f"{c}.conv1", f"{c}.bn1", dilation=d)
        y = g.conv_bn(y, f"{c}.conv2", f"{c}.bn2", dilation=d, relu=False)
        f4 = g.op("Relu", [g.op("Add", [f4, y])])
    g.op("Identity", [f3], "f3")
    g.op("Identity", [f4], "f4")
    d = g.seq(g.op("Add", [f2, g.up(g.linear(f3, "lat3d"), 2)]), "dec2")
    d = g.seq(g.op("Add", [f1, g.up(g.linear(d, "lat2"), 2)]), "dec1")
    d = g.seq(g.op("Add", [f0, g.up(g.linear(d, "lat1"), 2)]), "dec0")
    if config.visible_head:  # SegNet.trunk's two heads, channels concatenated
        v = g.op("Relu", [g.conv(d, g._f64("vis_dec.weight"), g._f64("vis_dec.bias"),
                                 "vis_dec")])
        g.op("Concat", [g.linear(d, "head", _inv_t(tensors)),
                        g.linear(v, "vis_head", _inv_t(tensors))], "fine", axis=1)
    else:
        g.linear(d, "head", _inv_t(tensors), out="fine")
    _, _, _, w3, w4 = config.widths
    k = config.outputs
    return g.model("skyroute_trunk", [pb.value_info("x", [1, config.in_channels, "H", "W"])],
                   [pb.value_info("fine", [1, k, "H", "W"]),
                    pb.value_info("f3", [1, w3, "h3", "w3"]),
                    pb.value_info("f4", [1, w4, "h4", "w4"])])


def branch_model(config: NetConfig, tensors: Mapping[str, np.ndarray]) -> bytes:
    """ONNX model of `SegNet.branch` with given masks: `f3`, `f4` (the trunk's, batch 1) and,
    when `config.dropout` > 0, float masks `m4` (n,C4,h4,w4), `m3` and `mc` (n,b,h3,w3)
    holding keep / (1 − p) → `coarse` (n,K,h3,w3) logits / T. The repeat over the n
    samples is the broadcast of the batch-1 features against the masks."""
    g = _Graph(tensors)
    c3 = g.linear("f3", "lat3")
    f4 = "f4"
    masked = config.dropout > 0
    if masked:
        f4 = g.op("Mul", [f4, "m4"])
        c3 = g.op("Mul", [c3, "m3"])
    c4 = g.seq(f4, "ctx4")
    c = g.seq(g.op("Relu", [g.op("Add", [c3, g.up(c4, 2)])]), "ctx3")
    if masked:
        c = g.op("Mul", [c, "mc"])
    if config.visible_head:
        g.op("Concat", [g.linear(c, "ctx_head", _inv_t(tensors)),
                        g.linear(c, "vis_ctx_head", _inv_t(tensors))], "coarse", axis=1)
    else:
        g.linear(c, "ctx_head", _inv_t(tensors), out="coarse")
    _, _, _, w3, w4 = config.widths
    b, k = config.branch_width, config.outputs
    inputs = [pb.value_info("f3", [1, w3, "h3", "w3"]), pb.value_info("f4", [1, w4, "h4", "w4"])]
    if masked:
        inputs += [pb.value_info("m4", ["n", w4, "h4", "w4"]),
                   pb.value_info("m3", ["n", b, "h3", "w3"]),
                   pb.value_info("mc", ["n", b, "h3", "w3"])]
    return g.model("skyroute_branch", inputs,
                   [pb.value_info("coarse", ["n" if masked else 1, k, "h3", "w3"])])


def _f32(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32)


class OrtRuntime:
    """`SegNet`'s inference steps on ONNX Runtime (CPU), built from the network's tensors
    (numpy arrays, or anything `np.asarray` reads) and its config, with no torch.

    `threads` is the intra-op thread count (None: the CPUs this process may use;
    `ort.cpu_session`).

    Examples
    --------
    >>> from skyroute.perception import netconfig
    >>> cfg = NetConfig(num_classes=3, widths=(4, 4, 4, 4, 4), branch_width=4)
    >>> rng = np.random.default_rng(0)
    >>> t = {k: rng.uniform(0.5, 1.0, s).astype(np.float32) for k, s in
    ...      netconfig.param_shapes(cfg).items()}
    >>> rt = OrtRuntime(t, cfg, threads=1)
    >>> fine, f3, f4 = rt.trunk(np.zeros((1, 3, 32, 48), np.float32))
    >>> coarse = rt.branch(f3, f4, 5, NoiseField(seed=1))
    >>> fine.shape, f4.shape, coarse.shape
    ((1, 3, 32, 48), (1, 4, 2, 3), (5, 3, 4, 6))
    """

    def __init__(self, tensors: Mapping[str, np.ndarray], config: NetConfig,
                 threads: int | None = None) -> None:
        check_tensors(tensors, config)
        arrays = {k: np.asarray(v) for k, v in tensors.items()}
        self._tensors = arrays
        self._threads = threads
        self._module: SegNet | None = None
        self.config = config
        self.temperature = float(arrays["temperature"])
        self._trunk = cpu_session(trunk_model(config, arrays), threads)
        self._branch = cpu_session(branch_model(config, arrays), threads)

    def trunk(self, xp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`(fine (1,K,H,W) logits / T, f3, f4)` of the network input `xp` (1,Cin,H,W)
        (`netconfig.input_array`; H, W multiples of 16)."""
        if np.shape(xp)[:1] != (1,):
            raise SkyrouteError(f"network input must be one image, got {np.shape(xp)}")
        check_input(np.shape(xp), self.config)
        fine, f3, f4 = self._trunk.run(None, {"x": _f32(xp)})
        return _f32(fine), _f32(f3), _f32(f4)

    def branch(self, f3: np.ndarray, f4: np.ndarray, n: int, noise: NoiseField) -> np.ndarray:
        """Coarse logits / T `(n,K,H/8,W/8)`, sample s with the masks `noise` keys as sample
        s (`SegNet.branch(f3, f4, n, noise)`); without dropout the n rows are the same."""
        p = self.config.dropout
        feeds = {"f3": _f32(f3), "f4": _f32(f4)}
        if p <= 0:
            coarse = self._branch.run(None, feeds)[0]
            return np.repeat(_f32(coarse), n, axis=0)  # n rows of their own, writeable
        h3, w3 = feeds["f3"].shape[-2:]
        h4, w4 = feeds["f4"].shape[-2:]
        b, c4 = self.config.branch_width, self.config.widths[4]
        scale = np.float32(1.0 / (1.0 - p))

        def mask(shape: tuple[int, ...], site: int, stride: int) -> np.ndarray:
            return np.multiply(noise.keep_array(shape, p, site, stride), scale,
                               dtype=np.float32)

        feeds["m4"] = mask((n, c4, h4, w4), 0, STRIDE)
        feeds["m3"] = mask((n, b, h3, w3), 1, STRIDE // 2)
        feeds["mc"] = mask((n, b, h3, w3), 2, STRIDE // 2)
        return _f32(self._branch.run(None, feeds)[0])

    def __reduce__(self) -> tuple:
        """Pickled as its weights, config and thread count (sessions are rebuilt): a
        Segmenter can go to another process."""
        return (OrtRuntime, (self._tensors, self.config, self._threads))

    def torch_module(self) -> SegNet:
        """The same network as a torch `SegNet` (imports torch), built once from the
        weights this runtime was given: for training-side code."""
        if self._module is None:
            import torch

            from skyroute.perception.network import SegNet  # lazy: torch

            net = SegNet(self.config)
            net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in
                                 self._tensors.items()}, strict=True)
            self._module = net.eval()
        return self._module
