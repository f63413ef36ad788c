"""From one drone photo to a risk-aware route: the only place that knows the order.

Three perception modes give the same `Prediction` of the ground (DESIGN.md):

    amodal:  segment the ground under everything (one network, MC samples)
    inpaint: segment ─► auto mask ─► inpaint ─► segment (MC, n samples)   (the paper)
    raw:     segment the photo as it is (MC, n samples)                   (its baseline)

and the default, auto, runs amodal on a photo like the synthetic city and raw on one the
out-of-domain check flags (`auto_choice`).

then the cost map (Eq. 1 `C(label) + λ·U`, the expected class cost `Σ p_k C_k + λ·U`, or
CVaR over the samples) and the exact optimal grid search. `perceive` runs the networks
once; `route_on` plans on its result for any start, goal and λ; `plan_route` is both in one
call and `plan_routes` plans many pairs and λ values on one perception (one multi-goal
search per source and λ). A new perception mode is one function and one
`register_perception` call. Heavy modules are imported inside the functions so that
importing this module (and `skyroute --help`) stays fast.
"""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from skyroute.classes import NAMES, navigable
from skyroute.errors import SkyrouteError
from skyroute.planning.costmap import check_lambda
from skyroute.protocols import Inpainter, Segmenter

#: Default risk weight λ. U (variance of probabilities averaged over the classes) is small,
#: so λ must be in the hundreds to thousands to weigh against the class costs 1 and 10.
#: Chosen with the default perception and risk measure on validation scenes 100020-100039
#: (`skyroute evaluate perception`; docs/pipeline.md, "Choosing the defaults"): lowest
#: mean regret of the λ sweep for both λ-weighted measures.
DEFAULT_LAMBDA = 1000.0
#: MC samples of the first segmentation, whose labels only feed the auto mask, and of the
#: visible-label segmentation beside an amodal network without a visible head of its own
#: (the hidden-ground estimate).
MASK_SAMPLES = 2
MASKERS = ("auto", "auto-trees", "auto-vehicles", "auto-trees-vehicles")
#: Default perception and risk measure, chosen on validation data (docs/pipeline.md,
#: "Choosing the defaults"): amodal routed best of the three modes under every risk measure
#: on the synthetic scenes 100020-100039, but has seen no real photo, on which (Dubai
#: validation tiles) the segmenter's labels are far better: auto takes each where it is
#: good. The expected class cost keeps λ as the user's knob and was within 0.006 of the
#: lowest regret there (CVaR at α = 0.5, which ignores λ).
DEFAULT_PERCEPTION = "auto"
DEFAULT_RISK = "expected"
#: The fill of `perception="inpaint"` when no inpainter is named.
DEFAULT_INPAINTER = "pconv"
Progress = Callable[[str], None]


@dataclass
class Models:
    """The loaded networks, so that repeated calls do not reload weights. Load lazily with
    `load_models`; pass the same object to many `perceive`/`plan_route` calls."""

    segmenter: Segmenter | None = None
    inpainter: Inpainter | None = None
    amodal: Segmenter | None = None
    #: the networks' ONNX Runtime threads, for a network loaded later (on demand)
    threads: int | None = None

    def cards(self) -> dict[str, dict]:
        """Short model cards (name, version, checksum, …) for summary files."""
        out = {}
        for key, model in (("segmenter", self.segmenter), ("inpainter", self.inpainter),
                           ("amodal", self.amodal)):
            card = getattr(model, "card", None) if model is not None else None
            if isinstance(card, dict):
                out[key] = {k: v for k, v in card.items()
                            if isinstance(v, str | int | float | bool) or v is None}
        return out


def pconv_weights(masker: Any) -> str:
    """Which shipped pconv weights fill a mask: "auto" for an automated mask, "default" for a
    hand-drawn one.

    A hand-drawn mask marks hidden ground, and `inpainter-default` is trained on exactly that.
    An automated mask also covers roofs over their own footprints, where painting ground
    would open false shortcuts, and `inpainter-auto` is trained on both kinds of hole
    (docs/occlusion.md).
    """
    return "auto" if isinstance(masker, str) else "default"


def load_models(inpainter: str = "pconv", *, segmenter_name: str = "default",
                inpainter_name: str = "auto", amodal: bool = False,
                amodal_name: str = "amodal", threads: int | None = None) -> Models:
    """Load the segmenter, the pconv network when `inpainter` is "pconv" (by default the
    one for automated masks, `pconv_weights`), and the amodal network when `amodal`.
    `threads`: the networks' ONNX Runtime threads (None: every CPU this process may
    use)."""
    return _load_missing(Models(threads=threads), segmenter_name=segmenter_name,
                         inpainter=inpainter,
                         inpainter_name=inpainter_name, amodal=amodal,
                         amodal_name=amodal_name, threads=threads)


def _load_missing(models: Models, *, segmenter_name: str = "default",
                  inpainter: str = "none", inpainter_name: str = "auto",
                  amodal: bool = False, amodal_name: str = "amodal",
                  threads: int | None = None) -> Models:
    """Fill in the networks asked for that `models` lacks (networks already there stay)."""
    from skyroute.perception import load_segmenter

    if models.segmenter is None:
        models.segmenter = load_segmenter(segmenter_name, threads=threads)
    if inpainter == "pconv" and models.inpainter is None:
        from skyroute.occlusion import load_inpainter

        models.inpainter = load_inpainter(inpainter_name, threads=threads)
    if amodal and models.amodal is None:
        models.amodal = load_segmenter(amodal_name, threads=threads)
    return models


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

    def __post_init__(self) -> None:
        if self.perception is None:  # built by hand: the mode its inpainter implies
            object.__setattr__(self, "perception",
                               "raw" if self.inpainter == "none" else "inpaint")
    ood: Any = None
    #: with a mode that decides ("auto"): which mode ran and why, in words; else None
    chosen_by: str | None = None
    #: the mode asked for (None: the one that ran, `perception`)
    asked: str | None = None
    #: what the user should know of this perception (every route on it repeats them)
    notes: tuple[str, ...] = ()


