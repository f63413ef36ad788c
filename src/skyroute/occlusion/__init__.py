"""skyroute.occlusion: where roads may be hidden (masks) and what is under them (inpainting).

Importing this package does not import torch; the network loads on first use.
"""

from skyroute.occlusion.api import INPAINTERS, check_inputs, inpaint, load_inpainter
from skyroute.occlusion.masks import auto_mask, kernel_from_camera, random_mask, read_mask

__all__ = [
    "INPAINTERS",
    "auto_mask",
    "check_inputs",
    "inpaint",
    "kernel_from_camera",
    "load_inpainter",
    "random_mask",
    "read_mask",
]
