"""Run the three experiments over held-out scenes: one pass per scene, networks run once.

Per scene: render it (`make_scene`), segment the photo once for the automated masks (as the
pipeline does), then one `pipeline.perceive` per (mask, inpainter) that the masking and
inpainting tables need, at `Config.table_samples` MC samples. The pipeline's own
perception (default mask, default pconv) serves both tables; the raw-image perception is
their "none" row. The raw and the inpainted image are segmented once more at
`Config.samples` (the paper's 20) for planning, which reuses these two perceptions for
every λ, α and pair.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from skyroute.datasets.seeds import OUTSIDE_START, TEST, held_out
from skyroute.errors import SkyrouteError
from skyroute.experiments import inpainting, masking, planning
from skyroute.experiments.common import ExperimentModels, pick_points
from skyroute.limits import MAX_SEED
from skyroute.pipeline import Models, mask_pass, perceive, resegment


@dataclass(frozen=True)
class Config:
    """What decides the numbers (all recorded in the report).

    size : scene side in pixels (the city keeps 0.25 m/pixel at every size).
    samples : MC-dropout samples of the segmentations that routes are planned on (the
        paper: 20).
    table_samples : MC samples of the segmentations scored in the masking and inpainting
        tables (the same for every row, so U inside/outside compares like with like; fewer
        than for planning because the tables need a dozen segmentations per scene).
    points : route end points per scene (the paper: 5).
    plan_trees : also plan on the image inpainted with the tree-canopy mask
        (`default+trees`), as `skyroute plan --trees` would.
    """

    size: int = 512
    samples: int = 20
    table_samples: int = 8
    points: int = 5
    plan_trees: bool = True
    lams: tuple[float, ...] = planning.LAMBDAS
    alphas: tuple[float, ...] = planning.ALPHAS

    def to_dict(self) -> dict[str, Any]:
        return {"size": self.size, "samples": self.samples,
                "table_samples": self.table_samples, "points": self.points,
                "plan_trees": self.plan_trees,
                "lams": list(self.lams), "alphas": list(self.alphas)}


@dataclass
class SceneResult:
    """Everything measured on one scene; `figure` holds arrays for the first scene only."""

    seed: int
    masking: list[dict[str, Any]]
    inpainting: list[dict[str, Any]]
    routes: list[dict[str, Any]]
    kernels: dict[str, int]
    seconds: float
    u_stats: dict[str, float] = field(default_factory=dict)
    figure: dict[str, Any] | None = None


@dataclass
class Evaluation:
    """The whole run: per-scene results, the setting and the models used."""

    seeds: list[int]
    config: Config
    scenes: list[SceneResult]
    models: dict[str, dict]
    planning_inpainter: str
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)

    def rows(self, part: str) -> list[dict[str, Any]]:
        """All rows of one experiment ("masking", "inpainting", "routes"), scene by scene."""
        return [r for s in self.scenes for r in getattr(s, part)]


def check_seeds(seeds: Sequence[int]) -> list[int]:
    """Held-out seeds only: the test split, or those reserved for outside evaluation
    (>= 1,000,000). Numbers measured on training or validation scenes would flatter the
    networks."""

    out = [int(s) for s in seeds]
    if not out:
        raise SkyrouteError("need at least one scene")
    bad = [s for s in out if not (held_out(s) and s <= MAX_SEED)]
    if bad:
        raise SkyrouteError(
            f"experiments run on held-out seeds only (test {TEST.start}-{TEST.stop - 1}, "
            f"or reserved {OUTSIDE_START}-{MAX_SEED}); got {bad[0]}")
    return out


def _pipeline_models(models: ExperimentModels, label: str | None):
    inp = models.inpainters.get(label) if label else None
    return Models(segmenter=models.segmenter, inpainter=inp)


def trees_label(label: str) -> str:
    """Image name of the routes planned on the tree-canopy mask's inpainting."""
    return f"{label} + trees"


def _method(label: str) -> str:
    """Pipeline method name of an inpainter label (pconv networks are all method "pconv")."""
    return "pconv" if label.startswith("pconv") else label


