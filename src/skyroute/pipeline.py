"""From one drone photo to a risk-aware route: the only place that knows the order.

    image ─► segment (few MC samples) ─► auto mask ─► inpaint ─► segment (MC, n samples)
          ─► cost map Ĉ = C(label) + λ·U (or CVaR over the samples) ─► optimal grid search

`perceive` runs the networks once; `route_on` plans on its result for any start, goal and λ;
`plan_route` is both in one call and `plan_routes` plans many pairs and λ values on one
perception (one multi-goal search per source and λ). Heavy modules are imported inside the
functions so that importing this module (and `skyroute --help`) stays fast.
"""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skyroute.classes import NAMES, navigable
from skyroute.errors import SkyrouteError

#: Default risk weight λ of Eq. 1. U (variance of probabilities averaged over the classes)
#: is small with the shipped segmenter (512² test city: median 7e-8, 90th percentile 3e-4,
#: 99th 4e-3), so λ must be in the thousands to weigh against the class costs 1 and 10.
#: Chosen on validation scenes (seeds 100010-100040, 10 pairs each; docs/pipeline.md):
#: mean regret fell from 1.66-1.69 at λ = 0 to 1.22-1.25 for λ in 10³-10⁵, and at 10⁴
#: median regret was lowest and surprise about 0.
DEFAULT_LAMBDA = 10000.0
#: MC samples of the first segmentation, whose labels only feed the auto mask.
MASK_SAMPLES = 2
RISKS = ("mean-var", "cvar")
MASKERS = ("auto", "auto-trees", "auto-vehicles", "auto-trees-vehicles")
Progress = Callable[[str], None]


@dataclass
class Models:
    """The loaded networks, so that repeated calls do not reload weights. Load lazily with
    `load_models`; pass the same object to many `perceive`/`plan_route` calls."""

    segmenter: Any = None
    inpainter: Any = None

    def cards(self) -> dict[str, dict]:
        """Short model cards (name, version, checksum, …) for summary files."""
        out = {}
        for key, model in (("segmenter", self.segmenter), ("inpainter", self.inpainter)):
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
                inpainter_name: str = "auto") -> Models:
    """Load the segmenter, and the pconv network when `inpainter` is "pconv" (by default the
    one for automated masks, `pconv_weights`)."""
    from skyroute.perception import load_segmenter

    models = Models(segmenter=load_segmenter(segmenter_name))
    if inpainter == "pconv":
        from skyroute.occlusion import load_inpainter

        models.inpainter = load_inpainter(inpainter_name)
    return models