#: The old name of `PerceptionResult` (it read like the `skyroute.perception` package), kept
#: for code written against it.
Perception = PerceptionResult


@dataclass(frozen=True)
class RouteResult:
    """One planned route and everything that led to it.

    `start`/`goal` are the cells used (after `snap`); `requested_start`/`requested_goal`
    are what was asked for; `notes` says what was changed and why. `timings` holds the
    perception's stages plus `cost` and `plan` (seconds).
    """

    path: Any
    start: tuple[int, int]
    goal: tuple[int, int]
    requested_start: tuple[int, int]
    requested_goal: tuple[int, int]
    lam: float
    risk: str
    cost: np.ndarray
    class_costs: np.ndarray
    perception: PerceptionResult
    timings: dict[str, float]
    notes: tuple[str, ...] = ()

    @property
    def mask(self) -> np.ndarray:
        return self.perception.mask

    @property
    def inpainted(self) -> np.ndarray:
        return self.perception.inpainted

    @property
    def prediction(self) -> Any:
        return self.perception.prediction

    @property
    def ood(self) -> Any:
        """The perception's out-of-domain check (`PerceptionResult.ood`)."""
        return self.perception.ood


# --------------------------------------------------------------------------- checks


def check_cell(cell: Sequence[int], shape: tuple[int, int], what: str) -> tuple[int, int]:
    """`(row, col)` as ints inside an image of `shape`, else a `SkyrouteError` saying where."""
    try:
        r, c = (int(v) for v in cell)
        if any(isinstance(v, bool) or float(v) != int(v) for v in cell):
            raise ValueError
    except (TypeError, ValueError, OverflowError):  # OverflowError: int(inf)
        raise SkyrouteError(f"{what} must be a (row, col) pair of integers, got {cell!r}") from None
    h, w = shape
    if not (0 <= r < h and 0 <= c < w):
        raise SkyrouteError(
            f"{what} ({r}, {c}) is outside the image: rows 0..{h - 1}, columns 0..{w - 1}"
        )
    return r, c


def cell_text(cell: Sequence[int]) -> str:
    """A cell in both conventions, for messages: `(row, col) [x,y X,Y]`."""
    r, c = (int(v) for v in cell)
    return f"({r}, {c}) [x,y {c},{r}]"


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
    from skyroute.occlusion import INPAINTERS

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
    if perception not in PERCEPTIONS:
        raise SkyrouteError(
            f"unknown perception {perception!r}; known: {', '.join(PERCEPTIONS)}")
    if perception == "inpaint":
        if inpainter == "none":
            raise SkyrouteError("perception 'inpaint' needs an inpainter other than 'none'")
        return perception, inpainter or DEFAULT_INPAINTER
    if inpainter not in (None, "none"):
        raise SkyrouteError(f"an inpainter ({inpainter!r}) is only used with perception "
                            f"'inpaint', not {perception!r}")
    return perception, "none"


def _check_options(masker, risk: str, samples: int) -> None:
    if isinstance(masker, str) and masker not in MASKERS:
        raise SkyrouteError(f"unknown masker {masker!r}; known: {', '.join(MASKERS)}")
    if not isinstance(masker, str | np.ndarray):
        raise SkyrouteError(f"masker must be one of {', '.join(MASKERS)} or a bool (H,W) "
                            f"array, got {type(masker).__name__}")
    check_risk(risk)
    if isinstance(samples, bool) or not isinstance(samples, int | np.integer) or samples < 1:
        raise SkyrouteError(f"samples must be a positive integer, got {samples!r}")


def _check_perceive_args(*, samples, seed, camera, kernel, models, progress, resolution,
                         offset, nadir) -> None:
    """The checks the CLI makes of its options (`skyroute.limits`, the same bounds and
    messages), made at the API's entry so that misuse is a `SkyrouteError` before any
    network runs, never a TypeError from deep inside."""
    from skyroute import limits
    from skyroute.camera import Camera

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


# --------------------------------------------------------------------------- stages


@dataclass
class _Stage:
    """What a perception mode is given, and the timings it fills in."""

    image: np.ndarray
    models: Models
    samples: int
    seed: int
    keep_samples: bool
    masker: str | np.ndarray
    inpainter: str
    camera: Any
    kernel: int | None
    say: Progress
    timings: dict[str, float]
    #: the photo's metres per pixel when known: each network resamples it into its range
    resolution: float | None = None
    #: the photo's top-left pixel in a larger image (a tile): dropout is keyed to it
    offset: tuple[int, int] = (0, 0)
    #: where the photo's nadir is, for a network with a lean field ("centre", a pixel,
    #: None: orthographic)
    nadir: tuple[float, float] | str | None = "centre"
    #: the segmenter's out-of-domain score of the photo itself, set by a mode that
    #: segments the photo as it is (else `perceive` scores it apart)
    photo_ood: Any = None
    #: the mode a deciding mode ("auto") ran, and why (else None: the mode asked for)
    chosen: str | None = None
    chosen_because: str | None = None
    #: for the user, beside each route's own notes
    notes: list[str] = field(default_factory=list)

    def options(self, model: Any) -> dict:
        """`predict`'s optional arguments for `model` (the nadir only if it reads one)."""
        return _scale(self.resolution, self.offset, self.nadir, model)

    def timed(self, name: str, fn: Callable[[], Any]) -> Any:
        t = time.perf_counter()
        out = fn()
        self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t
        return out

    def load(self, model: str) -> None:
        """Load an on-demand model (`register_perception`) if it is not loaded yet; its
        time counts in `load_models`."""
        if getattr(self.models, model) is None:
            self.say(f"loading the {model} network")
            self.timed("load_models", lambda: _load_missing(
                self.models, threads=self.models.threads, **{model: True}))


