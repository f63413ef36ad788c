"""The planning half of the pipeline: a cost map from a perception under a risk measure,
the route's ends checked and snapped, and the exact optimal search. `plan_route` composes
both halves in one call; `plan_routes` plans many pairs and λ values on one perception."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from skyroute import planning
from skyroute.classes import NAMES, NUM_CLASSES, navigable
from skyroute.errors import SkyrouteError
from skyroute.io.images import check_image_array
from skyroute.limits import check_range
from skyroute.pipeline.checks import check_options, check_perceive_args, resolve_perception
from skyroute.pipeline.models import Models
from skyroute.pipeline.perceiving import PerceptionResult, Progress, perceive, perceive_checked
from skyroute.planning.cells import check_cell
from skyroute.planning.costmap import check_class_costs, check_lambda
from skyroute.planning.measures import check_risk, risk_measure

__all__ = ["DEFAULT_LAMBDA", "DEFAULT_RISK", "RouteResult", "cell_text", "endpoints",
           "plan_route", "plan_routes", "risk_cost", "route_on", "route_on_checked",
           "snap_cell"]

#: Default risk weight λ. U (variance of probabilities averaged over the classes) is small,
#: so λ must be in the hundreds to thousands to weigh against the class costs 1 and 10.
#: Chosen with the default perception and risk measure on validation scenes 100020-100039
#: (`skyroute evaluate perception`; docs/pipeline.md, "Choosing the defaults"): lowest
#: mean regret of the λ sweep for both λ-weighted measures.
DEFAULT_LAMBDA = 1000.0
#: Default risk measure, chosen on validation data (docs/pipeline.md, "Choosing the
#: defaults"): the expected class cost keeps λ as the user's knob and was within 0.006 of
#: the lowest regret there (CVaR at α = 0.5, which ignores λ).
DEFAULT_RISK = "expected"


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


def cell_text(cell: Sequence[int]) -> str:
    """A cell in both conventions, for messages: `(row, col) [x,y X,Y]`.

    Examples
    --------
    >>> cell_text((40, 495))
    '(40, 495) [x,y 495,40]'
    """
    r, c = (int(v) for v in cell)
    return f"({r}, {c}) [x,y {c},{r}]"


def risk_cost(perception: Any, lam: float, risk: str = DEFAULT_RISK,
              class_costs: np.ndarray | None = None, alpha: float | None = None) -> np.ndarray:
    """The planner's cost map of a perception (anything with a `prediction`) under a
    registered risk measure (`planning.RISKS`): Eq. 1 `C(label) + λ·U` ("mean-var"), the
    expected class cost `Σ p_k C_k + λ·U` ("expected"), or CVaR of the class cost over the
    MC samples ("cvar", at level `alpha`; λ is then not used).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from skyroute.classes import id_of
    >>> pred = SimpleNamespace(labels=np.array([[id_of("road")]]), uncertainty=np.ones((1, 1)))
    >>> risk_cost(SimpleNamespace(prediction=pred), 2.0, "mean-var").tolist()
    [[3.0]]
    """
    check_alpha(alpha)
    costs = None if class_costs is None else check_class_costs(class_costs, NUM_CLASSES)
    return risk_measure(check_risk(risk), alpha).cost_map(perception.prediction,
                                                          check_lambda(lam), costs)


def snap_cell(cost: np.ndarray, labels: np.ndarray, cell: tuple[int, int], what: str
              ) -> tuple[tuple[int, int], str | None]:
    """The nearest cell that may be entered and is predicted navigable (road, lane marking);
    the cell itself if it already is. Returns the cell and a note when it moved.

    Examples
    --------
    >>> from skyroute.classes import id_of
    >>> labels = np.array([[id_of("building"), id_of("road")]])
    >>> snap_cell(np.ones((1, 2)), labels, (0, 0), "start")[0]
    (0, 1)
    """
    r, c = cell
    nav = navigable()[np.asarray(labels)] & np.isfinite(cost)
    if nav[r, c]:
        return cell, None
    if not nav.any():
        from skyroute.planning import nearest_free  # lazy: numba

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


def endpoints(cost: np.ndarray, perception: PerceptionResult, start: tuple[int, int],
              goal: tuple[int, int], snap: bool
              ) -> tuple[tuple[int, int], tuple[int, int], list[str]]:
    """The route's end cells (snapped when asked) and its notes: the perception's, then
    what was moved or is doubtful. Without `snap`, an end on a lethal cell is an error.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from skyroute.classes import id_of
    >>> labels = np.array([[id_of("road"), id_of("vegetation")]])
    >>> seen = SimpleNamespace(prediction=SimpleNamespace(labels=labels), notes=())
    >>> s, g, notes = endpoints(np.ones((1, 2)), seen, (0, 0), (0, 1), snap=False)
    >>> s, g, notes[0].startswith("goal (0, 1) [x,y 1,0] is on vegetation")
    ((0, 0), (0, 1), True)
    """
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
    check_alpha(alpha)
    if cost is not None:
        cost = check_cost_map(cost, shape)
    if planner is not None and not callable(planner):
        raise SkyrouteError(f"planner must be a function, got {type(planner).__name__}")
    return route_on_checked(perception, check_cell(start, shape, "start"),
                            check_cell(goal, shape, "goal"), lam=check_lambda(lam),
                            risk=check_risk(risk),
                            costs=check_class_costs(class_costs, NUM_CLASSES), alpha=alpha,
                            snap=snap, corner_cutting=corner_cutting, cost=cost,
                            planner=planner)


def route_on_checked(perception: PerceptionResult, s0: tuple[int, int], g0: tuple[int, int],
                     *, lam: float, risk: str, costs: np.ndarray, alpha: float | None,
                     snap: bool, corner_cutting: bool = True, cost: np.ndarray | None = None,
                     planner: Callable[..., Any] | None = None) -> RouteResult:
    """`route_on` with its arguments already checked."""

    t = time.perf_counter()
    if cost is None:
        cost = risk_measure(risk, alpha).cost_map(perception.prediction, lam, costs)
        if np.isnan(cost).any():  # a perception with NaN probabilities or U: not "lethal"
            raise SkyrouteError("the cost map has NaN cells: the perception's probabilities "
                                "or uncertainty hold NaN")
    t_cost = time.perf_counter() - t
    s, g, notes = endpoints(cost, perception, s0, g0, snap)
    t = time.perf_counter()
    path = (planner or planning.plan_path)(cost, s, g, corner_cutting=corner_cutting)
    t_plan = time.perf_counter() - t
    timings = {**perception.timings, "cost": t_cost, "plan": t_plan}
    return RouteResult(path=path, start=s, goal=g, requested_start=s0, requested_goal=g0,
                       lam=lam, risk=risk, cost=cost, class_costs=costs, perception=perception,
                       timings=timings, notes=tuple(notes))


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
    on_perceived: Callable[[PerceptionResult], None] | None = None,
) -> RouteResult:
    """Drone photo to route in one call: `perceive` then `route_on`.

    Arguments are checked before any network runs, so a mistake costs no time.
    See `perceive` for the perception options and `route_on` for the planning ones.
    `on_perceived(perception)` is called between the two halves (`skyroute plan` warns of
    an out-of-domain photo there, before a route that then fails could hide it).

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

    image = check_image_array(image)
    lam = check_lambda(lam)
    mode, fill = resolve_perception(perception, inpainter)
    check_options(masker, samples, risk)
    check_perceive_args(samples=samples, seed=seed, camera=camera, kernel=kernel,
                        models=models, progress=progress, resolution=resolution,
                        offset=(0, 0), nadir=nadir)
    s0 = check_cell(start, image.shape[:2], "start")
    g0 = check_cell(goal, image.shape[:2], "goal")
    costs = check_class_costs(class_costs, NUM_CLASSES)
    check_alpha(alpha)
    if on_perceived is not None and not callable(on_perceived):
        raise SkyrouteError(f"on_perceived must be a function of the perception (or None), "
                            f"got {type(on_perceived).__name__}")
    seen = perceive_checked(image, mode=mode, masker=masker, inpainter=fill,
                            samples=samples, seed=seed, camera=camera, kernel=kernel,
                            keep_samples=False, models=models, progress=progress,
                            resolution=resolution, nadir=nadir)
    if on_perceived is not None:
        on_perceived(seen)
    if progress:
        progress("planning")
    return route_on_checked(seen, s0, g0, lam=lam, risk=risk, costs=costs, alpha=alpha,
                            snap=snap)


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

    lams = [check_lambda(v) for v in lams]
    if not lams:
        raise SkyrouteError("plan_routes needs at least one lambda")
    check_risk(risk)
    check_alpha(alpha)
    shape = (image.image if isinstance(image, PerceptionResult)
             else np.asarray(image)).shape[:2]
    asked = [(check_cell(s, shape, "start"), check_cell(g, shape, "goal")) for s, g in pairs]
    if isinstance(image, PerceptionResult):
        perception = image
    else:
        perception = perceive(image, progress=progress, **perceive_options)
    costs = check_class_costs(class_costs, NUM_CLASSES)
    measure = risk_measure(risk, alpha)
    results: list[RouteResult] = []
    for lam in lams:
        t = time.perf_counter()
        cost = measure.cost_map(perception.prediction, lam, costs)
        t_cost = time.perf_counter() - t
        ends = [endpoints(cost, perception, s, g, snap) for s, g in asked]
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


