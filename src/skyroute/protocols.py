"""What the pipeline asks of its networks: the `Segmenter` and `Inpainter` contracts.

Any object with these methods will do (a shipped network, a wrapper around your own, a
test's fake): the pipeline never checks a class, only calls what is written here.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np


class Prediction(Protocol):
    """What a segmenter returns for one image (docs/interfaces.md): the arg-max labels of
    the mean of the MC samples, the mean probabilities and U."""

    labels: np.ndarray  # (H, W) uint8 class ids
    mean_probs: np.ndarray  # (K, H, W) float32
    uncertainty: np.ndarray  # (H, W) float32, the paper's U


class Segmenter(Protocol):
    """A Bayesian segmenter: `predict` runs `samples` MC-dropout passes over an
    `uint8 (H, W, 3)` image; the same `seed` gives the same prediction. `card` is its
    model card (name, checksum, …) for summary files. The pipeline passes `offset` (a
    tile's place) only for tiles, and `nadir` (where things lean from) only to a model
    whose `reads_nadir` is true, so a segmenter without them works on any whole photo."""

    card: dict[str, Any]

    def predict(self, image: np.ndarray, samples: int = 20, seed: int | None = None,
                keep_samples: bool = False, resolution: float | None = None,
                offset: tuple[int, int] = (0, 0),
                nadir: tuple[float, float] | str | None = "centre") -> Prediction: ...


class Inpainter(Protocol):
    """A learned inpainter: `inpaint` fills `mask` (True = hole) of an `uint8 (H, W, 3)`
    image and keeps every other pixel; the same `seed` gives the same fill."""

    card: dict[str, Any]

    def inpaint(self, image: np.ndarray, mask: np.ndarray, seed: int | None = None
                ) -> np.ndarray: ...


class NetRuntime(Protocol):
    """What runs a segmentation network's two halves for `perception.predict.Segmenter`:
    torch (`perception.torch_runtime`, also training's network) or ONNX Runtime
    (`perception.onnx_runtime`, no torch import: `skyroute plan` starts in a fraction of
    the time). numpy float32 in and out; logits come divided by the softmax temperature.
    A new runtime is one file with these methods."""

    config: Any  # perception.netconfig.NetConfig
    temperature: float

    def trunk(self, xp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`(1, C_in, H, W)` network input (`netconfig.input_array`) → fine logits
        `(1, K, H, W)`, features f3 `(1, C3, H/8, W/8)` and f4 `(1, C4, H/16, W/16)`."""
        ...

    def branch(self, f3: np.ndarray, f4: np.ndarray, n: int, noise: Any) -> np.ndarray:
        """n MC-dropout draws of the context branch, masks from `noise`
        (`perception.noise.NoiseField`): coarse logits `(n, K, H/8, W/8)`."""
        ...

    def torch_module(self) -> Any:
        """The network as a torch `SegNet` (imports torch): for training-side code."""
        ...