#: mode -> (function(stage) -> (mask, inpainted, prediction, visible, masker name),
#:          models it needs: a subset of {"segmenter", "inpainter", "amodal"},
#:          the models of those it loads only if it decides to run them)
_PERCEPTIONS: dict[str, tuple[Callable[[_Stage], tuple], frozenset[str], frozenset[str]]] = {}
PERCEPTIONS: tuple[str, ...] = ()


def register_perception(name: str, needs: Sequence[str], on_demand: Sequence[str] = ()):
    """Add a perception mode: a function of the stage returning
    `(mask, inpainted, prediction, visible, masker_name)`, and the models it needs;
    `on_demand`: those of them it loads itself (`_Stage.load`) only once it decides to run
    them ("auto" runs the amodal network on some photos only)."""
    def add(fn):
        global PERCEPTIONS
        _PERCEPTIONS[name] = (fn, frozenset(needs), frozenset(on_demand))
        PERCEPTIONS = tuple(_PERCEPTIONS)
        return fn
    return add


def _scale(resolution: float | None, offset: tuple[int, int] = (0, 0),
           nadir: Any = "centre", model: Any = None) -> dict:
    """`predict`'s resolution, offset and nadir arguments, left out at their defaults, and
    the nadir left out for a model that does not read one (`Segmenter.reads_nadir`), so a
    segmenter-like object without these arguments still works on any photo."""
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
    labels beside the amodal ones (amodal)."""
    return segmenter.predict(image, samples=min(samples, MASK_SAMPLES), seed=seed,
                             **_scale(resolution, offset, nadir, segmenter))


def _visible_pass(st: _Stage) -> Any:
    """The segmenter's few-sample labels of the photo as it is, and its out-of-domain score."""
    visible = st.timed("segment_visible", lambda: mask_pass(
        st.models.segmenter, st.image, samples=st.samples, seed=st.seed,
        resolution=st.resolution, offset=st.offset, nadir=st.nadir))
    st.photo_ood = visible.ood
    return visible


@register_perception("amodal", ("amodal", "segmenter"))
def _perceive_amodal(st: _Stage) -> tuple:
    """The ground under everything from one network, and what the camera sees from its
    second head (a few segmenter samples for a network without one): where the two differ
    is the hidden-ground estimate. The segmenter's few samples, tile by tile, also score
    the photo (out of domain?) and give the classes the amodal network never learnt."""
    return _amodal_beside(st, _visible_pass(st))


@register_perception("auto", ("amodal", "segmenter"), on_demand=("amodal",))
def _perceive_auto(st: _Stage) -> tuple:
    """The amodal network on a photo like the synthetic city it learnt from; on one far
    from it (`auto_choice`: the segmenter's out-of-domain score over `AUTO_RAW_FACTOR`
    times its threshold) the segmenter on the photo as it is (raw): the segmenter has also
    learnt real photos, the amodal network none.

    The segmenter's trunk runs once (`Segmenter.trunk_pass`): its score decides, then
    `samples` drawn from it give the raw mode's answer, exactly as `perception="raw"`
    would. A segmenter-like object without `trunk_pass` is run twice.
    """
    seg = st.models.segmenter
    once = visible = None
    if hasattr(seg, "trunk_pass"):
        once = st.timed("segment_visible", lambda: seg.trunk_pass(st.image,
                                                                  **st.options(seg)))
        st.photo_ood = once.ood
    else:  # a segmenter-like object with `predict` only
        visible = _visible_pass(st)
    st.chosen, st.chosen_because, notes = auto_choice(st.photo_ood)
    st.notes.extend(notes)
    if st.chosen == "amodal":
        st.load("amodal")
        visible = _segmenter_view(st, once, visible)
        del once  # the segmenter's trunk outputs, before the amodal network runs
        return _amodal_beside(st, visible)
    st.say(f"{st.chosen_because}: segmenting it as it is ({st.samples} MC samples)")
    if once is None:
        return _perceive_raw(st)
    pred = st.timed("segment", lambda: once.predict(samples=st.samples, seed=st.seed,
                                                    keep_samples=st.keep_samples))
    st.timings["segment"] += st.timings.pop("segment_visible")  # the trunk was raw's
    return np.zeros(st.image.shape[:2], bool), st.image, pred, None, "none"


#: "auto" runs raw when the out-of-domain score is over this many times its threshold.
#: Chosen on validation photos with the segmenter shipped on 2026-12-24: synthetic scenes
#: (seeds 100000-100039 at 128², 100000-100019 at 256² and 512², 100000-100007 at 1024²)
#: score at most 1.12 times it (at 128²; 1.00 at 256², 0.95 at 1024²), the HOT drone tiles
#: of Banepa 1.22 times it and more (median 2.6), the Dubai tiles 1 and 5 4.5 and more; so
#: every validation photo gets the mode meant for it (docs/pipeline.md).
AUTO_RAW_FACTOR = 1.2


