"""The network half of the pipeline: `perceive` runs one perception mode on a photo and
returns a `PerceptionResult`, everything the planner needs for any start, goal and λ."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.io.images import check_image_array
from skyroute.perception.memory import check_predict_memory
from skyroute.pipeline.checks import check_options, check_perceive_args, resolve_perception
from skyroute.pipeline.domain import domain_check, photo_score
from skyroute.pipeline.models import Models, ensure_models, load_missing
from skyroute.pipeline.modes import Stage, get_mode, perception_needs
from skyroute.pipeline.modes.auto import chosen_by_text
from skyroute.protocols import Segmenter

__all__ = ["PerceptionPredictor", "PerceptionResult", "Progress", "perceive",
           "perceive_checked", "resegment"]

#: A function of one progress message.
Progress = Callable[[str], None]


@dataclass(frozen=True)
class PerceptionResult:
    """What the networks saw: everything the planner needs, for any start, goal and λ.

    `prediction` is the `Prediction` of the ground that routes are planned on. `perception`
    names the mode that ran ("auto" runs amodal or raw: `chosen_by` says which and why).
    With "inpaint", `mask` is the inpainted region and `prediction` the segmentation of
    `inpainted`. With "amodal", `mask` is the hidden-ground estimate (where the ground label
    differs from the label of what is seen, `visible`) and `inpainted` is the input. With
    "raw", `mask` is all False and `inpainted` is the input.
    `ood` (a `perception.ood.DomainCheck`) says whether the photo looks like the training
    data: `ood.in_domain`, `ood.score`, and `ood.reasons` when it does not.
    """

    image: np.ndarray
    mask: np.ndarray
    inpainted: np.ndarray
    prediction: Any
    masker: str
    inpainter: str
    samples: int
    seed: int
    timings: dict[str, float]
    models: dict[str, dict] = field(default_factory=dict)
    perception: str | None = None
    visible: Any = None
    ood: Any = None
    #: with a mode that decides ("auto"): which mode ran and why, in words; else None
    chosen_by: str | None = None
    #: the mode asked for (None: the one that ran, `perception`)
    asked: str | None = None
    #: what the user should know of this perception (every route on it repeats them)
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.perception is None:  # built by hand: the mode its inpainter implies
            object.__setattr__(self, "perception",
                               "raw" if self.inpainter == "none" else "inpaint")


def perceive(
    image: np.ndarray,
    *,
    perception: str | None = None,
    masker: str | np.ndarray = "auto",
    inpainter: str | None = None,
    samples: int = 20,
    seed: int = 0,
    camera: Any = None,
    kernel: int | None = None,
    keep_samples: bool = False,
    models: Models | None = None,
    progress: Progress | None = None,
    resolution: float | None = None,
    offset: tuple[int, int] = (0, 0),
    nadir: tuple[float, float] | str | None = "centre",
) -> PerceptionResult:
    """Run the networks of one perception mode: the network half of the pipeline.

    Parameters
    ----------
    image : `uint8 (H,W,3)` RGB.
    perception : "auto" (amodal on a photo like the synthetic city, raw on one the
        out-of-domain check flags: `auto_choice`), "amodal" (the ground under everything,
        from one network), "inpaint" (the paper: mask, fill, segment) or "raw" (segment the
        photo as it is); `None` takes `DEFAULT_PERCEPTION` ("auto"), or the mode an
        `inpainter` implies (`resolve_perception`).
    masker : for "inpaint": "auto" (the paper's mask: buildings near lane markings),
        "auto-trees" (tree canopy counts as an occluder too), "auto-vehicles" (vehicles
        too), "auto-trees-vehicles", or a bool `(H,W)` array (a hand-drawn mask).
    inpainter : for "inpaint": a name from `skyroute.occlusion.INPAINTERS` (default
        "pconv"); "none" means "raw".
    samples : MC-dropout samples of the final segmentation (the paper: 20).
    seed : fixes dropout in every network, so the same call gives the same result.
    camera, kernel : geometry for the auto mask's dilation kernel (see `auto_mask`).
    keep_samples : keep the per-sample probabilities (`Prediction.sample_probs`).
    models : loaded networks to reuse; what is missing is loaded here.
    resolution : the photo's ground sampling distance (m/px) when known (`--resolution`, a
        GeoTIFF's pixel size, a camera file). A network trained at other resolutions
        segments the photo resampled into its range (`Segmenter.gsd_range`), and its maps
        come back at the photo's pixels. None segments the photo as it is.
    offset : `(row, col)` of the image's top-left pixel when it is a tile of a larger image
        (`skyroute.tiled`): dropout masks are keyed to absolute cells, so a tile gets the
        masks the whole image gets there (`Segmenter.predict`).
    nadir : where the photo's nadir is for a network with a lean field (which way things
        lean): "centre" (a nadir photo), `(row, col)` in its pixels, or None for an
        orthographic image such as an orthomosaic (`Segmenter.predict`).

    Returns
    -------
    PerceptionResult
        The prediction of the ground and what led to it.

    Examples
    --------
    >>> from skyroute.world import make_scene
    >>> seen = perceive(make_scene(200003, 64).image, perception="raw", samples=2)
    >>> seen.perception, seen.prediction.labels.shape, bool(seen.mask.any())
    ('raw', (64, 64), False)
    """

    image = check_image_array(image)
    mode, inpainter = resolve_perception(perception, inpainter)
    check_options(masker, samples)
    check_perceive_args(samples=samples, seed=seed, camera=camera, kernel=kernel,
                        models=models, progress=progress, resolution=resolution,
                        offset=offset, nadir=nadir)
    return perceive_checked(image, mode=mode, masker=masker, inpainter=inpainter,
                            samples=samples, seed=seed, camera=camera, kernel=kernel,
                            keep_samples=keep_samples, models=models, progress=progress,
                            resolution=resolution, offset=offset, nadir=nadir)


def perceive_checked(image: np.ndarray, *, mode: str, masker: Any, inpainter: str,
                     samples: int, seed: int, camera: Any, kernel: Any, keep_samples: bool,
                     models: Models | None, progress: Progress | None,
                     resolution: float | None = None, offset: tuple[int, int] = (0, 0),
                     nadir: tuple[float, float] | str | None = "centre"
                     ) -> PerceptionResult:
    """`perceive` with its arguments already checked (`perceive` and `plan_route` check
    them once, at the public boundary): load what the mode needs, run it, check the domain.
    """
    say = progress or (lambda _msg: None)
    timings: dict[str, float] = {}
    chosen = get_mode(mode)
    models = ensure_models(models, chosen.needs - chosen.on_demand, inpainter, masker, say,
                           timings)

    check_predict_memory(image.shape[:2], samples, keep_samples)  # before any network runs
    if resolution is not None and not (np.isfinite(resolution) and resolution > 0):
        raise SkyrouteError(f"resolution must be > 0 metres per pixel, got {resolution!r}")
    stage = Stage(image=image, models=models, samples=int(samples), seed=int(seed),
                  keep_samples=keep_samples, masker=masker, inpainter=inpainter,
                  camera=camera, kernel=kernel, say=say, timings=timings,
                  resolution=None if resolution is None else float(resolution),
                  offset=(int(offset[0]), int(offset[1])), nadir=nadir)
    seen = chosen.run(stage)
    used = seen.ran or mode
    score = photo_score(stage, seen.photo_ood)
    return PerceptionResult(
        image=image, mask=seen.mask, inpainted=seen.inpainted, prediction=seen.prediction,
        masker=seen.masker, inpainter=inpainter, samples=int(samples), seed=int(seed),
        timings=timings, models=models.cards(), perception=used, visible=seen.visible,
        ood=domain_check(score, used, seen.prediction.labels, seen.mask, seen.masker),
        chosen_by=None if seen.ran is None else chosen_by_text(mode, used, seen.why),
        asked=mode, notes=seen.notes)


def resegment(perception: PerceptionResult, segmenter: Segmenter, samples: int
              ) -> PerceptionResult:
    """The same perception with its last stage (the segmentation of `inpainted`) run again
    at another number of MC samples, with the same seed: the mask and the fill are kept.
    For "raw" and "inpaint" perceptions (the amodal network segments the photo itself).

    Examples
    --------
    >>> from skyroute.perception import Segmenter
    >>> from skyroute.perception.network import NetConfig, SegNet
    >>> net = Segmenter(SegNet(NetConfig(widths=(8, 8, 8, 8, 8), branch_width=8)))
    >>> seen = perceive(np.zeros((32, 48, 3), np.uint8), perception="raw", samples=2,
    ...                 models=Models(segmenter=net))
    >>> resegment(seen, net, 4).samples, seen.samples
    (4, 2)
    """
    check_options("auto", samples)
    if perception.perception == "amodal":
        raise SkyrouteError("resegment needs a raw or inpaint perception, not amodal")
    if samples == perception.samples:
        return perception
    pred = segmenter.predict(perception.inpainted, samples=samples, seed=perception.seed)
    return replace(perception, prediction=pred, samples=samples)


class PerceptionPredictor:
    """A perception mode behind a segmenter's `predict`: the probabilities and labels that
    `plan --perception MODE` routes on, for measures written for one segmenter (real
    photos in coarse classes, `experiments.segmentation.evaluate_real`). With "amodal" that is
    the amodal network's ground, with the segmenter's word on the classes it never learnt.

    Examples
    --------
    >>> from skyroute.perception import Segmenter
    >>> from skyroute.perception.network import NetConfig, SegNet
    >>> net = Segmenter(SegNet(NetConfig(widths=(8, 8, 8, 8, 8), branch_width=8)))
    >>> p = PerceptionPredictor("raw", Models(segmenter=net))
    >>> p.predict(np.zeros((32, 48, 3), np.uint8), samples=2, seed=0).labels.shape
    (32, 48)
    """

    def __init__(self, perception: str, models: Models | None = None, *,
                 inpainter: str | None = None) -> None:
        self.perception, self.inpainter = resolve_perception(perception, inpainter)
        needs = perception_needs(self.perception)
        self.models = load_missing(models or Models(), amodal="amodal" in needs,
                                   inpainter=self.inpainter)

    @property
    def runtime(self) -> Any:
        """The pipeline segmenter's network runtime (what `Segmenter.runtime` reports)."""
        return getattr(self.models.segmenter, "runtime", None)

    def predict(self, image: np.ndarray, samples: int = 20, seed: int = 0,
                nadir: tuple[float, float] | str | None = "centre") -> Any:
        """The mode's `Prediction` of `image` (as `perceive(...).prediction`)."""
        inpainter = None if self.inpainter == "none" else self.inpainter
        return perceive(image, perception=self.perception, inpainter=inpainter,
                        samples=samples, seed=seed, models=self.models, nadir=nadir).prediction
