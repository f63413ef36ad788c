"""Which perception routes best: raw, inpaint (each fill), amodal and an oracle, compared.

Per scene: every perception of the same photo (`pipeline.perceive`), plus the oracle (the
true ground labels as a certain prediction, U = 0), planned between the same end points
(`pick_points`, every ordered pair) for each risk measure and parameter, and scored on the
scene's ground truth by `planning.plan_scene` (regret, off-road share, surprise). Beside the
routes, the ground itself is scored where the camera cannot see it (`Scene.hidden_ground`):
navigable-or-not IoU, calibration (ECE) and AUROC of U for finding errors there.

Scene-level statistics: a route's regret is averaged per scene first (scenes, not routes,
are the independent samples); means get a percentile bootstrap 95 % interval over scenes;
perceptions are compared with raw by a Wilcoxon signed-rank test on the paired per-scene
means.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from skyroute import planning
from skyroute.classes import NAMES, NUM_CLASSES, colorize, navigable
from skyroute.experiments import planning as exp_planning
from skyroute.experiments.common import fmt, pick_points
from skyroute.experiments.stats import wilcoxon_p
from skyroute.perception.metrics import (
    CalibrationBins,
    auroc,
    confusion,
    iou_from_confusion,
    mean_iou_of_truth_classes,
)
from skyroute.perception.prediction import Prediction
from skyroute.pipeline import PerceptionResult, load_models, perceive, risk_cost
from skyroute.viz.pictures import draw_points, draw_routes, grid_picture
from skyroute.viz.report import markdown_table

#: λ values swept for the two λ-weighted risk measures, and CVaR tail fractions.
SWEEP_LAMBDAS: tuple[float, ...] = (0.0, 1.0, 10.0, 100.0, 1000.0, 10000.0, 100000.0)
SWEEP_ALPHAS: tuple[float, ...] = (1.0, 0.5, 0.1)
#: Fills compared in the inpaint mode (the pipeline's default first).
FILLS: tuple[str, ...] = ("pconv", "navier-stokes")
BUILDING = NAMES.index("building")


@dataclass(frozen=True)
class PerceptionConfig:
    """What decides the numbers (recorded with them)."""

    samples: int = 20
    points: int = 5
    fills: tuple[str, ...] = FILLS
    lams: tuple[float, ...] = SWEEP_LAMBDAS
    alphas: tuple[float, ...] = SWEEP_ALPHAS
    size: int = 512


def oracle_perception(scene: Any) -> Any:
    """The true ground labels as a certain prediction: the best any perception could do."""
    ground = np.asarray(scene.ground_labels)
    h, w = ground.shape
    probs = np.zeros((NUM_CLASSES, h, w), np.float32)
    np.put_along_axis(probs, ground[None].astype(np.int64), 1.0, axis=0)
    zero = np.zeros((h, w), np.float32)
    pred = Prediction(mean_probs=probs, labels=ground.astype(np.uint8), uncertainty=zero,
                      entropy=zero, mutual_information=zero)
    image = np.asarray(scene.image)
    return PerceptionResult(image=image, mask=np.asarray(scene.hidden_ground), inpainted=image,
                      prediction=pred, masker="none", inpainter="none", samples=1, seed=0,
                      timings={}, perception="oracle")


def ground_scores(prediction: Any, scene: Any) -> dict[str, float]:
    """How well a prediction knows the ground, on the hidden ground (`hidden_scores`) and
    everywhere: `ground_miou`, mIoU against the ground labels over the whole image (over
    the classes the truth holds, as `evaluate segment`)."""
    truth = np.asarray(scene.ground_labels)
    labels = np.asarray(prediction.labels)
    hidden = np.asarray(scene.hidden_ground)
    out = {"ground_miou": mean_iou_of_truth_classes(confusion(truth, labels))}
    if not hidden.any():
        return {**out, "hidden_nav_iou": float("nan"), "hidden_ece": float("nan"),
                "hidden_auroc_u": float("nan"), "hidden_px": 0}
    return {**out, **hidden_scores(labels[hidden], np.asarray(prediction.mean_probs)[:, hidden],
                                   np.asarray(prediction.uncertainty)[hidden], truth[hidden])}


def hidden_scores(labels: np.ndarray, mean_probs: np.ndarray, uncertainty: np.ndarray,
                  truth: np.ndarray) -> dict[str, Any]:
    """The hidden-ground scores of a prediction's `labels` `(P,)`, `mean_probs` `(K, P)`
    and U `(P,)` against the `truth` `(P,)` at the same P hidden pixels.

    `hidden_nav_iou`: IoU of "navigable" (NaN where neither holds any); `hidden_ece`:
    calibration of the top class (`hidden_bins`: its bins' pixel counts, summed
    confidences and hits, which `score_summary` pools over scenes); `hidden_auroc_u`:
    AUROC of U for finding the wrong labels (NaN with none or all wrong); `hidden_px`.

    Examples
    --------
    >>> mp = np.array([[0.9, 0.2, 0.6], [0.1, 0.8, 0.4]])
    >>> s = hidden_scores(mp.argmax(0), mp, np.array([0.0, 0.1, 0.3]), np.array([0, 1, 1]))
    >>> s["hidden_auroc_u"], s["hidden_px"]
    (1.0, 3)
    """
    nav = navigable()
    t, p = np.asarray(truth), np.asarray(labels)
    bins = CalibrationBins()
    bins.add(np.asarray(mean_probs), t)
    wrong = t != p
    u = np.asarray(uncertainty)
    return {"hidden_nav_iou": float(iou_from_confusion(confusion(nav[t], nav[p], 2))[1]),
            "hidden_ece": bins.ece(), "hidden_bins": bins.sums(),
            "hidden_auroc_u": auroc(u, wrong) if 0 < wrong.sum() < wrong.size else float("nan"),
            "hidden_px": int(t.size)}


def scene_perceptions(scene: Any, models: Any, config: PerceptionConfig) -> dict[str, Any]:
    """Every perception of the scene's photo by name, and the oracle."""
    image = np.asarray(scene.image)
    seed = int(scene.seed)
    common = {"samples": config.samples, "seed": seed, "models": models}
    out = {"raw": perceive(image, perception="raw", **common),
           "amodal": perceive(image, perception="amodal", **common)}
    for fill in config.fills:
        out[f"inpaint ({fill})"] = perceive(image, perception="inpaint", inpainter=fill,
                                            **common)
    out["oracle"] = oracle_perception(scene)
    return out


