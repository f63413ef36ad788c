"""Experiment 3, planning: surprise, true cost, regret and off-road share of risk-aware routes.

As in the paper's Sec. IV: five points per scene (on visible road, well spread:
`skyroute.experiments.common.pick_points`), every ordered source–goal pair, planned on the
segmentation of the raw image ("none") and of the inpainted image, for each λ of Eq. 1 and
for the CVaR risk measure at several tail fractions α. Each perception (one segmentation)
is reused for every λ, α and pair; each cost map needs one multi-goal search per source.

Scores of each route, from the scene's ground labels (what a UGV really drives on):

* `surprise`: DESIGN.md's Σ_path (C_true − C_pred)/length, with C_pred the class cost of
  the labels the planner used (the arg-max labels, also for CVaR, so the two risk measures
  are scored on the same scale); `surprise_ortho` uses the orthographic labels instead
  of the ground labels as C_true (the paper's reference view, where canopies hide roads);
* `true_cost`, `regret` (true cost over the optimal true cost between the same points;
  the optimum is one search per source on the true cost map), `offroad` (share of cells
  on truly non-navigable ground), `u_mean` (mean U along the route).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from skyroute import planning
from skyroute.pipeline import risk_cost

#: The paper's λ values (Fig. 8).
PAPER_LAMBDAS: tuple[float, ...] = (0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)
#: λ values beyond the paper's: this segmenter's U is mostly below 0.01, so λ·U only
#: competes with the class-cost gap (10 − 1) at λ in the hundreds to thousands.
EXTRA_LAMBDAS: tuple[float, ...] = (100.0, 1000.0, 10000.0)
LAMBDAS: tuple[float, ...] = PAPER_LAMBDAS + EXTRA_LAMBDAS
#: CVaR tail fractions: α = 1 is the expected class cost, α = 0.05 the worst 5 %.
ALPHAS: tuple[float, ...] = (1.0, 0.5, 0.2, 0.1, 0.05)


def risk_maps(perception: Any, lams: Sequence[float], alphas: Sequence[float],
              risks: Sequence[str] = ("mean-var",)) -> list[tuple[str, float, np.ndarray]]:
    """`(risk, parameter, cost map)` for every λ of each λ-weighted measure in `risks`
    ("mean-var", "expected") and every α of CVaR, of one perception.

    Every map is the pipeline's own (`pipeline.risk_cost`, which alone knows the risk
    measures), the CVaR maps included.
    """
    out = [(risk, float(lam), risk_cost(perception, lam, risk))
           for risk in risks for lam in lams]
    out += [("cvar", float(a), risk_cost(perception, 0.0, "cvar", alpha=a)) for a in alphas]
    return out


def optimal_true_costs(true_cost: np.ndarray, points: Sequence[tuple[int, int]]) -> np.ndarray:
    """`(P, P)` optimal route cost between every pair of points on the true cost map (one
    multi-goal search per source): the denominator of every regret of the scene."""
    paths = planning.plan_paths(true_cost, list(points), list(points))
    return np.array([[p.cost for p in row] for row in paths], dtype=np.float64)


def plan_scene(scene: Any, perceptions: dict[str, Any], points: Sequence[tuple[int, int]],
               lams: Sequence[float] = LAMBDAS, alphas: Sequence[float] = ALPHAS,
               *, keep_cells: bool = False, maps: Callable[[Any], list] | None = None,
               ordered: bool = True) -> list[dict[str, Any]]:
    """Plan and score every ordered pair of `points` on each perception, λ and α (with
    `ordered=False`, each pair once: from the earlier point to the later one).

    Parameters
    ----------
    scene : a `skyroute.world.Scene` (ground truth for scoring).
    perceptions : `pipeline.PerceptionResult` by image name (e.g. `{"none": …, "pconv": …}`).
    points : route end points `(row, col)`.
    keep_cells : also keep each route's cells (`"cells"`), for figures.
    maps : `perception -> [(risk, param, cost map), ...]`; default `risk_maps` over
        `lams` and `alphas`.

    Returns
    -------
    One dict per route: seed, image, risk, param, src, dst, start, goal, planned cost,
    class cost (the route's cost under C_pred alone, as λ = 0 sees it), length, true cost,
    optimum, regret, surprise, surprise_ortho, offroad, u_mean.
    """
    true_cost = planning.cost_map(scene.ground_labels)
    ortho_cost = planning.cost_map(scene.ortho_labels)
    ground = np.asarray(scene.ground_labels)
    best = optimal_true_costs(true_cost, points)
    rows: list[dict[str, Any]] = []
    pts = [tuple(int(v) for v in p) for p in points]
    for image_name, perception in perceptions.items():
        pred = perception.prediction
        pred_cost = planning.cost_map(pred.labels)
        u = np.asarray(pred.uncertainty, dtype=np.float64)
        todo = maps(perception) if maps else risk_maps(perception, lams, alphas)
        for risk, param, cost in todo:
            paths = planning.plan_paths(cost, pts, pts)
            for i, row in enumerate(paths):
                for j, path in enumerate(row):
                    if i == j or (not ordered and j < i):
                        continue
                    cells = path.cells
                    # the metrics only read the route's cells: score on its bounding box
                    # (same numbers, without validating four full-size maps per route)
                    lo, hi = cells.min(axis=0), cells.max(axis=0) + 1
                    box = (slice(lo[0], hi[0]), slice(lo[1], hi[1]))
                    local = cells - lo
                    t = planning.route_cost(local, true_cost[box])
                    rec = {
                        "seed": int(scene.seed), "image": image_name, "risk": risk,
                        "param": param, "src": i, "dst": j,
                        "start": pts[i], "goal": pts[j],
                        "planned_cost": float(path.cost),
                        "class_cost": planning.route_cost(local, pred_cost[box]),
                        "length_px": float(path.length),
                        "true_cost": t, "optimal_cost": float(best[i, j]),
                        "regret": t / best[i, j] if best[i, j] > 0 else float("nan"),
                        "surprise": planning.surprise(local, true_cost[box], pred_cost[box]),
                        "surprise_ortho": planning.surprise(local, ortho_cost[box],
                                                            pred_cost[box]),
                        "offroad": planning.offroad_fraction(local, ground[box]),
                        "u_mean": float(u[cells[:, 0], cells[:, 1]].mean()),
                    }
                    if keep_cells:
                        rec["cells"] = cells
                    rows.append(rec)
    return rows


def paired_differences(rows: Sequence[dict], key: str, a: str, b: str
                       ) -> dict[tuple[str, float], np.ndarray]:
    """`rows[key]` of image `b` minus image `a` for the same seed, pair, risk and
    parameter: the per-route effect of inpainting, keyed by `(risk, param)`."""
    index: dict[tuple, float] = {}
    for r in rows:
        if r["image"] == a:
            index[(r["seed"], r["src"], r["dst"], r["risk"], r["param"])] = r[key]
    out: dict[tuple[str, float], list[float]] = {}
    for r in rows:
        if r["image"] != b:
            continue
        k = (r["seed"], r["src"], r["dst"], r["risk"], r["param"])
        if k in index:
            out.setdefault((r["risk"], r["param"]), []).append(r[key] - index[k])
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}
