"""`skyroute evaluate drive`: what a robot that sees and replans actually drives.

Per scene (held-out synthetic scenes, where the ground under every occluder is known):
every perception of the photo (raw, inpaint, amodal, auto; `pipeline.perceive`), five
far-apart road points (`common.pick_points`) and their ordered pairs, and for each the
risk settings `SETTINGS` (the expected class cost at λ in `LAMBDAS`, and CVaR at its
default α). Each pair is driven by `experiments.drive.drive` on the setting's cost map
against the true cost map (the class costs of the ground labels), with the sensor disc
of `--sensor-radius` metres.

Statistics as in `experiments.perceptions`: a route's numbers are averaged per scene
first (scenes are the independent samples); means get a percentile bootstrap 95 %
interval over scenes; settings are compared by a Wilcoxon signed-rank test on paired
per-scene means (against raw at the same setting, and against λ = 0 of the same
perception: does risk aversion still pay once the robot replans?).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from skyroute import planning
from skyroute.experiments.common import fmt, pick_points
from skyroute.experiments.drive import drive, drive_scores, radius_px
from skyroute.experiments.perceptions import _pval, bootstrap_ci
from skyroute.experiments.planning import optimal_true_costs
from skyroute.experiments.stats import wilcoxon_p
from skyroute.pipeline import DEFAULT_LAMBDA, DEFAULT_PERCEPTION, DEFAULT_RISK, perceive, risk_cost
from skyroute.viz.drive import scene_drives_figure
from skyroute.viz.report import markdown_table

#: λ values driven with the default risk measure (λ = 0: no risk aversion).
LAMBDAS: tuple[float, ...] = (0.0, 10.0, 1000.0, 10000.0)
PERCEPTIONS: tuple[str, ...] = ("raw", "inpaint", "amodal", "auto")
#: Per-scene means reported and tested.
METRICS = ("executed_regret", "planned_regret", "replans", "backtrack_m", "replan_ms")


@dataclass(frozen=True)
class DriveConfig:
    """What decides the numbers (recorded with them)."""

    samples: int = 20
    points: int = 5
    size: int = 512
    sensor_radius_m: float = 10.0
    lams: tuple[float, ...] = LAMBDAS
    perceptions: tuple[str, ...] = PERCEPTIONS
    #: the inpaint mode's fill (the pipeline's default)
    fill: str = "pconv"


def settings(config: DriveConfig) -> list[tuple[str, float | None]]:
    """`(risk, λ)` of every cost map driven: the default measure at each λ, then CVaR
    (λ None: CVaR does not use it)."""
    return [(DEFAULT_RISK, float(lam)) for lam in config.lams] + [("cvar", None)]


def perceive_all(scene: Any, models: Any, config: DriveConfig) -> dict[str, Any]:
    """Every perception of the scene's photo by name (same seed rule as `evaluate
    perception`: the scene's seed fixes dropout)."""
    image = np.asarray(scene.image)
    common = {"samples": config.samples, "seed": int(scene.seed), "models": models}
    return {name: perceive(image, perception=name, **common,
                           **({"inpainter": config.fill} if name == "inpaint" else {}))
            for name in config.perceptions}


def drive_scene(scene: Any, perceptions: dict[str, Any], config: DriveConfig, *,
                keep: Sequence[tuple[str, str, float | None]] = (), replanner: Any = None
                ) -> tuple[list[dict], dict[tuple, list]]:
    """Drive every ordered pair of the scene's points under each perception and setting.

    Returns the route rows and the `Drive`s of the `keep` (perception, risk, λ) settings
    (for the figure).
    """
    seed = int(scene.seed)
    truth = planning.cost_map(scene.ground_labels)
    points = pick_points(scene, config.points, seed)
    best = optimal_true_costs(truth, points)
    mpp = float(scene.camera.metres_per_pixel)
    radius = radius_px(config.sensor_radius_m, mpp)
    rows: list[dict] = []
    kept: dict[tuple, list] = {k: [] for k in keep}
    done: dict[str, Any] = {}
    for name, p in perceptions.items():
        twin = next((n for n, q in done.items() if same_prediction(p, q)), None)
        done[name] = p
        for risk, lam in settings(config):
            if twin is not None:  # the same cost maps drive the same routes: reuse them
                rows += [{**r, "perception": name, "ran": p.perception} for r in rows
                         if r["perception"] == twin and r["risk"] == risk and r["lam"] == lam]
                if (name, risk, lam) in kept:
                    kept[(name, risk, lam)] = list(kept.get((twin, risk, lam)) or [])
                    if not kept[(name, risk, lam)]:
                        kept[(name, risk, lam)] = _drives(p, risk, lam, points, truth, radius,
                                                          replanner)
                continue
            cost = risk_cost(p, 0.0 if lam is None else lam, risk)
            for i, s in enumerate(points):
                for j, g in enumerate(points):
                    if i == j:
                        continue
                    d = drive(cost, truth, s, g, radius=radius, replanner=replanner)
                    rows.append({"seed": seed, "perception": name, "ran": p.perception,
                                 "risk": risk, "lam": lam, "src": i, "dst": j,
                                 **drive_scores(d, truth, float(best[i, j]), mpp)})
                    if (name, risk, lam) in kept and i < j:
                        kept[(name, risk, lam)].append(d)
    return rows, kept


def same_prediction(a: Any, b: Any) -> bool:
    """Whether two perceptions give the same cost maps under every risk measure (the same
    mean probabilities, labels and U): "auto" is "amodal" on a photo like the city."""
    pa, pb = a.prediction, b.prediction
    return all(np.array_equal(getattr(pa, k), getattr(pb, k))
               for k in ("mean_probs", "labels", "uncertainty"))


def _drives(p: Any, risk: str, lam: float | None, points, truth, radius, replanner) -> list:
    """The drives of each pair once (i < j), for a figure."""
    cost = risk_cost(p, 0.0 if lam is None else lam, risk)
    return [drive(cost, truth, points[i], points[j], radius=radius, replanner=replanner)
            for i in range(len(points)) for j in range(len(points)) if i < j]


def run(seeds: Sequence[int], models: Any, config: DriveConfig = DriveConfig(), *,
        progress: bool = True, keep: Sequence[tuple[str, str, float | None]] = (),
        replanner: Any = None) -> dict[str, Any]:
    """Drive every scene of `seeds`; the rows, the summary and one figure's drives per
    scene (`figures`: `(seed, image, points, {setting: [Drive]})`)."""
    from skyroute.world import make_scene  # lazy: cv2, numba

    rows: list[dict] = []
    figures = []
    t0 = time.perf_counter()
    bar = tqdm(list(seeds), desc="drive", unit="scene", disable=not progress, file=sys.stderr)
    for s in bar:
        scene = make_scene(int(s), config.size)
        perceptions = perceive_all(scene, models, config)
        r, kept = drive_scene(scene, perceptions, config, keep=keep, replanner=replanner)
        rows += r
        figures.append((int(s), np.asarray(scene.image),
                        pick_points(scene, config.points, int(s)), kept))
        bar.set_postfix(seed=str(s))
    return {"seeds": [int(s) for s in seeds], "config": asdict(config), "rows": rows,
            "summary": summary(rows), "risk_effect": risk_effect(rows),
            "seconds": time.perf_counter() - t0, "figures": figures}


# --------------------------------------------------------------------------- statistics


def per_scene(rows: Sequence[dict], key: str) -> dict[tuple, dict[int, float]]:
    """`{(perception, risk, lam): {seed: mean of key over the scene's routes}}` (NaNs
    left out of each mean; a scene with none is left out)."""
    acc: dict[tuple, dict[int, list[float]]] = {}
    for r in rows:
        acc.setdefault((r["perception"], r["risk"], r["lam"]), {}).setdefault(
            r["seed"], []).append(float(r[key]))
    out: dict[tuple, dict[int, float]] = {}
    for k, d in acc.items():
        out[k] = {s: float(np.mean(v)) for s, vs in d.items()
                  if (v := [x for x in vs if not np.isnan(x)])}
    return out


def paired(a: dict[int, float], b: dict[int, float]) -> dict[str, float]:
    """Mean of `b − a` over the scenes both have, its bootstrap 95 % interval and the
    Wilcoxon p.

    Examples
    --------
    >>> r = paired({1: 1.0, 2: 1.0, 3: 1.0}, {1: 1.1, 2: 1.2, 3: 1.3})
    >>> round(r["diff"], 3), r["scenes"]
    (0.2, 3)
    """
    seeds = sorted(set(a) & set(b))
    d = np.array([b[s] - a[s] for s in seeds], np.float64)
    lo, hi = bootstrap_ci(d)
    return {"diff": float(np.mean(d)) if d.size else float("nan"), "diff_lo": lo,
            "diff_hi": hi, "p": wilcoxon_p(d), "scenes": len(seeds)}


def summary(rows: Sequence[dict], baseline: str = "raw") -> list[dict]:
    """One row per (perception, risk, λ): per-scene means of `METRICS` averaged over
    scenes, the executed regret's bootstrap interval, the share of drives that arrived,
    and the paired comparison of executed regret with `baseline` at the same setting."""
    means = {m: per_scene(rows, m) for m in METRICS}
    reached = per_scene([{**r, "reached": float(r["reached"])} for r in rows], "reached")
    out = []
    for key, by_seed in means["executed_regret"].items():
        name, risk, lam = key
        v = np.array([by_seed[s] for s in sorted(by_seed)])
        lo, hi = bootstrap_ci(v)
        rec: dict[str, Any] = {"perception": name, "risk": risk, "lam": lam,
                               "scenes": len(v), "executed_regret": float(np.mean(v)),
                               "executed_lo": lo, "executed_hi": hi,
                               "reached": float(np.mean(list(reached[key].values())))}
        for m in METRICS[1:]:
            vals = list(means[m].get(key, {}).values())
            rec[m] = float(np.mean(vals)) if vals else float("nan")
        base = means["executed_regret"].get((baseline, risk, lam))
        if base is not None and name != baseline:
            rec.update({f"vs_raw_{k}": v for k, v in paired(base, by_seed).items()})
        out.append(rec)
    return out


def risk_effect(rows: Sequence[dict]) -> list[dict]:
    """Executed (and planned) regret of every risk-averse setting minus λ = 0 of the
    same perception, paired over scenes: what risk aversion still buys once the robot
    replans."""
    out = []
    for metric in ("executed_regret", "planned_regret"):
        means = per_scene(rows, metric)
        for (name, risk, lam), by_seed in means.items():
            base = means.get((name, DEFAULT_RISK, 0.0))
            if base is None or (risk == DEFAULT_RISK and lam == 0.0):
                continue
            out.append({"metric": metric, "perception": name, "risk": risk, "lam": lam,
                        **paired(base, by_seed)})
    return out


# --------------------------------------------------------------------------- report


def setting_text(risk: str, lam: float | None) -> str:
    """`expected, λ = 1000` or `cvar` for a table."""
    return risk if lam is None else f"{risk}, λ = {lam:g}"


def route_records(rows: Sequence[dict]) -> list[dict]:
    """drive.json's "routes": one record per drive, the issue's fields first."""
    keys = ("seed", "perception", "risk", "lam", "planned_regret", "executed_regret",
            "replans", "backtrack_m", "replan_ms")
    return [{**{k: r[k] for k in keys}, **{k: v for k, v in r.items() if k not in keys}}
            for r in rows]


def default_row(result: dict[str, Any]) -> dict | None:
    """The summary row of what a user gets: the default perception and risk at the
    default λ."""
    return next((r for r in result["summary"] if r["perception"] == DEFAULT_PERCEPTION
                 and r["risk"] == DEFAULT_RISK and r["lam"] == DEFAULT_LAMBDA), None)


def markdown_report(result: dict[str, Any], command: str = "") -> str:
    """The drive evaluation as Markdown: every perception and setting with intervals and
    paired tests against raw, then what risk aversion changes against λ = 0."""
    seeds, cfg = result["seeds"], result["config"]
    parts = [f"Seeds {seeds[0]}–{seeds[-1]} ({len(seeds)} scenes, {cfg['points']} points: "
             f"every ordered pair), {cfg['samples']} MC samples, sensor radius "
             f"{cfg['sensor_radius_m']:g} m, {cfg['size']}² px at the scenes' 0.25 m/px.", ""]
    if command:
        parts += [f"`{command}`", ""]
    head = ["perception", "setting", "executed regret [95% CI]", "planned regret",
            "replans / route", "backtrack m / route", "ms / replan", "arrived",
            "Δ executed vs raw [95% CI]", "Wilcoxon p"]
    body = []
    for r in result["summary"]:
        vs = "–" if "vs_raw_diff" not in r else (
            f"{fmt(r['vs_raw_diff'], 4)} [{fmt(r['vs_raw_diff_lo'], 4)}, "
            f"{fmt(r['vs_raw_diff_hi'], 4)}]")
        body.append([r["perception"], setting_text(r["risk"], r["lam"]),
                     f"{fmt(r['executed_regret'], 4)} [{fmt(r['executed_lo'], 4)}, "
                     f"{fmt(r['executed_hi'], 4)}]", fmt(r["planned_regret"], 4),
                     fmt(r["replans"], 1), fmt(r["backtrack_m"], 1), fmt(r["replan_ms"], 1),
                     f"{100 * r['reached']:.0f} %", vs, _pval(r.get("vs_raw_p"))])
    parts += ["**Driven routes** (per-scene means; regret = true cost over the optimal "
              "true cost, 1 is perfect):", "", markdown_table(head, body), ""]
    eff = [e for e in result["risk_effect"]]
    head2 = ["perception", "setting", "Δ executed regret vs λ = 0 [95% CI]", "p",
             "Δ planned regret vs λ = 0 [95% CI]", "p"]
    pairs: dict[tuple, dict[str, dict]] = {}
    for e in eff:
        pairs.setdefault((e["perception"], e["risk"], e["lam"]), {})[e["metric"]] = e
    body2 = []
    for (name, risk, lam), m in pairs.items():
        cells = [name, setting_text(risk, lam)]
        for metric in ("executed_regret", "planned_regret"):
            e = m.get(metric)
            cells += ["–", "–"] if e is None else [
                f"{fmt(e['diff'], 4)} [{fmt(e['diff_lo'], 4)}, {fmt(e['diff_hi'], 4)}]",
                _pval(e["p"])]
        body2.append(cells)
    parts += ["**Risk aversion once the robot replans** (paired over scenes against the "
              "same perception at λ = 0; negative: risk aversion lowers the cost):", "",
              markdown_table(head2, body2), ""]
    return "\n".join(parts)


def scene_figure(rows: Sequence[dict], seed: int, image: np.ndarray,
                 points: Sequence[tuple[int, int]], kept: dict[tuple, list]) -> np.ndarray:
    """One scene's figure (`viz.drive.scene_drives_figure`): each kept setting's drives
    (each pair once), titled with its mean planned and executed regret on the scene."""
    titles, drives = {}, {}
    for (name, risk, lam), ds in kept.items():
        mine = [r for r in rows if r["seed"] == seed and r["perception"] == name
                and r["risk"] == risk and r["lam"] == lam]
        # the figure's font has no λ
        label = f"{name}, {setting_text(risk, lam).replace('λ = ', 'lambda ')}"
        if mine:
            pr = np.mean([r["planned_regret"] for r in mine])
            er = np.mean([r["executed_regret"] for r in mine])
            label += f": regret planned {pr:.3f}, driven {er:.3f}"
        titles[label] = label
        drives[label] = ds
    return scene_drives_figure(image, points, drives, titles)