def evaluate_scene(scene: Any, models: Any, config: PerceptionConfig
                   ) -> tuple[list[dict], list[dict], dict[str, Any]]:
    """Route rows and ground-score rows of one scene, and its perceptions (for figures)."""
    from skyroute.experiments.masking import mask_scores  # lazy: cv2

    perceptions = scene_perceptions(scene, models, config)
    points = pick_points(scene, config.points, int(scene.seed))
    rows = exp_planning.plan_scene(
        scene, perceptions, points,
        maps=lambda p: exp_planning.risk_maps(p, config.lams, config.alphas,
                                              ("mean-var", "expected")))
    scores = []
    for name, p in perceptions.items():
        rec = {"seed": int(scene.seed), "perception": name,
               **ground_scores(p.prediction, scene)}
        if name != "raw":  # its mask: what it took for hidden (raw takes nothing)
            rec["hidden_mask_iou"] = mask_scores(p.mask, scene)["iou"]
        vis = p.visible if p.visible is not None else (p.prediction if name == "raw" else None)
        if vis is not None:
            rec["visible_miou"] = mean_iou_of_truth_classes(
                confusion(np.asarray(scene.labels), np.asarray(vis.labels)))
        scores.append(rec)
    return rows, scores, perceptions


def bootstrap_ci(values: np.ndarray, seed: int = 0, draws: int = 2000,
                 level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of `values` (NaNs dropped).

    Examples
    --------
    >>> lo, hi = bootstrap_ci(np.array([1.0, 2.0, 3.0, 4.0]))
    >>> 1.0 <= lo < 2.5 < hi <= 4.0
    True
    """
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(draws, v.size))].mean(axis=1)
    a = (1.0 - level) / 2
    return float(np.quantile(means, a)), float(np.quantile(means, 1 - a))


def scene_means(rows: Sequence[dict], key: str = "regret") -> dict[tuple, dict[int, float]]:
    """`{(perception, risk, param): {seed: mean of key over the scene's routes}}`."""
    acc: dict[tuple, dict[int, list[float]]] = {}
    for r in rows:
        acc.setdefault((r["image"], r["risk"], r["param"]), {}).setdefault(
            r["seed"], []).append(r[key])
    return {k: {s: float(np.nanmean(v)) for s, v in d.items()} for k, d in acc.items()}


def summary(rows: Sequence[dict], baseline: str = "raw", worse_by: float = 0.05
            ) -> list[dict]:
    """One row per (perception, risk, param): mean regret over scenes with a bootstrap 95 %
    interval, off-road share, and the paired comparison with `baseline` at the same risk
    and parameter (Wilcoxon p, share of scenes worse than it by more than `worse_by`)."""
    regret = scene_means(rows, "regret")
    offroad = scene_means(rows, "offroad")
    out = []
    for key, by_seed in regret.items():
        name, risk, param = key
        seeds = sorted(by_seed)
        v = np.array([by_seed[s] for s in seeds])
        lo, hi = bootstrap_ci(v)
        rec = {"perception": name, "risk": risk, "param": param, "scenes": len(seeds),
               "regret": float(np.nanmean(v)), "regret_lo": lo, "regret_hi": hi,
               "offroad": float(np.nanmean([offroad[key][s] for s in seeds]))}
        base = regret.get((baseline, risk, param))
        if base is not None and name != baseline:
            d = np.array([by_seed[s] - base[s] for s in seeds if s in base])
            rec["vs_raw_diff"] = float(np.nanmean(d))
            rec["vs_raw_p"] = wilcoxon_p(d)
            rec["vs_raw_worse_share"] = float(np.mean(d > worse_by))
        out.append(rec)
    return out


def pooled_ece(bins: Sequence, seed: int = 0, draws: int = 2000, level: float = 0.95
               ) -> tuple[float, float, float]:
    """ECE of every scene's pixels together (Guo et al.'s definition over a whole
    evaluation set), from each scene's `(counts, summed confidences, hits)` per bin, and a
    percentile bootstrap interval over scenes: `(ece, lo, hi)`.

    Why beside the mean of per-scene ECEs: a scene the network is overconfident on and
    one it is underconfident on each add to that mean, while pooled they can cancel; the
    gap between the two says how much of the miscalibration is from scene to scene, which
    no global temperature can mend.

    Examples
    --------
    >>> over = [[0, 10], [0, 9.0], [0, 5]]   # 10 pixels at 0.9 confidence, 5 right
    >>> under = [[0, 10], [0, 6.0], [0, 10]]  # 10 pixels at 0.6 confidence, all right
    >>> round(pooled_ece([over, under])[0], 3)  # the two scenes' ECE: 0.4 and 0.4
    0.0
    """
    b = np.asarray(bins, np.float64)  # (scenes, 3, bins)

    def ece(tot: np.ndarray) -> float:
        return CalibrationBins.from_sums(tot).ece()

    rng = np.random.default_rng(seed)
    boot = [ece(b[rng.integers(0, len(b), len(b))].sum(0)) for _ in range(draws)]
    a = (1.0 - level) / 2
    return ece(b.sum(0)), float(np.nanquantile(boot, a)), float(np.nanquantile(boot, 1 - a))


def score_summary(scores: Sequence[dict]) -> list[dict]:
    """Mean ground scores per perception (hidden-ground figures pooled by scene mean), and
    the hidden-ground ECE of all scenes' pixels together (`pooled_ece`)."""
    keys = ("hidden_nav_iou", "hidden_ece", "hidden_auroc_u", "ground_miou", "visible_miou",
            "hidden_mask_iou")
    by: dict[str, list[dict]] = {}
    for r in scores:
        by.setdefault(r["perception"], []).append(r)
    out = []
    for name, rs in by.items():
        rec: dict[str, Any] = {"perception": name, "scenes": len(rs)}
        for k in keys:
            v = np.array([r.get(k, np.nan) for r in rs], np.float64)
            rec[k] = float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
        bins = [r["hidden_bins"] for r in rs if "hidden_bins" in r]
        if bins:
            rec["hidden_ece_pooled"], rec["hidden_ece_pooled_lo"], \
                rec["hidden_ece_pooled_hi"] = pooled_ece(bins)
        out.append(rec)
    return out