@dataclass(frozen=True)
class Perception:
    """What the networks saw: everything the planner needs, for any start, goal and λ.

    `mask` is all False and `inpainted` is the input when no inpainting was done (the
    paper's baseline). `prediction` is the segmenter's `Prediction` of `inpainted`.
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
    perception: Perception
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


# --------------------------------------------------------------------------- checks


def check_lambda(lam: float) -> float:
    """λ as a float; negative, NaN, infinite or absurdly large λ is a user error (Eq. 1
    needs λ ≥ 0; past `limits.MAX_LAMBDA` route costs lose every other difference)."""
    from skyroute.limits import MAX_LAMBDA

    try:
        value = float(lam)
    except (TypeError, ValueError):
        raise SkyrouteError(f"lambda must be a number, got {lam!r}") from None
    if not math.isfinite(value) or not 0 <= value <= MAX_LAMBDA:
        raise SkyrouteError(f"lambda must be a finite number in 0..{MAX_LAMBDA:g}, got {lam!r}")
    return value


def check_cell(cell: Sequence[int], shape: tuple[int, int], what: str) -> tuple[int, int]:
    """`(row, col)` as ints inside an image of `shape`, else a `SkyrouteError` saying where."""
    try:
        r, c = (int(v) for v in cell)
        if any(float(v) != int(v) for v in cell):
            raise ValueError
    except (TypeError, ValueError):
        raise SkyrouteError(f"{what} must be a (row, col) pair of integers, got {cell!r}") from None
    h, w = shape
    if not (0 <= r < h and 0 <= c < w):
        raise SkyrouteError(
            f"{what} ({r}, {c}) is outside the image: rows 0..{h - 1}, columns 0..{w - 1}"
        )
    return r, c


def _check_options(inpainter: str, masker, risk: str, samples: int) -> None:
    from skyroute.occlusion import INPAINTERS

    if inpainter != "none" and inpainter not in INPAINTERS:
        raise SkyrouteError(
            f"unknown inpainter {inpainter!r}; known: none, {', '.join(INPAINTERS)}")
    if isinstance(masker, str) and masker not in MASKERS:
        raise SkyrouteError(f"unknown masker {masker!r}; known: {', '.join(MASKERS)}")
    if risk not in RISKS:
        raise SkyrouteError(f"unknown risk measure {risk!r}; known: {', '.join(RISKS)}")
    if isinstance(samples, bool) or not isinstance(samples, int | np.integer) or samples < 1:
        raise SkyrouteError(f"samples must be a positive integer, got {samples!r}")


# --------------------------------------------------------------------------- stages


def perceive(
    image: np.ndarray,
    *,
    masker: str | np.ndarray = "auto",
    inpainter: str = "pconv",
    samples: int = 20,
    seed: int = 0,
    camera: Any = None,
    kernel: int | None = None,
    keep_samples: bool = False,
    models: Models | None = None,
    progress: Progress | None = None,
) -> Perception:
    """Segment, mask, inpaint and segment again: the network half of the pipeline.

    Parameters
    ----------
    image : `uint8 (H,W,3)` RGB.
    masker : "auto" (the paper's mask: buildings near lane markings), "auto-trees" (tree
        canopy counts as an occluder too), "auto-vehicles" (vehicles too),
        "auto-trees-vehicles", or a bool `(H,W)` array (a hand-drawn mask).
    inpainter : "none" (plan on the raw image: the paper's baseline) or a name from
        `skyroute.occlusion.INPAINTERS`.
    samples : MC-dropout samples of the final segmentation (the paper: 20).
    seed : fixes dropout in every network, so the same call gives the same result.
    camera, kernel : geometry for the auto mask's dilation kernel (see `auto_mask`).
    keep_samples : keep the per-sample probabilities (needed for `risk="cvar"`).
    models : loaded networks to reuse; loaded here when `None`.
    """
    from skyroute.io.images import check_image_array
    from skyroute.occlusion import auto_mask, check_inputs, inpaint

    image = check_image_array(image)
    _check_options(inpainter, masker, "mean-var", samples)
    say = progress or (lambda _msg: None)
    timings: dict[str, float] = {}
    t = time.perf_counter()
    if models is None:
        say("loading models")
        importlib.import_module("skyroute.perception.predict")  # torch, timed apart

        timings["import_torch"] = time.perf_counter() - t
        t = time.perf_counter()
        models = load_models(inpainter, inpainter_name=pconv_weights(masker))
    elif inpainter == "pconv" and models.inpainter is None:
        from skyroute.occlusion import load_inpainter

        models.inpainter = load_inpainter(pconv_weights(masker))
    timings["load_models"] = time.perf_counter() - t
    from skyroute.perception.predict import check_predict_memory

    check_predict_memory(image.shape[:2], samples, keep_samples)  # before any network runs
    seg = models.segmenter
    mask = np.zeros(image.shape[:2], dtype=bool)
    inpainted = image
    masker_name = "manual" if not isinstance(masker, str) else masker
    if inpainter != "none":
        if isinstance(masker, str):
            say("segmenting for the mask")
            t = time.perf_counter()
            pre = seg.predict(image, samples=min(samples, MASK_SAMPLES), seed=seed)
            timings["segment_for_mask"] = time.perf_counter() - t
            t = time.perf_counter()
            mask = auto_mask(pre.mean_probs, kernel=kernel, camera=camera,
                             trees="trees" in masker, vehicles="vehicles" in masker)
        else:
            t = time.perf_counter()
            _, mask = check_inputs(image, masker)
        timings["mask"] = time.perf_counter() - t
        if mask.any():
            say(f"inpainting {100 * mask.mean():.1f}% of the image ({inpainter})")
            t = time.perf_counter()
            inpainted = inpaint(image, mask, inpainter, seed=seed, inpainter=models.inpainter)
            timings["inpaint"] = time.perf_counter() - t
    say(f"segmenting ({samples} MC samples)")
    t = time.perf_counter()
    prediction = seg.predict(inpainted, samples=samples, seed=seed, keep_samples=keep_samples)
    timings["segment"] = time.perf_counter() - t
    return Perception(image=image, mask=mask, inpainted=inpainted, prediction=prediction,
                      masker=masker_name if inpainter != "none" else "none",
                      inpainter=inpainter, samples=int(samples), seed=int(seed),
                      timings=timings, models=models.cards())


def risk_cost(perception: Perception, lam: float, risk: str = "mean-var",
              class_costs: np.ndarray | None = None, alpha: float | None = None) -> np.ndarray:
    """The planner's cost map: Eq. 1 `C(label) + λ·U`, or CVaR of the class cost over the MC
    samples (`risk="cvar"`, at level `alpha`; λ is then not used)."""
    from skyroute import planning

    lam = check_lambda(lam)
    pred = perception.prediction
    if risk == "mean-var":
        return planning.cost_map(pred.labels, pred.uncertainty, lam=lam, class_costs=class_costs)
    if risk == "cvar":
        if getattr(pred, "sample_probs", None) is None:
            raise SkyrouteError("risk 'cvar' needs the MC samples: perceive(keep_samples=True)")
        kwargs = {} if alpha is None else {"alpha": alpha}
        return planning.cvar_cost(pred.sample_probs, class_costs=class_costs, **kwargs)
    raise SkyrouteError(f"unknown risk measure {risk!r}; known: {', '.join(RISKS)}")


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
    return new, (f"{what} moved from ({r}, {c}) on {was} ({why}) to ({new[0]}, {new[1]}) "
                 f"on {now}, {dist:.1f} px away")


def _endpoints(cost, labels, start, goal, snap: bool):
    notes = []
    cells = []
    for cell, what in ((start, "start"), (goal, "goal")):
        if snap:
            cell, note = snap_cell(cost, labels, cell, what)
            if note:
                notes.append(note)
        elif not np.isfinite(cost[cell]):
            raise SkyrouteError(
                f"{what} ({cell[0]}, {cell[1]}) is on a lethal cell "
                f"({NAMES[int(labels[cell])]}, cost inf); move it or use --snap"
            )
        elif not navigable()[int(labels[cell])]:
            notes.append(f"{what} ({cell[0]}, {cell[1]}) is on {NAMES[int(labels[cell])]} "
                         "(predicted not navigable); --snap would move it to the nearest road")
        cells.append(cell)
    return cells[0], cells[1], notes


def route_on(
    perception: Perception,
    start: Sequence[int],
    goal: Sequence[int],
    *,
    lam: float = DEFAULT_LAMBDA,
    risk: str = "mean-var",
    class_costs: np.ndarray | None = None,
    alpha: float | None = None,
    snap: bool = False,
    corner_cutting: bool = True,
    cost: np.ndarray | None = None,
) -> RouteResult:
    """Plan one route on a `Perception` (the planning half of the pipeline).

    A start or goal on a lethal (`inf`) cell is an error unless `snap`, which moves it to
    the nearest enterable, predicted-navigable cell and says so in `notes`. An unreachable
    goal raises `skyroute.planning.NoPathError`. `cost` may pass a precomputed cost map.
    """
    from skyroute import planning

    lam = check_lambda(lam)
    shape = perception.image.shape[:2]
    s0 = check_cell(start, shape, "start")
    g0 = check_cell(goal, shape, "goal")
    costs = _class_costs(class_costs)
    t = time.perf_counter()
    if cost is None:
        cost = risk_cost(perception, lam, risk, costs, alpha)
    t_cost = time.perf_counter() - t
    s, g, notes = _endpoints(cost, perception.prediction.labels, s0, g0, snap)
    t = time.perf_counter()
    path = planning.plan_path(cost, s, g, corner_cutting=corner_cutting)
    t_plan = time.perf_counter() - t
    timings = {**perception.timings, "cost": t_cost, "plan": t_plan}
    return RouteResult(path=path, start=s, goal=g, requested_start=s0, requested_goal=g0,
                       lam=lam, risk=risk, cost=cost, class_costs=costs, perception=perception,
                       timings=timings, notes=tuple(notes))


def _class_costs(class_costs: np.ndarray | None) -> np.ndarray:
    from skyroute.classes import NUM_CLASSES, default_costs

    if class_costs is None:
        return default_costs()
    costs = np.asarray(class_costs, dtype=np.float64)
    if costs.shape != (NUM_CLASSES,) or np.isnan(costs).any() or (costs < 0).any():
        raise SkyrouteError(f"class_costs must be {NUM_CLASSES} costs >= 0 (or inf)")
    return costs


def plan_route(
    image: np.ndarray,
    start: Sequence[int],
    goal: Sequence[int],
    *,
    lam: float = DEFAULT_LAMBDA,
    masker: str | np.ndarray = "auto",
    inpainter: str = "pconv",
    samples: int = 20,
    risk: str = "mean-var",
    class_costs: np.ndarray | None = None,
    seed: int = 0,
    camera: Any = None,
    kernel: int | None = None,
    alpha: float | None = None,
    snap: bool = False,
    models: Models | None = None,
    progress: Progress | None = None,
) -> RouteResult:
    """Drone photo to route in one call: `perceive` then `route_on`.

    Arguments are checked before any network runs, so a mistake costs no time.
    See `perceive` for the perception options and `route_on` for the planning ones.
    """
    from skyroute.io.images import check_image_array

    image = check_image_array(image)
    lam = check_lambda(lam)
    _check_options(inpainter, masker, risk, samples)
    check_cell(start, image.shape[:2], "start")
    check_cell(goal, image.shape[:2], "goal")
    costs = _class_costs(class_costs)
    perception = perceive(image, masker=masker, inpainter=inpainter, samples=samples,
                          seed=seed, camera=camera, kernel=kernel,
                          keep_samples=risk == "cvar", models=models, progress=progress)
    if progress:
        progress("planning")
    return route_on(perception, start, goal, lam=lam, risk=risk, class_costs=costs,
                    alpha=alpha, snap=snap)


def plan_routes(
    image: np.ndarray | Perception,
    pairs: Sequence[tuple[Sequence[int], Sequence[int]]],
    lams: Sequence[float] = (DEFAULT_LAMBDA,),
    *,
    risk: str = "mean-var",
    class_costs: np.ndarray | None = None,
    alpha: float | None = None,
    snap: bool = False,
    progress: Progress | None = None,
    **perceive_options,
) -> list[RouteResult]:
    """Many (start, goal) pairs and λ values on one perception.

    The image is segmented (and inpainted) once; for each λ the cost map is built once and
    each distinct start needs one multi-goal search (`planning.plan_paths`) for all its
    goals. `image` may be an image (perceived with `perceive_options`) or a `Perception`.
    Returns the results λ-major: `results[i * len(pairs) + j]` is λ `lams[i]`, pair `j`.
    """
    from skyroute import planning

    lams = [check_lambda(v) for v in lams]
    if not lams:
        raise SkyrouteError("plan_routes needs at least one lambda")
    if risk not in RISKS:
        raise SkyrouteError(f"unknown risk measure {risk!r}; known: {', '.join(RISKS)}")
    shape = (image.image if isinstance(image, Perception) else np.asarray(image)).shape[:2]
    asked = [(check_cell(s, shape, "start"), check_cell(g, shape, "goal")) for s, g in pairs]
    if isinstance(image, Perception):
        perception = image
    else:
        perceive_options.setdefault("keep_samples", risk == "cvar")
        perception = perceive(image, progress=progress, **perceive_options)
    costs = _class_costs(class_costs)
    labels = perception.prediction.labels
    results: list[RouteResult] = []
    for lam in lams:
        t = time.perf_counter()
        cost = risk_cost(perception, lam, risk, costs, alpha)
        t_cost = time.perf_counter() - t
        ends = [_endpoints(cost, labels, s, g, snap) for s, g in asked]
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
