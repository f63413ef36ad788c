"""The partial-convolution U-Net as an ONNX graph, built from its spec and its weights.

Why. `skyroute plan --perception inpaint` must run where torch is not installed
(`pip install skyroute` brings ONNX Runtime, not torch). The graph is built from
`pconv_layers.PConvSpec`, the same description `pconv.PConvUNet` is built from, and the
weights as numpy arrays; `io.onnx_proto` writes its bytes (no `onnx` import).

A partial convolution (`pconv.PartialConv2d`) is two convolutions: the mask with a ones
kernel counts the valid pixels under each window, and the masked input with the layer's
weights; the output is `(conv(x·m) · window / max(count, 1) · valid + bias) · valid`, with
`valid = count > 0` the updated mask. The ops follow the torch module's order, so the two
agree to float rounding (about 1e-6).

The decoder's channel dropout keeps are graph inputs `keep{i}` `(1, C_i, 1, 1)` of 0/1
(`inpainter.dropout_keeps` draws them as the torch network's generator would); the graph
multiplies by them and divides by `1 − p`, as `pconv.channel_dropout` does.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from skyroute.io import onnx_proto as pb
from skyroute.occlusion.pconv_layers import SLOPE, PConvLayer, PConvSpec


class _PConvGraph(pb.Graph):
    """A graph of the network, its weights read from `tensors`."""

    def __init__(self, tensors: Mapping[str, np.ndarray]) -> None:
        super().__init__()
        self.t = tensors

    def scalar(self, name: str, value: float) -> str:
        return self.const(name, np.array(value, np.float32))

    def partial_conv(self, x: str, m: str, layer: PConvLayer) -> tuple[str, str]:
        """`PartialConv2d.forward(x, m)`: the output and the updated mask."""
        k, s, name = layer.kernel, layer.stride, layer.name
        ones = self.const(f"ones{k}", np.ones((1, 1, k, k), np.float32))
        count = self.op("Conv", [m, ones], kernel_shape=[k, k], pads=[k // 2] * 4,
                        strides=[s, s])
        new_m = self.op("Cast", [self.op("Greater", [count, self.scalar("zero", 0.0)])],
                        to=pb.FLOAT)
        clamped = self.op("Max", [count, self.scalar("one", 1.0)])
        ratio = self.op("Mul", [self.op("Div", [self.scalar(f"window{k}", float(k * k)),
                                                clamped]), new_m])
        raw = self.conv(self.op("Mul", [x, m]), self.t[f"{name}.conv.weight"], None, name,
                        stride=s)
        bias = self.const(f"{name}.bias4d", np.asarray(self.t[f"{name}.conv.bias"],
                                                       np.float32).reshape(1, -1, 1, 1))
        out = self.op("Mul", [self.op("Add", [self.op("Mul", [raw, ratio]), bias]), new_m])
        return out, new_m

    def leaky(self, x: str) -> str:
        return self.op("LeakyRelu", [x], alpha=SLOPE)

    def up(self, x: str) -> str:
        """Nearest ×2, torch's `F.interpolate(mode="nearest")` to twice the size."""
        scales = self.const("scales2", np.array([1, 1, 2, 2], np.float32))
        return self.op("Resize", [x, "", scales], mode="nearest",
                       coordinate_transformation_mode="asymmetric", nearest_mode="floor")


def inpainter_model(spec: PConvSpec, tensors: Mapping[str, np.ndarray]) -> bytes:
    """ONNX model of `PConvUNet.forward` for one image: inputs `x` (1,3,H,W) the masked
    RGB in [0,1], `m` (1,1,H,W) 1 = valid, `base` (1,3,H,W) the coarse fill when the spec
    has one, and `keep0`… (1,C_i,1,1) the dropout keeps of the decoder layers when
    `spec.dropout` > 0 → `out` (1,3,H,W) in [0,1]; H and W multiples of `spec.multiple`.

    Examples
    --------
    >>> spec = PConvSpec((4, 4), 0.0, 3, None)
    >>> t = {k: np.zeros(s, np.float32) for k, s in spec.param_shapes().items()}
    >>> from skyroute.ort import cpu_session
    >>> s = cpu_session(inpainter_model(spec, t), threads=1)
    >>> out = s.run(None, {"x": np.zeros((1, 3, 8, 8), np.float32),
    ...                    "m": np.ones((1, 1, 8, 8), np.float32)})[0]
    >>> out.shape, float(out.max())  # zero weights: sigmoid(0) everywhere
    ((1, 3, 8, 8), 0.5)
    """
    g = _PConvGraph(tensors)
    h, hm = "x", "m"
    feats = [(h, hm)]
    for layer in spec.encoder():
        h, hm = g.partial_conv(h, hm, layer)
        h = g.leaky(h)
        feats.append((h, hm))
    feats.pop()
    p = spec.dropout
    for i, layer in enumerate(spec.decoder()):
        skip, sm = feats.pop()
        h = g.op("Concat", [g.up(h), skip], axis=1)
        hm = g.op("Max", [g.up(hm), sm])
        h, hm = g.partial_conv(h, hm, layer)
        h = g.leaky(h)
        if p > 0:
            h = g.op("Div", [g.op("Mul", [h, f"keep{i}"]), g.scalar("keep_scale", 1.0 - p)])
    y = g.conv(h, tensors["head.weight"], tensors["head.bias"], "head")
    if spec.base is None:
        g.op("Sigmoid", [y], "out")
    else:
        g.op("Clip", [g.op("Add", ["base", y]), g.scalar("zero", 0.0), g.scalar("one", 1.0)],
             "out")
    inputs = [pb.value_info("x", [1, 3, "H", "W"]), pb.value_info("m", [1, 1, "H", "W"])]
    if spec.base is not None:
        inputs.append(pb.value_info("base", [1, 3, "H", "W"]))
    if p > 0:
        inputs += [pb.value_info(f"keep{i}", [1, layer.cout, 1, 1])
                   for i, layer in enumerate(spec.decoder())]
    return g.model("skyroute_pconv", inputs, [pb.value_info("out", [1, 3, "H", "W"])])
