"""The learned inpainter: a small U-Net of partial convolutions (Liu et al., ECCV 2018).

A partial convolution sees only valid (unmasked) pixels: it convolves `x * m`, rescales
by `window / sum(m)` so that the answer does not depend on how many pixels were valid,
and marks its output valid wherever any input in the window was (the mask update). After
enough layers the whole hole is valid and the decoder fills it from the context.

Noise at test time: the decoder keeps channel dropout, drawn from an explicit
`torch.Generator`, so one seed gives one inpainting and several seeds give samples whose
spread is the inpainting's own uncertainty (the paper's second source of uncertainty).
No global random state is read or changed.

This is the training side (it imports torch); inference runs the same network, built from
the same `pconv_layers.PConvSpec`, on ONNX Runtime (`pconv_onnx`, `inpainter`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from skyroute.occlusion.pconv_layers import DEFAULT_CONFIG, SLOPE, PConvSpec


class PartialConv2d(nn.Module):
    """Convolution over valid pixels only, renormalised, with the mask update.

    `forward(x, m)` with `m` a `(N,1,H,W)` float map, 1 = valid. Returns the output and
    the updated mask (1 wherever the window saw at least one valid pixel).
    """

    def __init__(self, cin: int, cout: int, k: int, stride: int = 1):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride, k // 2, bias=True)
        self.register_buffer("ones", torch.ones(1, 1, k, k), persistent=False)
        self.window = float(k * k)
        self.stride = stride

    def forward(self, x: torch.Tensor, m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            count = F.conv2d(m, self.ones, stride=self.stride, padding=self.ones.shape[-1] // 2)
            new_m = (count > 0).to(x.dtype)
            ratio = self.window / count.clamp(min=1.0) * new_m
        bias = self.conv.bias.view(1, -1, 1, 1)
        raw = F.conv2d(x * m, self.conv.weight, None, self.conv.stride, self.conv.padding)
        return (raw * ratio + bias) * new_m, new_m


def channel_dropout(
    x: torch.Tensor, p: float, generator: torch.Generator | None
) -> torch.Tensor:
    """Drop whole channels with probability `p` (rescaled), drawing from `generator`."""
    if p <= 0:
        return x
    keep = torch.rand(x.shape[0], x.shape[1], 1, 1, generator=generator, device=x.device)
    return x * (keep >= p).to(x.dtype) / (1.0 - p)


class PConvUNet(nn.Module):
    """Encoder of strided partial convolutions, decoder of upsample + skip + partial conv.

    Input: RGB in [0,1] with holes, and the validity mask. Output: RGB in [0,1] everywhere;
    callers keep the visible pixels and take the output only inside the hole.

    With `base="telea"` the network refines a diffusion fill instead of painting from
    nothing: the output is `clamp(base + head(h), 0, 1)` with the head initialised to
    zero, so training starts from OpenCV's Telea fill and learns what diffusion cannot
    (straight road edges and markings, the ground under a canopy).
    """

    def __init__(self, channels: list[int] | None = None, dropout: float = 0.1,
                 kernel_first: int = 5, base: str | None = None):
        super().__init__()
        spec = PConvSpec(tuple(channels or DEFAULT_CONFIG["channels"]), dropout,
                         kernel_first, base)
        self.spec = spec
        self.dropout = float(dropout)
        self.base = base
        self.enc = nn.ModuleList(PartialConv2d(layer.cin, layer.cout, layer.kernel,
                                               layer.stride) for layer in spec.encoder())
        self.dec = nn.ModuleList(PartialConv2d(layer.cin, layer.cout, layer.kernel,
                                               layer.stride) for layer in spec.decoder())
        self.head = nn.Conv2d(spec.decoder()[-1].cout, 3, 1)
        if base is not None:
            with torch.no_grad():
                self.head.weight.zero_()
                self.head.bias.zero_()

    @property
    def multiple(self) -> int:
        """Height and width must be multiples of this (one halving per level)."""
        return self.spec.multiple

    def forward(
        self,
        x: torch.Tensor,
        m: torch.Tensor,
        generator: torch.Generator | None = None,
        base: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """`x` (N,3,H,W) in [0,1], `m` (N,1,H,W) 1 = valid; `base` the coarse fill."""
        if (base is None) != (self.base is None):
            raise ValueError(f"this network needs base={self.base!r} fills")
        feats = [(x, m)]
        h, hm = x, m
        for layer in self.enc:
            h, hm = layer(h, hm)
            h = F.leaky_relu(h, SLOPE)
            feats.append((h, hm))
        feats.pop()
        for layer in self.dec:
            skip, sm = feats.pop()
            h = F.interpolate(h, size=skip.shape[-2:], mode="nearest")
            hm = F.interpolate(hm, size=skip.shape[-2:], mode="nearest")
            h = torch.cat([h, skip], 1)
            # A skip pixel is valid where the skip was; the upsampled half where the deeper
            # level was. One mask for the concatenation: valid if either half is.
            hm = torch.maximum(hm, sm)
            h, hm = layer(h, hm)
            h = F.leaky_relu(h, SLOPE)
            h = channel_dropout(h, self.dropout, generator)
        if base is None:
            return torch.sigmoid(self.head(h))
        return (base + self.head(h)).clamp(0.0, 1.0)


def build(config: dict[str, Any] | None = None) -> PConvUNet:
    """An untrained network from a card's `config` (`PConvSpec.from_config`: defaults for
    missing keys); the global RNG is left as it was."""
    spec = PConvSpec.from_config(config)
    with torch.random.fork_rng(devices=[]):  # initial weights must not move the global RNG
        return PConvUNet(list(spec.channels), spec.dropout, spec.kernel_first, spec.base)


def rgb_tensor(image: np.ndarray) -> torch.Tensor:
    """uint8 `(N,H,W,3)` to float `(N,3,H,W)` in [0,1]."""
    return torch.from_numpy(np.array(image, np.uint8)).permute(0, 3, 1, 2).float() / 255.0


class PatchDiscriminator(nn.Module):
    """A small PatchGAN: one real/fake score per ~22-pixel patch (training only)."""

    def __init__(self, width: int = 32):
        super().__init__()
        w = width
        self.net = nn.Sequential(
            nn.Conv2d(4, w, 4, 2, 1), nn.LeakyReLU(0.2),
            nn.Conv2d(w, 2 * w, 4, 2, 1), nn.LeakyReLU(0.2),
            nn.Conv2d(2 * w, 4 * w, 4, 2, 1), nn.LeakyReLU(0.2),
            nn.Conv2d(4 * w, 1, 3, 1, 1),
        )

    def forward(self, img: torch.Tensor, hole: torch.Tensor) -> torch.Tensor:
        """Scores for an image given the hole it was filled in (so it can judge the fill)."""
        return self.net(torch.cat([img * 2 - 1, hole], 1))


# --- losses -------------------------------------------------------------------------------


def total_variation(img: torch.Tensor, region: torch.Tensor) -> torch.Tensor:
    """Mean absolute difference of neighbours where either neighbour is in `region`."""
    dr = (img[..., 1:, :] - img[..., :-1, :]).abs()
    dc = (img[..., :, 1:] - img[..., :, :-1]).abs()
    rr = torch.maximum(region[..., 1:, :], region[..., :-1, :])
    rc = torch.maximum(region[..., :, 1:], region[..., :, :-1])
    return ((dr * rr).sum() + (dc * rc).sum()) / (3 * (rr.sum() + rc.sum()).clamp(min=1.0))


def reconstruction_losses(
    out: torch.Tensor, target: torch.Tensor, hole: torch.Tensor
) -> dict[str, torch.Tensor]:
    """Liu et al.'s pixel losses: L1 in the hole, L1 outside it, TV of the composite.

    `hole` is `(N,1,H,W)` with 1 = to fill. Hole and valid L1 are normalised by their own
    pixel counts, so the weighting between them does not drift with the hole's size.
    """
    diff = (out - target).abs()
    valid = 1.0 - hole
    l_hole = (diff * hole).sum() / (3 * hole.sum()).clamp(min=1.0)
    l_valid = (diff * valid).sum() / (3 * valid.sum()).clamp(min=1.0)
    comp = out * hole + target * valid
    grown = F.max_pool2d(hole, 3, 1, 1)
    return {"hole": l_hole, "valid": l_valid, "tv": total_variation(comp, grown)}


def to_tensor(image, hole) -> tuple[torch.Tensor, torch.Tensor]:
    """uint8 `(N,H,W,3)` images and bool `(N,H,W)` holes to net inputs `x, m_valid`."""
    x = rgb_tensor(image)
    valid = (~torch.as_tensor(hole)).float().unsqueeze(1)
    return x * valid, valid
