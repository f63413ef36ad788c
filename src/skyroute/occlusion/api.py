"""One signature for every inpainter: `inpaint(image, mask, method=...)`, and the
registry of methods behind it.

A method is one function registered by name (`register_inpainter`); `INPAINTERS` lists
them in registration order, the paper's baselines first. Adding one is one function with
the decorator, in any module imported before it is used.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TYPE_CHECKING

import cv2
import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.occlusion import classical
from skyroute.occlusion.checks import check_inputs

if TYPE_CHECKING:
    from skyroute.protocols import Inpainter

#: method name -> (fill function, whether it is a trained network)
_METHODS: dict[str, tuple[Callable[..., np.ndarray], bool]] = {}
#: Inpainting methods by name, in registration order (the paper's baselines first).
INPAINTERS: tuple[str, ...] = ()


def register_inpainter(name: str, *, network: bool = False):
    """Add an inpainting method under `name`.

    The decorated function is called as `fn(image, mask, *, seed, labels, inpainter)`
    with a checked `uint8 (H,W,3)` image and a bool hole that has both hole and visible
    pixels, and returns the filled `uint8 (H,W,3)` image. `network` marks a trained
    network (the evaluation lists those apart from the classical fills).
    """
    def add(fn: Callable[..., np.ndarray]) -> Callable[..., np.ndarray]:
        global INPAINTERS
        _METHODS[name] = (fn, network)
        INPAINTERS = tuple(_METHODS)
        return fn
    return add


def classical_inpainters() -> tuple[str, ...]:
    """The registered methods that are not trained networks.

    Examples
    --------
    >>> classical_inpainters()
    ('mean', 'patch', 'navier-stokes', 'telea')
    """
    return tuple(name for name, (_, network) in _METHODS.items() if not network)


@register_inpainter("mean")
def _mean(image, mask, *, seed, labels, inpainter):
    return classical.mean_fill(image, mask, labels)


@register_inpainter("patch")
def _patch(image, mask, *, seed, labels, inpainter):
    return classical.patch_fill(image, mask, labels)


@register_inpainter("navier-stokes")
def _navier_stokes(image, mask, *, seed, labels, inpainter):
    return classical.opencv_fill(image, mask, flags=cv2.INPAINT_NS)


@register_inpainter("telea")
def _telea(image, mask, *, seed, labels, inpainter):
    return classical.opencv_fill(image, mask, flags=cv2.INPAINT_TELEA)


@register_inpainter("pconv", network=True)
def _pconv(image, mask, *, seed, labels, inpainter):
    if inpainter is None:
        inpainter = load_inpainter()
    return inpainter.inpaint(image, mask, seed=seed)


def inpaint(
    image: np.ndarray,
    mask: np.ndarray,
    method: str = "pconv",
    *,
    seed: int | None = None,
    labels: np.ndarray | None = None,
    inpainter: Inpainter | None = None,
) -> np.ndarray:
    """Fill the masked pixels of an aerial image; pixels outside the mask are kept as they are.

    Parameters
    ----------
    image
        `uint8 (H,W,3)` RGB.
    mask
        `(H,W)` bool, True = to fill (a hidden road may be there).
    method
        One of `INPAINTERS` (registered with `register_inpainter`): `mean` (mean road
        colour), `patch` (a tiled road patch), `navier-stokes` and `telea` (OpenCV),
        `pconv` (the trained network).
    seed
        `pconv` only: fixes its test-time dropout; `None` draws a fresh sample.
    labels
        `mean`/`patch` only: class ids of `image`, to find road pixels by label
        instead of by colour.
    inpainter
        `pconv` only: a loaded `load_inpainter` result (else the default weights are
        loaded on each call).

    Returns
    -------
    `uint8 (H,W,3)`. An empty mask returns a copy of the image. A mask covering every
    pixel is an error: no method has anything to fill from.

    Examples
    --------
    A white blot on grey asphalt, filled with the mean colour of the visible road:

    >>> image = np.full((8, 8, 3), 90, np.uint8)
    >>> hole = np.zeros((8, 8), bool); hole[3:5, 3:5] = True
    >>> image[hole] = 255
    >>> filled = inpaint(image, hole, "mean")
    >>> filled[4, 4].tolist(), bool((filled[~hole] == image[~hole]).all())
    ([90, 90, 90], True)
    """
    image, mask = check_inputs(image, mask)
    if method not in INPAINTERS:
        raise SkyrouteError(f"unknown inpainting method {method!r}; known: {', '.join(INPAINTERS)}")
    if not mask.any():
        return image.copy()
    if mask.all():
        raise SkyrouteError("mask covers the whole image: there is no visible pixel to fill from")
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != mask.shape:
            raise SkyrouteError(f"labels shape {labels.shape} differs from mask {mask.shape}")
    fill, _ = _METHODS[method]
    return fill(image, mask, seed=seed, labels=labels, inpainter=inpainter)


def load_inpainter(name: str | os.PathLike = "default"):
    """The pconv network, from shipped weights by name or a `.safetensors` file."""
    from skyroute.occlusion.inpainter import load_inpainter as _load  # lazy: torch

    return _load(name)