def auto_choice(score: Any, what: str = "the photo") -> tuple[str, str, tuple[str, ...]]:
    """What "auto" runs for an out-of-domain score (`perception.ood.OODScore`, None when
    the segmenter has no statistics): `(mode, why, notes for the user)`. The one rule of
    the in-memory path (the photo's score) and the tiled path (a few windows' score): raw
    when the score is over `AUTO_RAW_FACTOR` times its threshold, else amodal.

    Examples
    --------
    >>> from skyroute.perception.ood import OODScore
    >>> auto_choice(OODScore(score=0.55, threshold=0.5, windows=16))[0]  # just flagged
    'amodal'
    >>> mode, why, notes = auto_choice(OODScore(score=1.5, threshold=0.5, windows=16))
    >>> mode, why.endswith("(out-of-domain score 1.500 > 1.2 x 0.500)"), len(notes)
    ('raw', True, 1)
    """
    if score is None:
        return "amodal", "no out-of-domain statistics to tell", ()
    limit = AUTO_RAW_FACTOR * score.threshold
    if score.score <= limit:
        return "amodal", f"{what} looks enough like the synthetic city", ()
    why = (f"{what} looks unlike the synthetic city the amodal network learnt from "
           f"(out-of-domain score {score.score:.3f} > {AUTO_RAW_FACTOR:g} x "
           f"{score.threshold:.3f})")
    return "raw", why, (f"perception auto ran raw: {why}; the segmenter has seen real "
                        "photos, the amodal network none (perception amodal forces it)",)


def chosen_by_text(asked: str, ran: str, why: str) -> str:
    """`PerceptionResult.chosen_by`: which mode a deciding mode ran, and why."""
    return f"{asked}: {ran}, because {why}"


def perception_needs(mode: str) -> frozenset[str]:
    """The models a registered perception mode runs: a subset of {"segmenter",
    "inpainter", "amodal"}.

    Examples
    --------
    >>> sorted(perception_needs("auto"))
    ['amodal', 'segmenter']
    """
    if mode not in _PERCEPTIONS:
        raise SkyrouteError(f"unknown perception {mode!r}; known: {', '.join(PERCEPTIONS)}")
    return _PERCEPTIONS[mode][1]


def _segmenter_view(st: _Stage, once: Any, visible: Any) -> Any:
    """The segmenter's few-sample labels of the photo, drawn from its trunk pass `once`,
    where the amodal network needs them: it has no visible head of its own, or it is from
    an older class table (`_amodal_learnt`); else None. `visible` when already drawn."""
    own = bool(getattr(getattr(st.models.amodal, "config", None), "visible_head", False))
    if visible is None and (not own or _amodal_learnt(st) is not None):
        visible = st.timed("segment_visible", lambda: once.predict(
            samples=min(st.samples, MASK_SAMPLES), seed=st.seed))
    return visible


def _amodal_beside(st: _Stage, segmenter_view: Any) -> tuple:
    """The amodal network's ground, and what the camera sees beside it: the network's own
    visible head, else the segmenter's few samples (`segmenter_view`)."""
    amodal = st.models.amodal
    st.say(f"segmenting the ground under the occluders ({st.samples} MC samples)")
    pred = st.timed("segment", lambda: amodal.predict(
        st.image, samples=st.samples, seed=st.seed, keep_samples=st.keep_samples,
        **st.options(amodal)))
    seen = segmenter_view
    own = getattr(pred, "visible", None)  # a stand-in's prediction may have no such field
    if own is not None:  # the same network's view of the photo
        seen = replace(own, ood=st.photo_ood)
        pred = replace(pred, visible=None)
    known = _amodal_learnt(st)
    if known is not None:
        # an amodal network from an older class table: water and bare ground are flat
        # ground the camera sees, so the segmenter's word on them stands
        from skyroute.perception.predict import fill_classes

        pred = fill_classes(pred, segmenter_view, known)
        if seen is not segmenter_view:
            seen = fill_classes(seen, segmenter_view, known)
    return pred.labels != seen.labels, st.image, pred, seen, "none"


def _amodal_learnt(st: _Stage) -> int | None:
    """How many classes the amodal network learnt, when fewer than the segmenter (whose
    word then stands on the others: `fill_classes`); None when it knows them all."""
    known = _trained_classes(st.models.amodal)
    return known if known < _trained_classes(st.models.segmenter) else None


def _trained_classes(model: Any) -> int:
    """Classes a model learnt (the first ones of the table): its card's classes less the
    trailing ones its training never saw (`unseen_classes`); a model without a card (a
    user's own) is taken to know them all."""
    from skyroute.classes import NUM_CLASSES

    card = getattr(model, "card", None)
    if not isinstance(card, dict) or not card.get("classes"):
        return NUM_CLASSES
    classes, unseen = list(card["classes"]), set(card.get("unseen_classes") or ())
    while classes and classes[-1] in unseen:
        classes.pop()
    return len(classes)


@register_perception("inpaint", ("segmenter", "inpainter"))
def _perceive_inpaint(st: _Stage) -> tuple:
    """The paper's method: mask what may hide road, fill it, segment the fill."""
    from skyroute.occlusion import auto_mask, check_inputs, inpaint

    seg = st.models.segmenter
    if isinstance(st.masker, str):
        st.say("segmenting for the mask")
        pre = st.timed("segment_for_mask", lambda: mask_pass(
            seg, st.image, samples=st.samples, seed=st.seed, resolution=st.resolution,
            offset=st.offset, nadir=st.nadir))
        st.photo_ood = pre.ood
        mask = st.timed("mask", lambda: auto_mask(
            pre.mean_probs, kernel=st.kernel, camera=st.camera,
            trees="trees" in st.masker, vehicles="vehicles" in st.masker))
        masker_name = st.masker
    else:
        mask = st.timed("mask", lambda: check_inputs(st.image, st.masker)[1])
        masker_name = "manual"
    inpainted = st.image
    if mask.any():
        st.say(f"inpainting {100 * mask.mean():.1f}% of the image ({st.inpainter})")
        inpainted = st.timed("inpaint", lambda: inpaint(
            st.image, mask, st.inpainter, seed=st.seed, inpainter=st.models.inpainter))
    return mask, inpainted, _segment(st, inpainted), None, masker_name


