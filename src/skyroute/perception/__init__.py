"""skyroute.perception: Bayesian (MC-dropout) segmentation of drone images.

`load_segmenter(name="default") -> Segmenter`; `Segmenter.predict(image, samples=20,
seed=None, keep_samples=False) -> Prediction`; `warmup()` loads the compiled moments
kernels (numba) ahead of the first prediction. The names are loaded on first use so that
the CLI (`skyroute.cli.perception`) does not pay for importing torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyroute.lazy import lazy_exports

__all__ = ["Prediction", "Segmenter", "TrunkPass", "as_rgb", "load_segmenter", "warmup"]
__getattr__ = lazy_exports(__name__, {"Prediction": "prediction", "Segmenter": "predict",
                                       "TrunkPass": "predict", "as_rgb": "predict",
                                       "load_segmenter": "load", "warmup": "_moments"})

if TYPE_CHECKING:
    from skyroute.perception._moments import warmup
    from skyroute.perception.load import load_segmenter
    from skyroute.perception.predict import Segmenter, TrunkPass, as_rgb
    from skyroute.perception.prediction import Prediction
