"""The perception modes, one module each, behind one registry.

A mode is a function of the `Stage` (the checked photo, models and options) returning a
`ModeResult`, registered by name with the models it runs (`register_perception`). The
built-in modes register themselves when this package is imported: `amodal`, `auto`,
`inpaint`, `raw` (in that order, which is `PERCEPTIONS`'s). A new mode is one module here
and one line below.
"""

from __future__ import annotations

from skyroute.pipeline.modes import amodal, auto, inpaint, raw  # noqa: F401 - registers them
from skyroute.pipeline.modes.registry import (
    Mode,
    get_mode,
    perception_needs,
    register_perception,
)
from skyroute.pipeline.modes.stage import MASK_SAMPLES, ModeResult, Stage, mask_pass

__all__ = ["MASK_SAMPLES", "Mode", "ModeResult", "Stage", "get_mode", "mask_pass",
           "perception_needs", "register_perception"]