def check_alpha(alpha: float | None) -> None:
    """CVaR's tail fraction, as `--alpha` is checked: a number in (0, 1] (or None).

    Examples
    --------
    >>> check_alpha(0.5), check_alpha(None)
    (None, None)
    """
    if alpha is not None:
        check_range(alpha, "alpha", 0, 1.0, above=True)


def check_cost_map(cost: Any, shape: tuple[int, int]) -> np.ndarray:
    """A given cost map: float `(H,W)` of the photo's shape, costs >= 0 or inf, no NaN.

    Examples
    --------
    >>> check_cost_map(np.ones((2, 3)), (2, 3)).shape
    (2, 3)
    >>> check_cost_map(np.full((2, 3), -1.0), (2, 3))
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: cost must hold costs >= 0 or inf (may not be entered); \
it has NaN or negative cells
    """
    arr = np.asarray(cost)
    if arr.shape != tuple(shape) or not np.issubdtype(arr.dtype, np.floating):
        raise SkyrouteError(f"cost must be a float array of the photo's shape {tuple(shape)}, "
                            f"got {arr.dtype} {arr.shape}")
    if np.isnan(arr).any() or (arr < 0).any():
        raise SkyrouteError("cost must hold costs >= 0 or inf (may not be entered); it has "
                            "NaN or negative cells")
    return cost