@register_perception("raw", ("segmenter",))
def _perceive_raw(st: _Stage) -> tuple:
    """The paper's baseline: segment the photo as it is."""
    pred = _segment(st, st.image)
    st.photo_ood = pred.ood
    return np.zeros(st.image.shape[:2], bool), st.image, pred, None, "none"


def _segment(st: _Stage, image: np.ndarray):
    st.say(f"segmenting ({st.samples} MC samples)")
    return st.timed("segment", lambda: st.models.segmenter.predict(
        image, samples=st.samples, seed=st.seed, keep_samples=st.keep_samples,
        **st.options(st.models.segmenter)))


def resegment(perception: PerceptionResult, segmenter: Segmenter, samples: int
              ) -> PerceptionResult:
    """The same perception with its last stage (the segmentation of `inpainted`) run again
    at another number of MC samples, with the same seed: the mask and the fill are kept.
    For "raw" and "inpaint" perceptions (the amodal network segments the photo itself)."""
    _check_options("auto", DEFAULT_RISK, samples)
    if perception.perception == "amodal":
        raise SkyrouteError("resegment needs a raw or inpaint perception, not amodal")
    if samples == perception.samples:
        return perception
    from dataclasses import replace

    pred = segmenter.predict(perception.inpainted, samples=samples, seed=perception.seed)
    return replace(perception, prediction=pred, samples=samples)


def _ensure_models(models: Models | None, mode: str, inpainter: str, masker,
                   say: Progress, timings: dict[str, float]) -> Models:
    """Load what `mode` needs and is not loaded yet (all of it when `models` is None)."""
    needs = perception_needs(mode) - _PERCEPTIONS[mode][2]  # the rest: when it runs them
    wanted = {"inpainter": inpainter if "inpainter" in needs else "none",
              "inpainter_name": pconv_weights(masker), "amodal": "amodal" in needs}
    t = time.perf_counter()
    if models is None:
        say("loading models")
        from skyroute.perception.predict import pick_runtime

        # the network runtime's own import, timed apart (torch's is seconds, onnxruntime's not)
        importlib.import_module("onnxruntime" if pick_runtime() == "onnx" else "torch")
        timings["import_runtime"] = time.perf_counter() - t
        t = time.perf_counter()
        models = load_models(**wanted)
    else:
        _load_missing(models, **wanted)
    timings["load_models"] = time.perf_counter() - t
    return models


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
    from skyroute.io.images import check_image_array

    image = check_image_array(image)
    mode, inpainter = resolve_perception(perception, inpainter)
    _check_options(masker, DEFAULT_RISK, samples)
    _check_perceive_args(samples=samples, seed=seed, camera=camera, kernel=kernel,
                         models=models, progress=progress, resolution=resolution,
                         offset=offset, nadir=nadir)
    return _perceive(image, mode=mode, masker=masker, inpainter=inpainter, samples=samples,
                     seed=seed, camera=camera, kernel=kernel, keep_samples=keep_samples,
                     models=models, progress=progress, resolution=resolution, offset=offset,
                     nadir=nadir)


def _perceive(image: np.ndarray, *, mode: str, masker, inpainter: str, samples: int,
              seed: int, camera, kernel, keep_samples: bool, models: Models | None,
              progress: Progress | None, resolution: float | None = None,
              offset: tuple[int, int] = (0, 0),
              nadir: tuple[float, float] | str | None = "centre") -> PerceptionResult:
    """`perceive` with its arguments already checked (`perceive` and `plan_route` check
    them once, at the public boundary)."""
    say = progress or (lambda _msg: None)
    timings: dict[str, float] = {}
    models = _ensure_models(models, mode, inpainter, masker, say, timings)
    from skyroute.perception.predict import check_predict_memory

    check_predict_memory(image.shape[:2], samples, keep_samples)  # before any network runs
    if resolution is not None and not (np.isfinite(resolution) and resolution > 0):
        raise SkyrouteError(f"resolution must be > 0 metres per pixel, got {resolution!r}")
    stage = _Stage(image=image, models=models, samples=int(samples), seed=int(seed),
                   keep_samples=keep_samples, masker=masker, inpainter=inpainter,
                   camera=camera, kernel=kernel, say=say, timings=timings,
                   resolution=None if resolution is None else float(resolution),
                   offset=(int(offset[0]), int(offset[1])), nadir=nadir)
    mask, inpainted, prediction, visible, masker_name = _PERCEPTIONS[mode][0](stage)
    used = stage.chosen or mode
    return PerceptionResult(
        image=image, mask=mask, inpainted=inpainted, prediction=prediction, masker=masker_name,
        inpainter=inpainter, samples=int(samples), seed=int(seed), timings=timings,
        models=models.cards(), perception=used, visible=visible,
        ood=_domain_check(stage, used, mask, prediction),
        chosen_by=None if stage.chosen is None else chosen_by_text(mode, used,
                                                                   stage.chosen_because),
        asked=mode,
        notes=tuple(stage.notes))


