"""The EfficientNet-Lite0 encoder as data, without torch: its blocks, tensor names and shapes.

Why. A segmenter that learnt every feature from a few hundred photos reads real photos
poorly; an ImageNet-pretrained encoder brings features learnt from a million photos. The
torch module (`network.LiteEncoder`), the ONNX graph (`onnx_runtime`) and the weight check
(`netconfig.param_shapes`) all build the same encoder from `lite0_blocks()`, so it is
written once.

The encoder is EfficientNet-Lite0 (Tan & Le 2019; the Lite variants drop squeeze-and-excite
and use ReLU6) with its last two stages run at stride 16 with dilation 2 instead of stride
32 (DeepLab's output stride 16): every pretrained weight is used, and the deep features keep
the stride the MC-dropout branch and the tiled path are built on (`netconfig.STRIDE`). The
photo is read as `x / 127.5 - 1`, the range the TF-Lite models were trained on.
"""

from __future__ import annotations

from dataclasses import dataclass

LITE0 = "efficientnet-lite0"
#: BatchNorm epsilon of the EfficientNet family (torch's default is 1e-5)
LITE_BN_EPS = 1e-3
STEM_WIDTH = 32
#: (expand ratio, kernel, stride, output channels, repeats) of Lite0's seven stages
_STAGES = ((1, 3, 1, 16, 1), (6, 3, 2, 24, 2), (6, 5, 2, 40, 2), (6, 3, 2, 80, 3),
           (6, 5, 1, 112, 3), (6, 5, 2, 192, 4), (6, 3, 1, 320, 1))
_DILATED_FROM_STAGE = 5  # stages 5 and 6 (0-based) run at stride 16, dilation 2
#: blocks whose output the decoder reads: strides 2, 4, 8 and 16
TAPS = (0, 2, 4, 15)
TAP_WIDTHS = (16, 24, 40, 320)
#: `NetConfig.widths` of a Lite0 segmenter: the full-resolution stage, then the adapters'
DECODER_WIDTHS = (24, 32, 48, 96, 160)


def adapters(widths: tuple[int, ...]) -> tuple[tuple[str, int, int], ...]:
    """`(name, in, out)` of the 1x1 adapters from the taps to the decoder's `widths[1:]`.

    Examples
    --------
    >>> adapters(DECODER_WIDTHS)[0]
    ('adapt1', 16, 32)
    """
    return tuple((f"adapt{i}", cin, cout) for i, (cin, cout) in
                 enumerate(zip(TAP_WIDTHS, widths[1:], strict=True), start=1))


@dataclass(frozen=True)
class Block:
    """One inverted-residual (MBConv) block: 1x1 expand (when `expand` > 1), depthwise
    k×k, 1x1 project; the input is added back when the shapes allow."""

    cin: int
    cout: int
    kernel: int
    stride: int
    expand: int
    dilation: int

    @property
    def hidden(self) -> int:
        return self.cin * self.expand

    @property
    def residual(self) -> bool:
        return self.stride == 1 and self.cin == self.cout

    def pads(self) -> tuple[int, int]:
        """(before, after) padding of the depthwise convolution: TF's "SAME" for an even
        input side (the network's inputs are multiples of 16, so every strided one is)."""
        total = self.dilation * (self.kernel - 1) - (self.stride - 1)
        return total // 2, total - total // 2


def lite0_blocks() -> tuple[Block, ...]:
    """Lite0's 16 blocks in order, the last five dilated.

    Examples
    --------
    >>> blocks = lite0_blocks()
    >>> len(blocks), blocks[1].stride, blocks[11].stride, blocks[11].dilation, blocks[15].cout
    (16, 2, 1, 2, 320)
    >>> blocks[3].pads(), blocks[12].pads()
    ((1, 2), (4, 4))
    """
    out: list[Block] = []
    cin = STEM_WIDTH
    for i, (expand, k, stride, cout, repeats) in enumerate(_STAGES):
        dilated = i >= _DILATED_FROM_STAGE
        for r in range(repeats):
            s = 1 if dilated or r else stride
            out.append(Block(cin, cout, k, s, expand, 2 if dilated else 1))
            cin = cout
    return tuple(out)


STEM_PADS = (0, 1)  # the stem's 3x3 stride-2 convolution, TF "SAME" on an even side


def _conv_bn(out: dict, prefix: str, cin: int, cout: int, k: int, groups: int = 1) -> None:
    out[f"{prefix}.0.weight"] = (cout, cin // groups, k, k)
    for name in ("weight", "bias", "running_mean", "running_var"):
        out[f"{prefix}.1.{name}"] = (cout,)
    out[f"{prefix}.1.num_batches_tracked"] = ()


def encoder_shapes(prefix: str = "backbone") -> dict[str, tuple[int, ...]]:
    """Names and shapes of `network.LiteEncoder().state_dict()` under `prefix`.

    Examples
    --------
    >>> s = encoder_shapes()
    >>> s["backbone.stem.0.weight"], s["backbone.blocks.1.dw.0.weight"]
    ((32, 3, 3, 3), (96, 1, 3, 3))
    """
    out: dict[str, tuple[int, ...]] = {}
    _conv_bn(out, f"{prefix}.stem", 3, STEM_WIDTH, 3)
    for i, b in enumerate(lite0_blocks()):
        p = f"{prefix}.blocks.{i}"
        if b.expand != 1:
            _conv_bn(out, f"{p}.expand", b.cin, b.hidden, 1)
        _conv_bn(out, f"{p}.dw", b.hidden, b.hidden, b.kernel, groups=b.hidden)
        _conv_bn(out, f"{p}.project", b.hidden, b.cout, 1)
    return out


_PRETRAINED_NAMES = {"_expand_conv": "expand.0", "_bn0": "expand.1",
                     "_depthwise_conv": "dw.0", "_bn1": "dw.1",
                     "_project_conv": "project.0", "_bn2": "project.1"}


def pretrained_name(key: str, prefix: str = "backbone") -> str | None:
    """The `LiteEncoder` name of a tensor of the `efficientnet-lite-pytorch` checkpoint
    (None for its classifier head, which the segmenter does not use).

    Examples
    --------
    >>> pretrained_name("_blocks.3._bn1.running_var"), pretrained_name("_fc.weight")
    ('backbone.blocks.3.dw.1.running_var', None)
    >>> pretrained_name("_conv_stem.weight"), pretrained_name("_bn0.bias")
    ('backbone.stem.0.weight', 'backbone.stem.1.bias')
    """
    parts = key.split(".")
    if parts[0] == "_conv_stem":
        return f"{prefix}.stem.0.{parts[-1]}"
    if parts[0] == "_bn0":
        return f"{prefix}.stem.1.{parts[-1]}"
    if parts[0] == "_blocks" and len(parts) == 4 and parts[2] in _PRETRAINED_NAMES:
        return f"{prefix}.blocks.{parts[1]}.{_PRETRAINED_NAMES[parts[2]]}.{parts[3]}"
    return None
