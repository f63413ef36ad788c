"""The trained partial-convolution inpainter on ONNX Runtime, loaded from shipped or user
weights (no torch: the torch network, `pconv.PConvUNet`, is the training side).

Test-time dropout draws from the stream `torch.Generator().manual_seed(seed)` gives on the
CPU (Mersenne Twister MT19937 seeded with the seed's low 32 bits, a float from the low 24
bits of each 32-bit word), in the order the torch network draws, so a seed gives the same
fill here as through `PConvUNet`; the graph (`pconv_onnx`) agrees with the module to float
rounding.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.io.weights import check_shapes, load_weights
from skyroute.limits import check_memory
from skyroute.occlusion.checks import check_inputs
from skyroute.occlusion.pconv_layers import DEFAULT_CONFIG, PConvSpec, base_fill
from skyroute.occlusion.pconv_onnx import inpainter_model
from skyroute.ort import cpu_session

#: Peak memory per pixel of one pconv fill with the default channels on ONNX Runtime, the
#: growth of `ru_maxrss` over the loaded network (0.1.0, 2026-12-24): 496 bytes at 512²
#: (a job `limits.SMALL_JOB_BYTES` lets through), 422 at 1024², 400 at 2048²; other
#: widths scale it linearly.
BYTES_PER_PX = 420
_MT_N = 624  # words of MT19937's state


def inpaint_bytes(shape: tuple[int, int], samples: int = 1,
                  channels: list[int] | None = None) -> int:
    """Estimated peak memory (bytes) of `samples` pconv fills of an image of `shape`.

    Examples
    --------
    >>> inpaint_bytes((100, 100))
    4350000
    """
    first = (channels or DEFAULT_CONFIG["channels"])[0]
    h, w = int(shape[0]), int(shape[1])
    return int(h * w * (BYTES_PER_PX * first / DEFAULT_CONFIG["channels"][0] + 15 * samples))


def dropout_stream(seed: int | None) -> np.random.MT19937:
    """The random words `torch.Generator().manual_seed(seed)` draws on the CPU: MT19937
    seeded with the low 32 bits of `seed` (Matsumoto and Nishimura's `init_genrand`);
    `None` seeds it from fresh OS entropy.

    Examples
    --------
    >>> [int(v) for v in dropout_stream(5489).random_raw(2)]  # the reference's first words
    [3499211612, 581869302]
    """
    if seed is None:
        return np.random.MT19937()
    key = [int(seed) & 0xFFFFFFFF]
    for j in range(1, _MT_N):
        prev = key[-1]
        key.append((1812433253 * (prev ^ (prev >> 30)) + j) & 0xFFFFFFFF)
    stream = np.random.MT19937(0)
    stream.state = {"bit_generator": "MT19937",
                    "state": {"key": np.array(key, np.uint32), "pos": _MT_N}}
    return stream


def dropout_keeps(stream: np.random.MT19937, spec: PConvSpec) -> dict[str, np.ndarray]:
    """One sample's channel-dropout keeps, graph inputs `keep{i}` `(1, C_i, 1, 1)` of 0/1,
    drawn as `pconv.channel_dropout`'s `torch.rand` draws them: a channel is kept where
    its uniform draw (24 bits) is >= p.

    Examples
    --------
    >>> keeps = dropout_keeps(dropout_stream(0), PConvSpec((4, 4), 0.5, 3, None))
    >>> sorted(keeps), keeps["keep0"].shape, sorted(set(keeps["keep0"].ravel().tolist()))
    (['keep0', 'keep1'], (1, 4, 1, 1), [0.0, 1.0])
    """
    p = np.float32(spec.dropout)
    keeps = {}
    for i, layer in enumerate(spec.decoder()):
        words = stream.random_raw(layer.cout)
        u = (words & 0xFFFFFF).astype(np.float32) * np.float32(2.0 ** -24)
        keeps[f"keep{i}"] = (u >= p).astype(np.float32).reshape(1, -1, 1, 1)
    return keeps


def _chw(image: np.ndarray) -> np.ndarray:
    """uint8 `(H,W,3)` to float32 `(1,3,H,W)` in [0,1] (`pconv.rgb_tensor`)."""
    return np.ascontiguousarray(image.transpose(2, 0, 1)[None], np.float32) / np.float32(255)


class Inpainter:
    """The pconv network (its weights and `PConvSpec`) with its model card, on ONNX
    Runtime; `inpaint` fills holes in uint8 RGB images.

    `threads` is ONNX Runtime's thread count (None: the CPUs this process may use).
    `Inpainter.from_module` takes a torch `PConvUNet` (training's network).

    Examples
    --------
    >>> spec = PConvSpec((4, 4), 0.1, 3, None)
    >>> rng = np.random.default_rng(0)
    >>> t = {k: rng.normal(0, 0.3, s).astype(np.float32)
    ...      for k, s in spec.param_shapes().items()}
    >>> inp = Inpainter(t, spec, threads=1)
    >>> img = np.full((10, 12, 3), 90, np.uint8)
    >>> hole = np.zeros((10, 12), bool); hole[3:6, 4:8] = True
    >>> out = inp.inpaint(img, hole, seed=1, samples=2)
    >>> out.shape, bool((out[:, ~hole] == img[~hole]).all())
    ((2, 10, 12, 3), True)
    """

    def __init__(self, tensors: Mapping[str, Any], spec: PConvSpec,
                 card: dict[str, Any] | None = None, threads: int | None = None) -> None:
        arrays = {k: np.asarray(v, np.float32) for k, v in tensors.items()}
        check_shapes(spec.param_shapes(), {k: v.shape for k, v in arrays.items()},
                     "inpainter weights")
        self.spec = spec
        self.tensors = arrays
        self.card = dict(card or {})
        self._session = cpu_session(inpainter_model(spec, arrays), threads)

    @classmethod
    def from_module(cls, net: Any, card: dict[str, Any] | None = None,
                    threads: int | None = None) -> Inpainter:
        """The inpainter of a torch `pconv.PConvUNet` (its weights as they are now)."""
        tensors = {k: v.detach().cpu().numpy() for k, v in net.state_dict().items()}
        return cls(tensors, net.spec, card, threads)

    def network_output(self, image: np.ndarray, mask: np.ndarray, seed: int | None,
                       samples: int) -> np.ndarray:
        """The network's float output `(samples,3,H,W)` in [0,1] for checked inputs
        (`PConvUNet.forward` on the padded image, cropped back), sample s with the
        dropout of the s-th forward pass from `dropout_stream(seed)`."""
        h, w = mask.shape
        k = self.spec.multiple
        pad = ((0, 0), (0, 0), (0, -h % k), (0, -w % k))
        valid = (~mask).astype(np.float32)[None, None]
        # Padding is marked invalid, so it adds no made-up context.
        feeds = {"x": np.pad(_chw(image) * valid, pad), "m": np.pad(valid, pad)}
        base = base_fill(image[None], mask[None], self.spec.base)
        if base is not None:
            feeds["base"] = np.pad(_chw(base[0]), pad)
        stream = dropout_stream(seed)
        out = []
        for _ in range(samples):
            if self.spec.dropout > 0:
                feeds.update(dropout_keeps(stream, self.spec))
            out.append(self._session.run(None, feeds)[0][:, :, :h, :w])
        return np.concatenate(out)

    def run(self, image: np.ndarray, mask: np.ndarray, seed: int | None, samples: int
            ) -> np.ndarray:
        """Raw network fill of checked inputs: `(samples,H,W,3)` uint8, composited."""
        out = self.network_output(image, mask, seed, samples).transpose(0, 2, 3, 1)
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
            check_memory(inpaint_bytes(mask.shape, int(samples), list(self.spec.channels)),
                         f"inpainting {mask.shape[1]}x{mask.shape[0]} pixels (pconv)",
                         "use a smaller image or a classical inpainter (--inpaint telea)")
            res = self.run(image, mask, seed, int(samples))
        return res[0] if samples == 1 else res


def load_inpainter(name: str | os.PathLike = "default", threads: int | None = None
                   ) -> Inpainter:
    """Load shipped weights by name (`"default"` = `inpainter-default`) or from a file.

    Examples
    --------
    >>> inp = load_inpainter("auto", threads=1)
    >>> inp.spec.base, inp.card["command"].split()[:3]
    ('telea', ['skyroute', 'train', 'inpaint'])
    """
    key = os.fspath(name)
    if not key.endswith(".safetensors") and not key.startswith("inpainter-"):
        key = f"inpainter-{key}"
    tensors, card = load_weights(key, framework="numpy")
    try:
        spec = PConvSpec.from_config(card.get("config"))
    except (ValueError, TypeError) as e:
        raise SkyrouteError(f"weights {key}: the model card describes no valid network "
                            f"({e})") from None
    check_shapes(spec.param_shapes(), {k: tuple(v.shape) for k, v in tensors.items()},
                 f"weights {key}")
    return Inpainter(tensors, spec, card, threads)