def run(seeds: Sequence[int], models: Any = None, config: PerceptionConfig = PerceptionConfig(),
        *, progress: bool = True) -> dict[str, Any]:
    """Evaluate every scene of `seeds`; returns the route rows, scores and summaries."""
    from skyroute.world import make_scene  # lazy: cv2, numba

    if models is None:
        models = load_models("pconv", amodal=True)
    rows: list[dict] = []
    scores: list[dict] = []
    first = None
    for i, s in enumerate(tqdm(list(seeds), desc="perceptions", unit="scene",
                               disable=not progress, file=sys.stderr)):
        scene = make_scene(int(s), config.size)
        r, sc, perceptions = evaluate_scene(scene, models, config)
        rows += r
        scores += sc
        if i == 0:  # kept for the figure, so that it needs no second network pass
            first = (scene, perceptions)
    return {"seeds": [int(s) for s in seeds], "config": asdict(config),
            "rows": rows, "scores": scores, "summary": summary(rows),
            "score_summary": score_summary(scores), "models": models.cards(),
            "first_scene": first}


# --------------------------------------------------------------------------- report


def _pval(p: Any) -> str:
    try:
        p = float(p)
    except (TypeError, ValueError):
        return "–"
    if not np.isfinite(p):
        return "–"
    return "< 1e-4" if p < 1e-4 else f"{p:.2g}"


