"""skyroute.training: one training loop with hooks, the trainers it drives, calibration and
out-of-domain fitting (`skyroute train ...`; needs torch, the `train` extra).

`fit(hooks, ...)` (`loop`) owns epochs, steps, the progress bar, validation cadence, the
best state and the time limit; each trainer supplies its batches, loss and validation as
`Hooks`: `train_segmenter` (`segmenter`: the segmenter and the amodal network),
`train_visible_head` (`visible_head`) and the inpainter's `train` (`inpainter`). Beside
them: `calibrate_file` (`calibrate`: the two temperatures of a trained network) and
`fit_ood` (`ood`: the out-of-domain statistics). The names load on first use; nothing on
the `plan` or `view` path imports this package.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyroute.lazy import lazy_exports

_EXPORTS = {
    "Best": "loop",
    "FitResult": "loop",
    "Hooks": "loop",
    "fit": "loop",
    "train_segmenter": "segmenter",
    "train_visible_head": "visible_head",
    "calibrate_file": "calibrate",
    "fit_ood": "ood",
}
__all__ = [
    "Best",
    "FitResult",
    "Hooks",
    "calibrate_file",
    "fit",
    "fit_ood",
    "train_segmenter",
    "train_visible_head",
]
__getattr__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skyroute.training.calibrate import calibrate_file
    from skyroute.training.loop import Best, FitResult, Hooks, fit
    from skyroute.training.ood import fit_ood
    from skyroute.training.segmenter import train_segmenter
    from skyroute.training.visible_head import train_visible_head