def _domain_check(st: _Stage, mode: str, mask: np.ndarray, prediction: Any):
    """The out-of-domain check: the segmenter's feature score of the photo as it is (from
    the mode's own pass over it, else from one trunk pass here) and the sanity checks on
    the mask and the labels planned on."""
    from skyroute.perception import ood

    score, seg = st.photo_ood, st.models.segmenter
    if score is None and getattr(seg, "ood", None) is not None:
        nadir = {"nadir": st.nadir} if getattr(seg, "reads_nadir", False) else {}
        score = st.timed("ood", lambda: seg.ood.score(seg.features(st.image, **nadir)))
    if mode == "amodal":
        return ood.check_domain(score, prediction.labels, mask, what_mask="hidden-ground "
                                "estimate", max_mask=ood.MAX_HIDDEN_FRACTION)
    if mode == "inpaint" and isinstance(st.masker, str):
        return ood.check_domain(score, prediction.labels, mask, what_mask="inpainting mask")
    return ood.check_domain(score, prediction.labels, None)  # raw, or a hand-drawn mask


class PerceptionPredictor:
    """A perception mode behind a segmenter's `predict`: the probabilities and labels that
    `plan --perception MODE` routes on, for measures written for one segmenter (real
    photos in coarse classes, `perception.evaluate.evaluate_real`). With "amodal" that is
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
        self.models = _load_missing(models or Models(), amodal="amodal" in needs,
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


# --------------------------------------------------------------------------- risk measures

#: risk name -> function(prediction, lam, class_costs, alpha) -> cost map
_RISKS: dict[str, Callable[..., np.ndarray]] = {}
RISKS: tuple[str, ...] = ()


def register_risk(name: str):
    """Add a risk measure: a function `fn(prediction, lam, class_costs, alpha)` returning
    the planner's cost map (`inf` where a cell may not be entered); λ comes checked."""
    def add(fn):
        global RISKS
        _RISKS[name] = fn
        RISKS = tuple(_RISKS)
        return fn
    return add


@register_risk("mean-var")
def _risk_mean_var(pred, lam, class_costs, alpha):
    """The paper's Eq. 1, `C(label) + λ·U`."""
    from skyroute import planning

    return planning.cost_map(pred.labels, pred.uncertainty, lam=lam, class_costs=class_costs)


@register_risk("expected")
def _risk_expected(pred, lam, class_costs, alpha):
    """The expected class cost `Σ p_k C_k + λ·U`."""
    from skyroute import planning

    return planning.expected_cost(pred.mean_probs, pred.uncertainty, lam=lam,
                                  class_costs=class_costs)


@register_risk("cvar")
def _risk_cvar(pred, lam, class_costs, alpha):
    """CVaR of the class cost when a sample and then a class are drawn, at level `alpha`
    (λ is not used): its class weights are the mean over the samples of P(k|x)
    (`planning.class_weights`), so the mean probabilities give the same map as the n
    samples, without keeping them."""
    from skyroute import planning

    kwargs = {} if alpha is None else {"alpha": alpha}
    return planning.cvar_cost(np.asarray(pred.mean_probs)[None], class_costs=class_costs,
                              **kwargs)


def check_risk(risk: str) -> str:
    """`risk` when it names a registered risk measure, else one clear error."""
    if not isinstance(risk, str) or risk not in _RISKS:
        raise SkyrouteError(f"unknown risk measure {risk!r}; known: {', '.join(RISKS)}")
    return risk


def risk_cost(perception: PerceptionResult, lam: float, risk: str = DEFAULT_RISK,
              class_costs: np.ndarray | None = None, alpha: float | None = None) -> np.ndarray:
    """The planner's cost map under a registered risk measure (`RISKS`): Eq. 1
    `C(label) + λ·U` ("mean-var"), the expected class cost `Σ p_k C_k + λ·U` ("expected"),
    or CVaR of the class cost over the MC samples (`risk="cvar"`, at level `alpha`; λ is
    then not used)."""
    _check_alpha(alpha)
    costs = None if class_costs is None else _class_costs(class_costs)
    return _risk_cost(perception, check_lambda(lam), check_risk(risk), costs, alpha)


def _risk_cost(perception, lam: float, risk: str, class_costs, alpha) -> np.ndarray:
    """`risk_cost` with its arguments already checked."""
    return _RISKS[risk](perception.prediction, lam, class_costs, alpha)


def snap_cell(cost: np.ndarray, labels: np.ndarray, cell: tuple[int, int], what: str
              ) -> tuple[tuple[int, int], str | None]:
    """The nearest cell that may be entered and is predicted navigable (road, lane marking);
    the cell itself if it already is. Returns the cell and a note when it moved."""
    r, c = cell
    nav = navigable()[np.asarray(labels)] & np.isfinite(cost)
    if nav[r, c]:
        return cell, None
    if not nav.any():
        from skyroute.planning import nearest_free

        new = nearest_free(cost, cell)
        why = "cost inf"
    else:
        rr, cc = np.nonzero(nav)
        i = int(np.argmin((rr - r) ** 2 + (cc - c) ** 2))
        new = (int(rr[i]), int(cc[i]))
        why = "cost inf" if not np.isfinite(cost[r, c]) else "not navigable"
    if new == cell:
        return cell, None
    was = NAMES[int(labels[r, c])]
    now = NAMES[int(labels[new])]
    dist = math.hypot(new[0] - r, new[1] - c)
    return new, (f"{what} moved from {cell_text(cell)} on {was} ({why}) to {cell_text(new)} "
                 f"on {now}, {dist:.1f} px away")


def _endpoints(cost, perception: PerceptionResult, start, goal, snap: bool):
    """The route's end cells (snapped when asked) and its notes: the perception's, then
    what was moved or is doubtful."""
    labels = perception.prediction.labels
    notes = list(perception.notes)
    cells = []
    for cell, what in ((start, "start"), (goal, "goal")):
        if snap:
            cell, note = snap_cell(cost, labels, cell, what)
            if note:
                notes.append(note)
        elif not np.isfinite(cost[cell]):
            raise SkyrouteError(
                f"{what} {cell_text(cell)} is on a lethal cell "
                f"({NAMES[int(labels[cell])]}, cost inf); move it or use --snap"
            )
        elif not navigable()[int(labels[cell])]:
            notes.append(f"{what} {cell_text(cell)} is on {NAMES[int(labels[cell])]} "
                         "(predicted not navigable); --snap would move it to the nearest road")
        cells.append(cell)
    return cells[0], cells[1], notes