def _pooled(s: dict) -> str:
    if "hidden_ece_pooled" not in s:
        return "–"
    return (f"{fmt(s['hidden_ece_pooled'])} [{fmt(s['hidden_ece_pooled_lo'])}, "
            f"{fmt(s['hidden_ece_pooled_hi'])}]")


def markdown_report(result: dict[str, Any], *, risk: str, lam: float, command: str = "") -> str:
    """The comparison as Markdown: routes at the given (risk, λ) with intervals and paired
    tests, the best (risk, parameter) of each perception, and the ground scores."""
    summ = result["summary"]
    seeds = result["seeds"]
    head = ["perception", "mean regret [95% CI]", "off-road", "Δ vs raw", "Wilcoxon p",
            "scenes worse than raw by > 0.05"]

    def line(r):
        return [r["perception"], f"{fmt(r['regret'])} [{fmt(r['regret_lo'])}, "
                f"{fmt(r['regret_hi'])}]", f"{100 * r['offroad']:.1f} %",
                fmt(r.get("vs_raw_diff")), _pval(r.get("vs_raw_p")),
                "–" if "vs_raw_worse_share" not in r else
                f"{100 * r['vs_raw_worse_share']:.0f} %"]

    at = [r for r in summ if r["risk"] == risk and r["param"] == lam]
    parts = [f"Seeds {seeds[0]}–{seeds[-1]} ({len(seeds)} scenes, "
             f"{result['config']['points']} points: every ordered pair), "
             f"{result['config']['samples']} MC samples.", ""]
    if command:
        parts += [f"`{command}`", ""]
    parts += [f"**Routes at risk = {risk}, λ = {lam:g}** (per-scene mean regret; regret 1 is "
              "perfect):", "", markdown_table(head, [line(r) for r in at]), ""]
    best = {}
    for r in summ:
        if r["perception"] not in best or r["regret"] < best[r["perception"]]["regret"]:
            best[r["perception"]] = r
    parts += ["**Each perception at its best risk measure and parameter** (chosen after the "
              "fact: an upper bound, not a default):", "",
              markdown_table(["perception", "risk", "λ or α", "mean regret [95% CI]"],
                             [[b["perception"], b["risk"], f"{b['param']:g}",
                               f"{fmt(b['regret'])} [{fmt(b['regret_lo'])}, "
                               f"{fmt(b['regret_hi'])}]"] for b in best.values()]), ""]
    parts += ["**The ground where the camera cannot see it** (`Scene.hidden_ground`), mean "
              "over scenes:", "",
              markdown_table(["perception", "navigable IoU, hidden", "ECE, hidden",
                              "ECE, hidden, all scenes' pixels pooled [95% CI]",
                              "AUROC of U for errors, hidden", "mIoU vs ground labels",
                              "visible mIoU", "IoU of its hidden-ground mask"],
                             [[s["perception"], fmt(s["hidden_nav_iou"]), fmt(s["hidden_ece"]),
                               _pooled(s), fmt(s["hidden_auroc_u"]), fmt(s["ground_miou"]),
                               fmt(s["visible_miou"]), fmt(s.get("hidden_mask_iou"))]
                              for s in result["score_summary"]]), "",
              "The mask is what a perception took for hidden: inpaint's occluder mask (what "
              "it filled), amodal's pixels where its ground differs from what it sees.", ""]
    return "\n".join(parts)


def routes_figure(scene: Any, perceptions: dict[str, Any], config: PerceptionConfig, *,
                  lam: float, risk: str) -> np.ndarray:
    """Routes of every perception (`scene_perceptions`, or `run`'s "first_scene") between
    the same points on one scene, and the truth."""
    points = pick_points(scene, config.points, int(scene.seed))
    pairs = [(points[i], points[j]) for i in range(len(points))
             for j in range(len(points)) if i < j]
    truth = planning.cost_map(scene.ground_labels)
    tiles = [("photo (input)", np.asarray(scene.image))]
    best = [planning.plan_path(truth, s, g).cells for s, g in pairs]
    for name, p in perceptions.items():
        cost = risk_cost(p, lam, risk)
        cells = [planning.plan_path(cost, s, g).cells for s, g in pairs]
        t = sum(planning.route_cost(c, truth) for c in cells)
        o = sum(planning.route_cost(c, truth) for c in best)
        pic = draw_points(draw_routes(colorize(p.prediction.labels), cells), points)
        tiles.append((f"{name}: regret {t / o:.3f}", pic))
    return grid_picture(tiles, columns=3)
