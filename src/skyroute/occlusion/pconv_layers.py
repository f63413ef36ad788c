"""The partial-convolution U-Net as data, without torch: its layers, tensor names and shapes.

The torch module (`pconv.PConvUNet`, what training runs), the ONNX graph
(`pconv_onnx.inpainter_model`, what inference runs) and the weight check of
`inpainter.load_inpainter` all build the same network from `PConvSpec`, so it is written
once.

The network: an encoder of strided partial convolutions (the first with a
`kernel_first`-wide kernel, the rest 3×3), a decoder of nearest ×2 upsampling, the skip of
the level above concatenated, and a 3×3 partial convolution, with channel dropout after
each decoder layer, and a 1×1 head to RGB. With a `base` the head refines a coarse fill
(`base_fill`) instead of painting from nothing.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Architecture defaults; the shipped model card repeats what the weights were trained with.
DEFAULT_CONFIG = {"channels": [16, 32, 64, 64, 64], "dropout": 0.1, "kernel_first": 5,
                  "base": "telea"}
#: Coarse fills the network can refine (`base` in the config); None = paint from scratch.
BASES = (None, "telea")
#: Channels of the last decoder layer (the head's input).
LAST_WIDTH = 16
#: LeakyReLU slope after every partial convolution.
SLOPE = 0.2


@dataclass(frozen=True)
class PConvLayer:
    """One partial convolution: module `name` (its tensors `name.conv.weight`, `.bias`),
    `cin` → `cout` channels, a `kernel`×`kernel` window, `stride`."""

    name: str
    cin: int
    cout: int
    kernel: int
    stride: int


@dataclass(frozen=True)
class PConvSpec:
    """The network a model card's `config` describes.

    Examples
    --------
    >>> spec = PConvSpec.from_config(None)
    >>> [(l.name, l.cin, l.cout, l.stride) for l in spec.encoder()][:2]
    [('enc.0', 3, 16, 2), ('enc.1', 16, 32, 2)]
    >>> [(l.name, l.cin, l.cout) for l in spec.decoder()][-1], spec.multiple
    (('dec.4', 19, 16), 32)
    """

    channels: tuple[int, ...] = tuple(DEFAULT_CONFIG["channels"])
    dropout: float = DEFAULT_CONFIG["dropout"]
    kernel_first: int = DEFAULT_CONFIG["kernel_first"]
    base: str | None = DEFAULT_CONFIG["base"]

    def __post_init__(self) -> None:
        ch = self.channels
        if not (isinstance(ch, tuple) and ch and all(_positive_int(c) for c in ch)):
            raise ValueError(f"channels must be a non-empty list of positive integers, "
                             f"got {ch!r}")
        if not _positive_int(self.kernel_first):
            raise ValueError(f"kernel_first must be a positive integer, got "
                             f"{self.kernel_first!r}")
        p = self.dropout
        if isinstance(p, bool) or not isinstance(p, numbers.Real) or not 0 <= p < 1:
            raise ValueError(f"dropout must be a number in [0, 1), got {p!r}")
        if self.base not in BASES:
            raise ValueError(f"unknown base {self.base!r}; known: {BASES}")

    @classmethod
    def from_config(cls, config: dict[str, Any] | None) -> PConvSpec:
        """The spec of a card's `config`: defaults for missing keys (no config at all: the
        defaults; a config without `base`, written before bases existed: no base).

        Examples
        --------
        >>> PConvSpec.from_config({"channels": [8, 8]}).to_dict()
        {'channels': [8, 8], 'dropout': 0.1, 'kernel_first': 5, 'base': None}
        """
        if config is not None and not isinstance(config, dict):
            raise ValueError(f"config must be a JSON object, got {config!r}")
        cfg = {**DEFAULT_CONFIG, **(config or {})}
        if config is not None and "base" not in config:
            cfg["base"] = None
        channels = cfg["channels"]
        return cls(tuple(channels) if isinstance(channels, list | tuple) else channels,
                   cfg["dropout"], cfg["kernel_first"], cfg["base"])

    def to_dict(self) -> dict[str, Any]:
        """The card's `config` of this spec."""
        return {"channels": list(self.channels), "dropout": self.dropout,
                "kernel_first": self.kernel_first, "base": self.base}

    def encoder(self) -> tuple[PConvLayer, ...]:
        """The strided partial convolutions, top level first."""
        cins = (3, *self.channels[:-1])
        return tuple(PConvLayer(f"enc.{i}", cin, c, self.kernel_first if i == 0 else 3, 2)
                     for i, (cin, c) in enumerate(zip(cins, self.channels, strict=True)))

    def decoder(self) -> tuple[PConvLayer, ...]:
        """The decoder's partial convolutions, deepest first: layer i reads the level
        below upsampled and the skip of its own level, concatenated in that order."""
        skips = (3, *self.channels[:-1])[::-1]
        outs = (LAST_WIDTH, *self.channels[:-1])[::-1]
        layers, cin = [], self.channels[-1]
        for i, (skip, cout) in enumerate(zip(skips, outs, strict=True)):
            layers.append(PConvLayer(f"dec.{i}", cin + skip, cout, 3, 1))
            cin = cout
        return tuple(layers)

    @property
    def multiple(self) -> int:
        """Height and width must be multiples of this (one halving per level)."""
        return 2 ** len(self.channels)

    def param_shapes(self) -> dict[str, tuple[int, ...]]:
        """Every tensor of the weights file and its shape.

        Examples
        --------
        >>> PConvSpec.from_config(None).param_shapes()["head.weight"]
        (3, 16, 1, 1)
        """
        shapes: dict[str, tuple[int, ...]] = {}
        for layer in (*self.encoder(), *self.decoder()):
            k = layer.kernel
            shapes[f"{layer.name}.conv.weight"] = (layer.cout, layer.cin, k, k)
            shapes[f"{layer.name}.conv.bias"] = (layer.cout,)
        shapes["head.weight"] = (3, LAST_WIDTH, 1, 1)
        shapes["head.bias"] = (3,)
        return shapes


def base_fill(image: np.ndarray, hole: np.ndarray, base: str | None) -> np.ndarray | None:
    """The coarse fill a network refines: uint8 `(N,H,W,3)` for `(N,H,W,3)` images and
    bool `(N,H,W)` holes (OpenCV's Telea fill; an image without a hole, or all hole, as
    it is); None for a network without a base.

    Examples
    --------
    >>> image = np.full((1, 8, 8, 3), 90, np.uint8)
    >>> hole = np.zeros((1, 8, 8), bool); hole[0, 3:5, 3:5] = True
    >>> image[hole] = 255
    >>> fill = base_fill(image, hole, "telea")[0]  # the grey around the white blot
    >>> bool((abs(fill[hole[0]].astype(int) - 90) <= 2).all()), base_fill(image, hole, None)
    (True, None)
    """
    if base is None:
        return None
    import cv2  # OpenCV: off the start-up path until a network refines a fill

    out = np.empty_like(image)
    for i in range(len(image)):
        if hole[i].any() and not hole[i].all():
            out[i] = cv2.inpaint(np.ascontiguousarray(image[i]), hole[i].astype(np.uint8), 5,
                                 cv2.INPAINT_TELEA)
        else:
            out[i] = image[i]
    return out


def _positive_int(v: Any) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool) and v > 0
