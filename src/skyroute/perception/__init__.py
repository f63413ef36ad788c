"""skyroute.perception: Bayesian (MC-dropout) segmentation of drone images.

`load_segmenter(name="default") -> Segmenter`; `Segmenter.predict(image, samples=20,
seed=None, keep_samples=False) -> Prediction`. The names are loaded on first use so that
the CLI (which imports `skyroute.perception.commands`) does not pay for importing torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__all__ = ["Prediction", "Segmenter", "as_rgb", "load_segmenter"]

if TYPE_CHECKING:
    from skyroute.perception.predict import Prediction, Segmenter, as_rgb, load_segmenter


def __getattr__(name: str):
    if name in __all__:
        from skyroute.perception import predict

        return getattr(predict, name)
    raise AttributeError(f"module 'skyroute.perception' has no attribute {name!r}")
