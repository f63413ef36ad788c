"""The checks `perceive` and `plan_route` make at the API's entry, so that misuse is one
`SkyrouteError` before any network runs, and the mode a caller's options name."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from skyroute import limits
from skyroute.camera import Camera
from skyroute.errors import SkyrouteError
from skyroute.pipeline.models import Models
from skyroute.pipeline.modes import registry
from skyroute.planning.measures import check_risk

__all__ = ["DEFAULT_INPAINTER", "DEFAULT_PERCEPTION", "MASKERS", "check_options",
           "check_perceive_args", "resolve_perception"]

MASKERS = ("auto", "auto-trees", "auto-vehicles", "auto-trees-vehicles")
#: Default perception, chosen on validation data (docs/pipeline.md, "Choosing the
#: defaults"): amodal routed best of the three modes under every risk measure on the
#: synthetic scenes 100020-100039, but has seen no real photo, on which (Dubai validation
#: tiles) the segmenter's labels are far better: auto takes each where it is good.
DEFAULT_PERCEPTION = "auto"
#: The fill of `perception="inpaint"` when no inpainter is named.
DEFAULT_INPAINTER = "pconv"


def resolve_perception(perception: str | None, inpainter: str | None) -> tuple[str, str]:
    """`(mode, inpainter)` from what a caller gave.

    No mode: an inpainter of "none" means raw (as before modes existed), any other named
    inpainter means inpaint, and nothing at all means `DEFAULT_PERCEPTION`. The inpainter
    is "none" for every mode but inpaint, whose fill defaults to `DEFAULT_INPAINTER`.

    Examples
    --------
    >>> resolve_perception(None, None)
    ('auto', 'none')
    >>> resolve_perception(None, "none"), resolve_perception("inpaint", None)
    (('raw', 'none'), ('inpaint', 'pconv'))
    """
    from skyroute.occlusion import INPAINTERS  # lazy: cv2

    for what, value in (("perception", perception), ("inpainter", inpainter)):
        if value is not None and not isinstance(value, str):
            raise SkyrouteError(f"{what} must be a name (str) or None, got {value!r}")
    if inpainter is not None and inpainter != "none" and inpainter not in INPAINTERS:
        raise SkyrouteError(
            f"unknown inpainter {inpainter!r}; known: none, {', '.join(INPAINTERS)}")
    if perception is None:
        if inpainter is None:
            perception = DEFAULT_PERCEPTION
        else:
            perception = "raw" if inpainter == "none" else "inpaint"
    registry.get_mode(perception)  # a registered mode, else one clear error
    if perception == "inpaint":
        if inpainter == "none":
            raise SkyrouteError("perception 'inpaint' needs an inpainter other than 'none'")
        return perception, inpainter or DEFAULT_INPAINTER
    if inpainter not in (None, "none"):
        raise SkyrouteError(f"an inpainter ({inpainter!r}) is only used with perception "
                            f"'inpaint', not {perception!r}")
    return perception, "none"


def check_options(masker: Any, samples: int, risk: str | None = None) -> None:
    """The masker (a name of `MASKERS` or a bool `(H,W)` array), the risk measure (when
    given) and the number of MC samples (a positive integer).

    Examples
    --------
    >>> check_options("auto-trees", 4)
    >>> check_options("trees", 4)
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: unknown masker 'trees'; known: auto, auto-trees, \
auto-vehicles, auto-trees-vehicles
    """

    if isinstance(masker, str) and masker not in MASKERS:
        raise SkyrouteError(f"unknown masker {masker!r}; known: {', '.join(MASKERS)}")
    if not isinstance(masker, str | np.ndarray):
        raise SkyrouteError(f"masker must be one of {', '.join(MASKERS)} or a bool (H,W) "
                            f"array, got {type(masker).__name__}")
    if risk is not None:
        check_risk(risk)
    if isinstance(samples, bool) or not isinstance(samples, int | np.integer) or samples < 1:
        raise SkyrouteError(f"samples must be a positive integer, got {samples!r}")


def check_perceive_args(*, samples: Any, seed: Any, camera: Any, kernel: Any, models: Any,
                        progress: Any, resolution: Any, offset: Any, nadir: Any) -> None:
    """The checks the CLI makes of its options (`skyroute.limits`, the same bounds and
    messages), made at the API's entry so that misuse is a `SkyrouteError` before any
    network runs, never a TypeError from deep inside.

    Examples
    --------
    >>> check_perceive_args(samples=2, seed=0, camera=None, kernel=None, models=None,
    ...                     progress=None, resolution=None, offset=(0, 0), nadir="centre")
    >>> check_perceive_args(samples=2, seed=0, camera=None, kernel=None, models="x",
    ...                     progress=None, resolution=None, offset=(0, 0), nadir="centre")
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: models must be a skyroute.pipeline.Models (or None), got str
    """

    limits.check_range(samples, "samples", 1, limits.MAX_SAMPLES, integer=True)
    limits.check_seed(seed)
    if resolution is not None:
        limits.check_range(resolution, "resolution", limits.MIN_RESOLUTION_M,
                           limits.MAX_RESOLUTION_M)
    if kernel is not None:
        limits.check_range(kernel, "kernel", 1, limits.MAX_KERNEL, integer=True)
    if camera is not None and not isinstance(camera, Camera):
        raise SkyrouteError(f"camera must be a skyroute.camera.Camera, got "
                            f"{type(camera).__name__}")
    if models is not None and not isinstance(models, Models):
        raise SkyrouteError(f"models must be a skyroute.pipeline.Models (or None), got "
                            f"{type(models).__name__}")
    if progress is not None and not callable(progress):
        raise SkyrouteError(f"progress must be a function of one message (or None), got "
                            f"{type(progress).__name__}")
    if not (isinstance(offset, Sequence) and len(offset) == 2):
        raise SkyrouteError(f"offset must be a (row, col) pair, got {offset!r}")
    for v in offset:
        limits.check_range(v, "offset", 0, None, integer=True)
    ok_nadir = nadir is None or nadir == "centre" or (
        isinstance(nadir, Sequence) and not isinstance(nadir, str) and len(nadir) == 2
        and all(limits.range_problem(v, None, None, integer=False, above=False) is None
                for v in nadir))
    if not ok_nadir:
        raise SkyrouteError(f"nadir must be 'centre', a (row, col) pair or None, got {nadir!r}")