def route_on(
    perception: PerceptionResult,
    start: Sequence[int],
    goal: Sequence[int],
    *,
    lam: float = DEFAULT_LAMBDA,
    risk: str = DEFAULT_RISK,
    class_costs: np.ndarray | None = None,
    alpha: float | None = None,
    snap: bool = False,
    corner_cutting: bool = True,
    cost: np.ndarray | None = None,
    planner: Callable[..., Any] | None = None,
) -> RouteResult:
    """Plan one route on a `PerceptionResult` (the planning half of the pipeline).

    A start or goal on a lethal (`inf`) cell is an error unless `snap`, which moves it to
    the nearest enterable, predicted-navigable cell and says so in `notes`. An unreachable
    goal raises `skyroute.planning.NoPathError`. `cost` may pass a precomputed cost map;
    `planner(cost, start, goal, corner_cutting=…)` replaces the exact `planning.plan_path`
    (the tiled path's coarse-to-fine option).

    Examples
    --------
    The networks run once (`perceive`); every route after that is only a search:

    >>> from skyroute.world import make_scene
    >>> seen = perceive(make_scene(200003, 96).image, samples=2)
    >>> cautious = route_on(seen, (51, 40), (4, 15), lam=1e5)
    >>> bold = route_on(seen, (51, 40), (4, 15), lam=0)
    >>> bold.path.cost <= cautious.path.cost
    True
    """
    if not isinstance(perception, PerceptionResult):
        raise SkyrouteError(f"route_on needs a PerceptionResult (from perceive), got "
                            f"{type(perception).__name__}")
    shape = perception.image.shape[:2]
    _check_alpha(alpha)
    if cost is not None:
        cost = _check_cost_map(cost, shape)
    if planner is not None and not callable(planner):
        raise SkyrouteError(f"planner must be a function, got {type(planner).__name__}")
    return _route_on(perception, check_cell(start, shape, "start"),
                     check_cell(goal, shape, "goal"), lam=check_lambda(lam),
                     risk=check_risk(risk), costs=_class_costs(class_costs), alpha=alpha,
                     snap=snap, corner_cutting=corner_cutting, cost=cost, planner=planner)


def _route_on(perception: PerceptionResult, s0: tuple[int, int], g0: tuple[int, int], *,
              lam: float, risk: str, costs: np.ndarray, alpha: float | None, snap: bool,
              corner_cutting: bool = True, cost: np.ndarray | None = None,
              planner: Callable[..., Any] | None = None) -> RouteResult:
    """`route_on` with its arguments already checked."""
    from skyroute import planning

    t = time.perf_counter()
    if cost is None:
        cost = _risk_cost(perception, lam, risk, costs, alpha)
        if np.isnan(cost).any():  # a perception with NaN probabilities or U: not "lethal"
            raise SkyrouteError("the cost map has NaN cells: the perception's probabilities "
                                "or uncertainty hold NaN")
    t_cost = time.perf_counter() - t
    s, g, notes = _endpoints(cost, perception, s0, g0, snap)
    t = time.perf_counter()
    path = (planner or planning.plan_path)(cost, s, g, corner_cutting=corner_cutting)
    t_plan = time.perf_counter() - t
    timings = {**perception.timings, "cost": t_cost, "plan": t_plan}
    return RouteResult(path=path, start=s, goal=g, requested_start=s0, requested_goal=g0,
                       lam=lam, risk=risk, cost=cost, class_costs=costs, perception=perception,
                       timings=timings, notes=tuple(notes))


def _class_costs(class_costs: np.ndarray | None) -> np.ndarray:
    from skyroute.classes import NAMES, NUM_CLASSES, default_costs
    from skyroute.limits import check_cost

    if class_costs is None:
        return default_costs()
    try:
        costs = np.asarray(class_costs, dtype=np.float64)
    except (TypeError, ValueError):
        costs = None
    if costs is None or costs.shape != (NUM_CLASSES,):
        raise SkyrouteError(f"class_costs must be {NUM_CLASSES} costs >= 0 (or inf), one per "
                            f"class, got {class_costs!r}")
    for name, value in zip(NAMES, costs.tolist(), strict=True):
        check_cost(value, f"the cost of {name!r}")  # the bounds of a --costs file
    return costs


def _check_alpha(alpha) -> None:
    """CVaR's tail fraction, as `--alpha` is checked: a number in (0, 1] (or None)."""
    if alpha is not None:
        from skyroute.limits import check_range

        check_range(alpha, "alpha", 0, 1.0, above=True)


def _check_cost_map(cost, shape: tuple[int, int]) -> np.ndarray:
    """A given cost map: float `(H,W)` of the photo's shape, costs >= 0 or inf, no NaN."""
    arr = np.asarray(cost)
    if arr.shape != tuple(shape) or not np.issubdtype(arr.dtype, np.floating):
        raise SkyrouteError(f"cost must be a float array of the photo's shape {tuple(shape)}, "
                            f"got {arr.dtype} {arr.shape}")
    if np.isnan(arr).any() or (arr < 0).any():
        raise SkyrouteError("cost must hold costs >= 0 or inf (may not be entered); it has "
                            "NaN or negative cells")
    return cost


