"""What a perception mode is given (`Stage`), what it gives back (`ModeResult`), and the
segmenter passes that several modes share."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from skyroute.pipeline.models import Models, load_missing

__all__ = ["MASK_SAMPLES", "ModeResult", "Stage", "mask_pass", "predict_options", "segment",
           "visible_pass"]

#: MC samples of the first segmentation, whose labels only feed the auto mask, and of the
#: visible-label segmentation beside an amodal network without a visible head of its own
#: (the hidden-ground estimate).
MASK_SAMPLES = 2


@dataclass
class Stage:
    """What a perception mode is given (checked), and the timings it fills in."""

    image: np.ndarray
    models: Models
    samples: int
    seed: int
    keep_samples: bool
    masker: str | np.ndarray
    inpainter: str
    camera: Any
    kernel: int | None
    say: Callable[[str], None]
    timings: dict[str, float]
    #: the photo's metres per pixel when known: each network resamples it into its range
    resolution: float | None = None
    #: the photo's top-left pixel in a larger image (a tile): dropout is keyed to it
    offset: tuple[int, int] = (0, 0)
    #: where the photo's nadir is, for a network with a lean field ("centre", a pixel,
    #: None: orthographic)
    nadir: tuple[float, float] | str | None = "centre"

    def options(self, model: Any) -> dict:
        """`predict`'s optional arguments for `model` (the nadir only if it reads one)."""
        return predict_options(self.resolution, self.offset, self.nadir, model)

    def timed(self, name: str, fn: Callable[[], Any]) -> Any:
        """`fn()`, its time added to `timings[name]`."""
        t = time.perf_counter()
        out = fn()
        self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t
        return out

    def load(self, model: str) -> None:
        """Load an on-demand model (`register_perception`) if it is not loaded yet; its
        time counts in `load_models`."""
        if getattr(self.models, model) is None:
            self.say(f"loading the {model} network")
            self.timed("load_models", lambda: load_missing(
                self.models, threads=self.models.threads, **{model: True}))


@dataclass(frozen=True)
class ModeResult:
    """What a perception mode saw: the prediction routes are planned on and what led to it.

    `mask` is the inpainted region (inpaint), the hidden-ground estimate (amodal: where the
    ground label differs from that of what is seen, `visible`) or all False (raw);
    `inpainted` is the image that was segmented last.
    """

    prediction: Any
    mask: np.ndarray
    inpainted: np.ndarray
    #: what the camera sees beside the amodal ground (amodal; else None)
    visible: Any = None
    #: the mask's maker: an automated masker's name, "manual", or "none"
    masker: str = "none"
    #: the segmenter's out-of-domain score of the photo as it is, when the mode scored it
    #: (else `perceive` scores it apart)
    photo_ood: Any = None
    #: a deciding mode ("auto"): the mode it ran, and why (else None: the mode asked for)
    ran: str | None = None
    why: str | None = None
    #: for the user, beside each route's own notes
    notes: tuple[str, ...] = ()


def predict_options(resolution: float | None, offset: tuple[int, int] = (0, 0),
                    nadir: Any = "centre", model: Any = None) -> dict:
    """`predict`'s resolution, offset and nadir arguments, left out at their defaults, and
    the nadir left out for a model that does not read one (`Segmenter.reads_nadir`), so a
    segmenter-like object without these arguments still works on any photo.

    Examples
    --------
    >>> predict_options(None), predict_options(0.3, (0, 64), None)
    ({}, {'resolution': 0.3, 'offset': (0, 64)})
    """
    out = {} if resolution is None else {"resolution": resolution}
    if tuple(offset) != (0, 0):
        out["offset"] = tuple(offset)
    if getattr(model, "reads_nadir", False) and not (isinstance(nadir, str)
                                                     and nadir == "centre"):
        out["nadir"] = nadir
    return out


def mask_pass(segmenter: Any, image: np.ndarray, *, samples: int, seed: int,
              resolution: float | None = None, offset: tuple[int, int] = (0, 0),
              nadir: tuple[float, float] | str | None = "centre") -> Any:
    """The pipeline's first pass: the segmenter on the photo with at most `MASK_SAMPLES`
    MC samples. The automated masks are built from it (inpaint), and it gives the visible
    labels beside the amodal ones (amodal).

    Examples
    --------
    >>> from skyroute.perception import Segmenter
    >>> from skyroute.perception.network import NetConfig, SegNet
    >>> net = Segmenter(SegNet(NetConfig(widths=(8, 8, 8, 8, 8), branch_width=8)))
    >>> mask_pass(net, np.zeros((32, 48, 3), np.uint8), samples=20, seed=0).labels.shape
    (32, 48)
    """
    return segmenter.predict(image, samples=min(samples, MASK_SAMPLES), seed=seed,
                             **predict_options(resolution, offset, nadir, segmenter))


def visible_pass(st: Stage) -> Any:
    """The segmenter's few-sample labels of the photo as it is (with its out-of-domain
    score, `.ood`), timed as "segment_visible"."""
    return st.timed("segment_visible", lambda: mask_pass(
        st.models.segmenter, st.image, samples=st.samples, seed=st.seed,
        resolution=st.resolution, offset=st.offset, nadir=st.nadir))


def segment(st: Stage, image: np.ndarray) -> Any:
    """The segmenter's `samples`-sample prediction of `image`, timed as "segment"."""
    st.say(f"segmenting ({st.samples} MC samples)")
    return st.timed("segment", lambda: st.models.segmenter.predict(
        image, samples=st.samples, seed=st.seed, keep_samples=st.keep_samples,
        **st.options(st.models.segmenter)))
