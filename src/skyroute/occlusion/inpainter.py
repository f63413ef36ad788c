"""The trained partial-convolution inpainter, loaded from shipped or user weights."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from skyroute.errors import SkyrouteError
from skyroute.io.weights import check_fits, load_weights
from skyroute.limits import check_memory
from skyroute.occlusion.checks import check_inputs
from skyroute.occlusion.pconv import DEFAULT_CONFIG, PConvUNet, base_fill, rgb_tensor, to_tensor


def make_generator(seed: int | None) -> torch.Generator:
    """A local generator: `seed` fixes it, `None` draws fresh OS entropy."""
    g = torch.Generator()
    if seed is None:
        g.seed()
    else:
        g.manual_seed(int(seed))
    return g


#: Peak memory per pixel of one pconv fill with the default channels, measured at 512² to
#: 2048² (`ru_maxrss`: 343-411 bytes); other widths scale it linearly.
BYTES_PER_PX = 420


def inpaint_bytes(shape: tuple[int, int], samples: int = 1,
                  channels: list[int] | None = None) -> int:
    """Estimated peak memory (bytes) of `samples` pconv fills of an image of `shape`."""
    first = (channels or DEFAULT_CONFIG["channels"])[0]
    h, w = int(shape[0]), int(shape[1])
    return int(h * w * (BYTES_PER_PX * first / DEFAULT_CONFIG["channels"][0] + 15 * samples))


class Inpainter:
    """A `PConvUNet` with its model card; `inpaint` fills holes in uint8 RGB images."""

    def __init__(self, net: PConvUNet, card: dict[str, Any] | None = None):
        self.net = net.eval()
        self.card = dict(card or {})

    def run(
        self, image: np.ndarray, mask: np.ndarray, generator: torch.Generator, samples: int
    ) -> np.ndarray:
        """Raw network fill of checked inputs: `(samples,H,W,3)` uint8, composited."""
        h, w = mask.shape
        k = self.net.multiple
        ph, pw = -h % k, -w % k
        x, m = to_tensor(image[None], mask[None])
        # Padding is marked invalid, so it adds no made-up context.
        x = F.pad(x, (0, pw, 0, ph))
        m = F.pad(m, (0, pw, 0, ph))
        base = base_fill(image[None], mask[None], self.net.base)
        if base is not None:
            base = F.pad(rgb_tensor(base), (0, pw, 0, ph))
        # One sample at a time: a batch of full-size images outgrows the CPU caches and is
        # slower per sample (measured at 512²: 8 at once took 3.6 times as long as 8 in turn).
        with torch.inference_mode():
            out = torch.cat([self.net(x, m, generator, base) for _ in range(samples)])
        out = out[:, :, :h, :w].permute(0, 2, 3, 1).numpy()
        fill = np.clip(np.round(out * 255.0), 0, 255).astype(np.uint8)
        res = np.repeat(image[None], samples, axis=0)
        res[:, mask] = fill[:, mask]
        return res

    def inpaint(
        self, image: np.ndarray, mask: np.ndarray, seed: int | None = None, samples: int = 1
    ) -> np.ndarray:
        """Fill `mask` (True = hole) in `image`; several samples differ by test-time dropout.

        Returns `(H,W,3)` uint8 for `samples == 1`, else `(samples,H,W,3)`. The same
        `seed` gives the same result; an empty mask returns the image unchanged.
        """
        image, mask = check_inputs(image, mask)
        if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) \
                or samples < 1:
            raise SkyrouteError(f"samples must be a positive integer, got {samples!r}")
        if mask.all():
            raise SkyrouteError("mask covers the whole image: there is no visible pixel to fill "
                                "from")
        if not mask.any():
            res = np.repeat(image[None], samples, axis=0)
        else:
            check_memory(inpaint_bytes(mask.shape, int(samples), self.net.channels),
                         f"inpainting {mask.shape[1]}x{mask.shape[0]} pixels (pconv)",
                         "use a smaller image or a classical inpainter (--inpaint telea)")
            res = self.run(image, mask, make_generator(seed), int(samples))
        return res[0] if samples == 1 else res


def build(config: dict[str, Any] | None = None) -> PConvUNet:
    """An untrained network from a card's `config` (defaults for missing keys)."""
    cfg = {**DEFAULT_CONFIG, **(config or {})}
    if config is not None and "base" not in config:  # cards written before bases existed
        cfg["base"] = None
    with torch.random.fork_rng(devices=[]):  # initial weights must not move the global RNG
        return PConvUNet(cfg["channels"], cfg["dropout"], cfg["kernel_first"], cfg["base"])


def load_inpainter(name: str | os.PathLike = "default") -> Inpainter:
    """Load shipped weights by name (`"default"` = `inpainter-default`) or from a file."""
    key = os.fspath(name)
    if not key.endswith(".safetensors") and not key.startswith("inpainter-"):
        key = f"inpainter-{key}"
    tensors, card = load_weights(key)
    config = card.get("config")
    if config is not None and not isinstance(config, dict):
        raise SkyrouteError(f"weights {key}: the model card's config must be a JSON object")
    check_fits(lambda: build(config), tensors, f"weights {key}")
    net = build(config)
    try:
        net.load_state_dict(tensors, strict=True)
    except RuntimeError as e:
        raise SkyrouteError(f"weights {key} do not fit the inpainter network: {e}") from None
    return Inpainter(net, card)