def evaluate_scene(scene: Any, models: ExperimentModels, config: Config,
                   *, keep_figure: bool = False) -> SceneResult:
    """All three experiments on one scene (see the module docstring)."""
    t0 = time.perf_counter()
    seed = int(scene.seed)
    image = np.asarray(scene.image)
    seg = models.segmenter
    # The pipeline's first pass, whose labels the automated mask variants are built from.
    pre = mask_pass(seg, image, samples=config.samples, seed=seed)
    masks = masking.mask_variants(pre.labels, scene, pre.mean_probs)
    plan_label = models.planning_inpainter
    n_table = config.table_samples

    def run(mask: np.ndarray | None, label: str):
        if mask is None:
            return perceive(image, inpainter="none", samples=n_table, seed=seed,
                            models=_pipeline_models(models, None))
        return perceive(image, masker=mask, inpainter=_method(label), samples=n_table,
                        seed=seed, models=_pipeline_models(models, label))

    def for_planning(p):
        """The same perception segmented with the planning sample count (the inpainted
        image is the same: same mask, same seed)."""
        return resegment(p, seg, config.samples)

    raw = run(None, "none")
    by_mask = {name: run(m, plan_label) for name, m in masks.items()}

    mask_rows = [{"seed": seed, "mask": "none (no inpainting)",
                  **{k: float("nan") for k in ("recall", "precision", "iou", "road_recall")},
                  "masked_frac": 0.0, **masking.segmentation_scores(raw.prediction.labels,
                                                                    scene)}]
    for name, m in masks.items():
        mask_rows.append({"seed": seed, "mask": name, **masking.mask_scores(m, scene),
                          **masking.segmentation_scores(by_mask[name].prediction.labels, scene)})

    hole = masks["default"]
    fills = {"none": raw}
    for label in (*inpainting.CLASSICAL, *models.inpainters):
        fills[label] = by_mask["default"] if label == plan_label else run(hole, label)
    fill_rows = [{"seed": seed, **inpainting.fill_scores(label, p.inpainted, p.prediction,
                                                          scene, hole)}
                 for label, p in fills.items()]

    points = pick_points(scene, config.points, seed)
    perceptions = {"none": for_planning(raw), plan_label: for_planning(by_mask["default"])}
    if config.plan_trees:
        perceptions[trees_label(plan_label)] = for_planning(by_mask["default+trees"])
    routes = planning.plan_scene(scene, perceptions, points, config.lams, config.alphas,
                                 keep_cells=keep_figure)
    figure = None
    if keep_figure:
        figure = {"scene": scene, "pre_labels": pre.labels, "masks": masks,
                  "by_mask": by_mask, "fills": fills, "points": points,
                  "routes": [dict(r) for r in routes]}
        for r in routes:
            r.pop("cells", None)
    u = np.asarray(perceptions["none"].prediction.uncertainty, dtype=np.float64)
    u_stats = {"mean": float(u.mean()), "p99": float(np.percentile(u, 99)),
               "max": float(u.max())}
    return SceneResult(seed=seed, masking=mask_rows, inpainting=fill_rows, routes=routes,
                       kernels=masking.kernels_used(scene.camera),
                       seconds=time.perf_counter() - t0, u_stats=u_stats, figure=figure)


def run_evaluation(seeds: Sequence[int], models: ExperimentModels, config: Config = Config(),
                   *, progress: bool = False,
                   on_scene: Callable[[SceneResult], None] | None = None) -> Evaluation:
    """Render and evaluate each held-out scene in turn (a tqdm bar when `progress`).

    The first scene keeps its arrays for the report's figures.
    """
    from skyroute.world import make_scene  # lazy: cv2, numba

    seeds = check_seeds(seeds)
    t0 = time.perf_counter()
    bar = None
    if progress:
        bar = tqdm(total=len(seeds), desc="evaluate", unit="scene")
    results = []
    try:
        for i, s in enumerate(seeds):
            scene = make_scene(s, config.size)
            res = evaluate_scene(scene, models, config, keep_figure=i == 0)
            results.append(res)
            if on_scene:
                on_scene(res)
            if bar is not None:
                bar.set_postfix(seed=str(s), s_per_scene=f"{res.seconds:.0f}")
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    notes = []
    if not models.inpainters:
        notes.append(f"no pconv weights were found: the inpainted routes use "
                     f"{models.fallback}, and pconv is missing from the comparison")
    return Evaluation(seeds=seeds, config=config, scenes=results, models=models.cards(),
                      planning_inpainter=models.planning_inpainter,
                      seconds=time.perf_counter() - t0, notes=notes)
