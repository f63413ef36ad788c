"""skyroute.occlusion: where roads may be hidden (masks) and what is under them (inpainting).

Names load on first use: importing this package imports neither OpenCV nor torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyroute.lazy import lazy_exports

_EXPORTS = {
    "INPAINTERS": "api",
    "check_inputs": "checks",
    "classical_inpainters": "api",
    "register_inpainter": "api",
    "inpaint": "api",
    "load_inpainter": "api",
    "auto_mask": "masks",
    "kernel_from_camera": "masks",
    "lean_band": "masks",
    "random_mask": "masks",
    "read_mask": "masks",
}
__all__ = [
    "INPAINTERS",
    "auto_mask",
    "check_inputs",
    "classical_inpainters",
    "inpaint",
    "kernel_from_camera",
    "lean_band",
    "load_inpainter",
    "random_mask",
    "read_mask",
    "register_inpainter",
]
__getattr__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skyroute.occlusion.api import (
        INPAINTERS,
        classical_inpainters,
        inpaint,
        load_inpainter,
        register_inpainter,
    )
    from skyroute.occlusion.checks import check_inputs
    from skyroute.occlusion.masks import (
        auto_mask,
        kernel_from_camera,
        lean_band,
        random_mask,
        read_mask,
    )
