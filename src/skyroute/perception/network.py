"""The Bayesian segmentation network: a deterministic trunk plus a cheap stochastic branch.

Why this shape. Bayesian SegNet keeps dropout on at test time in its deep blocks and averages
n forward passes. Twenty full passes are too slow on a CPU, so the network is split in two:

* a deterministic *trunk* (encoder to 1/16 resolution and a light full-resolution decoder
  fed only by the shallow encoder stages) computes local, sharp per-pixel logits once;
* a stochastic *context branch* (dropout on the deep 1/8 and 1/16 encoder features, two small
  convolutions) produces coarse 1/8-resolution logits, upsampled and added to the trunk's.

Adding upsampled coarse scores to fine ones is FCN-8s score fusion; it is exactly what a
linear head over concatenated fine and upsampled coarse features computes, because bilinear
upsampling commutes with a 1x1 convolution. Only the branch is sampled, batched over the n
samples, so n = 20 costs little more than one pass. The full-resolution decoder never sees the
deep features directly: all long-range context goes through the dropout branch, so the
network cannot learn to ignore the noise, and the sample variance is large where context
decides the label (boundaries, occluded or unusual regions) and small where it does not.

Dropout uses explicit masks drawn from a caller's `torch.Generator` (training), or at
inference keyed to absolute image cells by a `noise.NoiseField`, never the global RNG, so
the same seed gives the same samples, and a tile gets the masks the whole image gets there.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from skyroute.perception.netconfig import (  # noqa: F401 (re-exported)
    ABSENT_CLASS_BIAS,
    LEAN_SCALE,
    STRIDE,
    NetConfig,
    check_input,
    grow_class_arrays,
    head_names,
    image_centre,
    input_array,
    lean_field_array,
    normalize,
)
from skyroute.perception.noise import NoiseField


def conv_bn(cin: int, cout: int, stride: int = 1, k: int = 3) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class ContextBlock(nn.Module):
    """`x + BN(conv_dilated(ReLU(BN(conv_dilated(x)))))`, ReLU after the sum. The last BN
    starts at zero, so a new block is the identity: a trained network gains one without
    forgetting what it knew."""

    def __init__(self, width: int, dilation: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(width, width, 3, padding=dilation, dilation=dilation, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, padding=dilation, dilation=dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        nn.init.zeros_(self.bn2.weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        return F.relu(x + self.bn2(self.conv2(y)))


def dropout(x: torch.Tensor, p: float, generator: torch.Generator | NoiseField | None,
            site: int = 0, stride: int = STRIDE) -> torch.Tensor:
    """Inverted element-wise dropout (always on: MC dropout), masks from `generator`; a
    `NoiseField` keys them to the absolute cells of features of `stride` px (`site`: the
    layer, so that layers at one stride get different masks)."""
    if p <= 0.0:
        return x
    if isinstance(generator, NoiseField):
        keep = generator.keep(x.shape, p, site, stride).to(x.device)
    else:
        keep = torch.rand(x.shape, generator=generator, device=x.device, dtype=x.dtype) >= p
    return x * keep / (1.0 - p)


class SegNet(nn.Module):
    """Compact encoder–decoder with an MC-dropout context branch (see the module docstring)."""

    def __init__(self, config: NetConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or NetConfig()
        w0, w1, w2, w3, w4 = cfg.widths
        b = cfg.branch_width
        k = cfg.num_classes
        # encoder
        self.enc0 = conv_bn(cfg.in_channels, w0)
        self.enc1 = nn.Sequential(conv_bn(w0, w1, 2), conv_bn(w1, w1))
        self.enc2 = nn.Sequential(conv_bn(w1, w2, 2), conv_bn(w2, w2))
        self.enc3 = nn.Sequential(conv_bn(w2, w3, 2), conv_bn(w3, w3))
        self.enc4 = nn.Sequential(conv_bn(w3, w4, 2), conv_bn(w4, w4))
        self.context = nn.Sequential(*(ContextBlock(w4, 2 ** i)
                                       for i in range(cfg.context_blocks)))
        # deterministic decoder (features up to 1/8), LinkNet-style additive skips
        self.lat3d = nn.Conv2d(w3, w2, 1)
        self.dec2 = conv_bn(w2, w2)
        self.lat2 = nn.Conv2d(w2, w1, 1)
        self.dec1 = conv_bn(w1, w1)
        self.lat1 = nn.Conv2d(w1, w0, 1)
        self.dec0 = conv_bn(w0, w0)
        self.head = nn.Conv2d(w0, k, 1)
        # stochastic context branch (dropout in the deep blocks)
        self.ctx4 = conv_bn(w4, b)
        self.lat3 = nn.Conv2d(w3, b, 1)
        self.ctx3 = conv_bn(b, b)
        self.ctx_head = nn.Conv2d(b, k, 1)
        if cfg.visible_head:  # what the camera sees, from the same features
            self.vis_dec = nn.Conv2d(w0, w0, 3, padding=1)
            self.vis_head = nn.Conv2d(w0, k, 1)
            self.vis_ctx_head = nn.Conv2d(b, k, 1)
        # softmax temperature, fitted on validation data after training (calibration)
        self.register_buffer("temperature", torch.ones(()))

    # -- the two halves -------------------------------------------------------------------
    def trunk(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Deterministic part: `(fine_logits (B,K,H,W), f3 (B,C,H/8,W/8), f4 (B,C,H/16,W/16))`.

        `x` is `(B, config.in_channels, H, W)`: the normalized image, then the lean field.
        With a visible head the logits have `config.outputs` (2K) channels.
        """
        d0, f3, f4 = self.features(x)
        out = self.head(d0)
        if self.config.visible_head:
            out = torch.cat([out, self.visible_fine(d0)], 1)
        return out, f3, f4

    def visible_fine(self, d0: torch.Tensor) -> torch.Tensor:
        """The visible head's fine logits `(B,K,H,W)` from the decoder's features."""
        return self.vis_head(F.relu(self.vis_dec(d0)))

    def features(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """What the trunk's heads read: `(d0 (B,C0,H,W), f3, f4)`, the full-resolution
        decoder's features and the deep ones the branch reads (`trunk` without heads)."""
        check_input(tuple(x.shape), self.config)
        f0 = self.enc0(x)
        f1 = self.enc1(f0)
        f2 = self.enc2(f1)
        f3 = self.enc3(f2)
        f4 = self.context(self.enc4(f3))
        d2 = self.dec2(f2 + F.interpolate(self.lat3d(f3), scale_factor=2.0, mode="bilinear"))
        d1 = self.dec1(f1 + F.interpolate(self.lat2(d2), scale_factor=2.0, mode="bilinear"))
        d0 = self.dec0(f0 + F.interpolate(self.lat1(d1), scale_factor=2.0, mode="bilinear"))
        return d0, f3, f4

    def branch(
        self,
        f3: torch.Tensor,
        f4: torch.Tensor,
        samples: int,
        generator: torch.Generator | NoiseField | None,
        p: float | None = None,
    ) -> torch.Tensor:
        """Stochastic part: coarse logits `(B*samples, K, H/8, W/8)`, one dropout draw each
        (`config.outputs` channels with a visible head).

        Sample s of batch item b is row `b*samples + s` (a `NoiseField` keys row n's masks
        as sample n: give it one image at a time). `p=0` gives the deterministic
        (weight-averaged) approximation used for fast validation.
        """
        c = self.branch_features(f3, f4, samples, generator, p)
        if self.config.visible_head:
            return torch.cat([self.ctx_head(c), self.vis_ctx_head(c)], 1)
        return self.ctx_head(c)

    def branch_features(self, f3: torch.Tensor, f4: torch.Tensor, samples: int,
                        generator: torch.Generator | NoiseField | None,
                        p: float | None = None) -> torch.Tensor:
        """What the branch's heads read: `(B*samples, b, H/8, W/8)`, dropout applied
        (`branch` without heads)."""
        p = self.config.dropout if p is None else p
        c3 = self.lat3(f3)  # projected once; dropout acts on its units, per sample
        if samples > 1:
            c3 = c3.repeat_interleave(samples, dim=0)
            f4 = f4.repeat_interleave(samples, dim=0)
        c4 = self.ctx4(dropout(f4, p, generator, 0, STRIDE))
        c3 = dropout(c3, p, generator, 1, STRIDE // 2)
        c = self.ctx3(F.relu(c3 + F.interpolate(c4, scale_factor=2.0, mode="bilinear")))
        return dropout(c, p, generator, 2, STRIDE // 2)

    @staticmethod
    def fuse(fine: torch.Tensor, coarse: torch.Tensor) -> torch.Tensor:
        """Full-resolution logits: fine logits plus the ×8-upsampled coarse ones."""
        up = F.interpolate(coarse, size=fine.shape[-2:], mode="bilinear")
        return up.add_(fine)

    def forward(
        self, x: torch.Tensor, generator: torch.Generator | None = None, p: float | None = None
    ) -> torch.Tensor:
        """One MC sample per image: logits `(B,K,H,W)` (before the temperature); with a
        visible head `config.outputs` (2K) channels, the ground's K first."""
        fine, f3, f4 = self.trunk(x)
        return self.fuse(fine, self.branch(f3, f4, 1, generator, p))


#: The bias of a new class when a grown network is trained: about 1 % at the start.
TRAIN_NEW_CLASS_BIAS = -4.0


def grow_classes(tensors: dict[str, torch.Tensor], config: NetConfig, num_classes: int,
                 bias: float = ABSENT_CLASS_BIAS) -> tuple[dict[str, torch.Tensor], NetConfig]:
    """`netconfig.grow_class_arrays` on torch tensors. Training starts from a milder `bias`
    (`TRAIN_NEW_CLASS_BIAS`): Adam moves a bias by about the learning rate per step, so
    from -30 the network could only reach a new class by distorting its features.

    Examples
    --------
    >>> net = SegNet(NetConfig(num_classes=2))
    >>> t, cfg = grow_classes(net.state_dict(), net.config, 3)
    >>> cfg.num_classes, tuple(t["head.weight"].shape)
    (3, (3, 24, 1, 1))
    """
    if num_classes == config.num_classes:
        return tensors, config
    changed = {f"{h}.{p}": tensors[f"{h}.{p}"] for h in head_names(config)
               for p in ("weight", "bias")}
    grown, config = grow_class_arrays({k: v.detach().cpu().float().numpy() for k, v in
                                       changed.items()}, config, num_classes, bias)
    out = dict(tensors)
    for k, v in changed.items():  # back in the file's dtype (bfloat16 has no numpy twin)
        out[k] = torch.from_numpy(grown[k]).to(device=v.device, dtype=v.dtype)
    return out, config


def grow_inputs(tensors: dict[str, torch.Tensor], config: NetConfig
                ) -> tuple[dict[str, torch.Tensor], NetConfig]:
    """Tensors and config of the same network with the lean-field inputs added at zero
    weight: it computes exactly what it did, and training teaches it to use them.

    Examples
    --------
    >>> net = SegNet(NetConfig(num_classes=2))
    >>> t, cfg = grow_inputs(net.state_dict(), net.config)
    >>> cfg.lean_field, tuple(t["enc0.0.weight"].shape)
    (True, (24, 5, 3, 3))
    """
    if config.lean_field:
        return tensors, config
    out = dict(tensors)
    w = tensors["enc0.0.weight"]
    out["enc0.0.weight"] = torch.cat([w, w.new_zeros((w.shape[0], 2) + tuple(w.shape[2:]))], 1)
    return out, replace(config, lean_field=True)


def lean_field(shape: tuple[int, int], nadir: tuple[float, float] | None,
               offset: tuple[int, int] = (0, 0)) -> torch.Tensor:
    """`netconfig.lean_field_array` as a torch tensor (for training batches).

    Examples
    --------
    >>> lean_field((1, 3), nadir=(0.0, 1.0)) * LEAN_SCALE
    tensor([[[[-1.,  0.,  1.]],
    <BLANKLINE>
             [[ 0.,  0.,  0.]]]])
    """
    return torch.from_numpy(np.ascontiguousarray(lean_field_array(shape, nadir, offset)))


def with_field(x: torch.Tensor, config: NetConfig, field: torch.Tensor | None = None
               ) -> torch.Tensor:
    """The network's input from normalized images `x`: with a lean-field network, the
    `field` `(B or 1, 2, H, W)` appended (zeros, orthographic, when None); else `x`.

    Examples
    --------
    >>> x = torch.zeros(2, 3, 16, 16)
    >>> tuple(with_field(x, NetConfig(lean_field=True)).shape), with_field(x, NetConfig()) is x
    ((2, 5, 16, 16), True)
    """
    if not config.lean_field:
        return x
    if field is None:
        field = torch.zeros((1, 2) + tuple(x.shape[-2:]))
    return torch.cat([x, field.to(x.dtype).expand(x.shape[0], -1, -1, -1)], 1)


def network_input(images: torch.Tensor, config: NetConfig,
                  nadir: tuple[float, float] | None = None,
                  offset: tuple[int, int] = (0, 0)) -> torch.Tensor:
    """`netconfig.input_array` for a torch batch `(B,3,h,w)` of uint8-range images.

    Examples
    --------
    >>> x = torch.zeros(1, 3, 20, 30)
    >>> tuple(network_input(x, NetConfig(lean_field=True), (9.5, 14.5)).shape)
    (1, 5, 32, 32)
    """
    x = input_array(images.detach().cpu().numpy(), config, nadir, offset)
    return torch.from_numpy(x).to(images.device)