def plan_route(
    image: np.ndarray,
    start: Sequence[int],
    goal: Sequence[int],
    *,
    lam: float = DEFAULT_LAMBDA,
    perception: str | None = None,
    masker: str | np.ndarray = "auto",
    inpainter: str | None = None,
    samples: int = 20,
    risk: str = DEFAULT_RISK,
    class_costs: np.ndarray | None = None,
    seed: int = 0,
    camera: Any = None,
    kernel: int | None = None,
    alpha: float | None = None,
    snap: bool = False,
    models: Models | None = None,
    progress: Progress | None = None,
    resolution: float | None = None,
    nadir: tuple[float, float] | str | None = "centre",
) -> RouteResult:
    """Drone photo to route in one call: `perceive` then `route_on`.

    Arguments are checked before any network runs, so a mistake costs no time.
    See `perceive` for the perception options and `route_on` for the planning ones.

    Returns
    -------
    RouteResult
        `path` (cells, cost, length), the cost map, the perception, notes and timings.

    Examples
    --------
    A small synthetic city (a few seconds: the shipped networks run on it). The default
    perception, "auto", ran the amodal network: the photo looks like the city it learnt
    from:

    >>> from skyroute.world import make_scene
    >>> city = make_scene(200003, 96)
    >>> r = plan_route(city.image, (51, 40), (4, 15), samples=2)
    >>> r.path.cells[0].tolist(), r.path.cells[-1].tolist(), r.perception.perception
    ([51, 40], [4, 15], 'amodal')
    >>> plan_route(city.image, (51, 40), (4, 15), lam=-1)
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: lambda must be a finite number in 0..1e+09, got -1
    """
    from skyroute.io.images import check_image_array

    image = check_image_array(image)
    lam = check_lambda(lam)
    mode, fill = resolve_perception(perception, inpainter)
    _check_options(masker, risk, samples)
    _check_perceive_args(samples=samples, seed=seed, camera=camera, kernel=kernel,
                         models=models, progress=progress, resolution=resolution,
                         offset=(0, 0), nadir=nadir)
    s0 = check_cell(start, image.shape[:2], "start")
    g0 = check_cell(goal, image.shape[:2], "goal")
    costs = _class_costs(class_costs)
    _check_alpha(alpha)
    seen = _perceive(image, mode=mode, masker=masker, inpainter=fill, samples=samples,
                     seed=seed, camera=camera, kernel=kernel, keep_samples=False,
                     models=models, progress=progress, resolution=resolution,
                     nadir=nadir)
    if progress:
        progress("planning")
    return _route_on(seen, s0, g0, lam=lam, risk=risk, costs=costs, alpha=alpha, snap=snap)


def plan_routes(
    image: np.ndarray | PerceptionResult,
    pairs: Sequence[tuple[Sequence[int], Sequence[int]]],
    lams: Sequence[float] = (DEFAULT_LAMBDA,),
    *,
    risk: str = DEFAULT_RISK,
    class_costs: np.ndarray | None = None,
    alpha: float | None = None,
    snap: bool = False,
    progress: Progress | None = None,
    **perceive_options,
) -> list[RouteResult]:
    """Many (start, goal) pairs and λ values on one perception.

    The image is segmented (and inpainted) once; for each λ the cost map is built once and
    each distinct start needs one multi-goal search (`planning.plan_paths`) for all its
    goals. `image` may be an image (perceived with `perceive_options`) or a
    `PerceptionResult`.
    Returns the results λ-major: `results[i * len(pairs) + j]` is λ `lams[i]`, pair `j`.

    Examples
    --------
    >>> from skyroute.world import make_scene
    >>> seen = perceive(make_scene(200003, 96).image, samples=2)
    >>> rs = plan_routes(seen, [((51, 40), (4, 15)), ((4, 15), (51, 40))], lams=(0, 1000))
    >>> [(r.lam, r.start) for r in rs]
    [(0.0, (51, 40)), (0.0, (4, 15)), (1000.0, (51, 40)), (1000.0, (4, 15))]
    """
    from skyroute import planning

    lams = [check_lambda(v) for v in lams]
    if not lams:
        raise SkyrouteError("plan_routes needs at least one lambda")
    check_risk(risk)
    _check_alpha(alpha)
    shape = (image.image if isinstance(image, PerceptionResult)
             else np.asarray(image)).shape[:2]
    asked = [(check_cell(s, shape, "start"), check_cell(g, shape, "goal")) for s, g in pairs]
    if isinstance(image, PerceptionResult):
        perception = image
    else:
        perception = perceive(image, progress=progress, **perceive_options)
    costs = _class_costs(class_costs)
    results: list[RouteResult] = []
    for lam in lams:
        t = time.perf_counter()
        cost = _risk_cost(perception, lam, risk, costs, alpha)
        t_cost = time.perf_counter() - t
        ends = [_endpoints(cost, perception, s, g, snap) for s, g in asked]
        by_source: dict[tuple[int, int], list[int]] = {}
        for j, (s, _, _) in enumerate(ends):
            by_source.setdefault(s, []).append(j)
        paths: dict[int, Any] = {}
        t = time.perf_counter()
        for s, idx in by_source.items():
            row = planning.plan_paths(cost, [s], [ends[j][1] for j in idx])[0]
            paths.update(zip(idx, row, strict=True))
        t_plan = time.perf_counter() - t
        timings = {**perception.timings, "cost": t_cost, "plan": t_plan}
        for j, ((s0, g0), (s, g, notes)) in enumerate(zip(asked, ends, strict=True)):
            results.append(RouteResult(
                path=paths[j], start=s, goal=g, requested_start=s0, requested_goal=g0,
                lam=lam, risk=risk, cost=cost, class_costs=costs, perception=perception,
                timings=timings, notes=tuple(notes)))
    return results
