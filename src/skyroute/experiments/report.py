"""The report of an evaluation (Markdown, HTML, CSV, JSON): its tables and sections,
assembled from the statistics (`experiments.stats`), the findings (`experiments.findings`)
and the figures (`viz.experiments`), and rendered by `viz.report`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from skyroute.experiments.common import fmt_pm, summarize
from skyroute.experiments.findings import _sel, findings
from skyroute.experiments.stats import (
    FILL_METRICS,
    MASK_METRICS,
    planning_summary,
    summarize_by,
)
from skyroute.io.routes import to_json
from skyroute.io.tables import csv_text
from skyroute.viz import experiments as figures
from skyroute.viz.report import html_page, markdown_page

REPORT_TITLE = "skyroute experiments: the paper's Sec. IV, quantified"


# --------------------------------------------------------------------------- tables


def masking_table(mask_sum: list[dict], kernels: dict[str, str]) -> tuple[list, list]:
    header = ["mask", "kernel px", "recall", "precision", "IoU", "hidden-road recall",
              "masked share", "seg. road IoU (hidden)", "seg. road IoU (image)"]
    body = [[r["mask"], kernels.get(r["mask"], "-"),
             *(fmt_pm(r[f"{m}_mean"], r[f"{m}_sd"]) for m in
               ("recall", "precision", "iou", "road_recall", "masked_frac",
                "seg_road_iou_hidden", "seg_road_iou_image"))] for r in mask_sum]
    return header, body


def inpainting_table(fill_sum: list[dict]) -> tuple[list, list]:
    header = ["method", "PSNR dB", "L1", "road IoU (hidden hole)", "false road", "U in",
              "U out", "U in/out"]
    body = [[r["method"], fmt_pm(r["psnr_mean"], r["psnr_sd"], 2),
             fmt_pm(r["l1_mean"], r["l1_sd"]), fmt_pm(r["road_iou_mean"], r["road_iou_sd"]),
             fmt_pm(r["false_road_mean"], r["false_road_sd"]),
             fmt_pm(r["u_in_mean"], r["u_in_sd"], 4), fmt_pm(r["u_out_mean"], r["u_out_sd"], 4),
             fmt_pm(r["u_ratio_mean"], r["u_ratio_sd"], 2)] for r in fill_sum]
    return header, body


def headline_table(plan_sum: list[dict], images: Sequence[str], risk: str = "mean-var",
                   *, true_cost: bool = False) -> tuple[list, list]:
    """Per λ (or α): surprise, regret and off-road share (and, with `true_cost`, the mean
    true cost) for each image ("none" = raw), mean ± sd over the routes."""
    sels = [_sel(plan_sum, risk, img) for img in images]
    p = "λ" if risk == "mean-var" else "α"
    metrics = [("surprise", "surprise"), ("regret", "regret"), ("offroad", "off-road")]
    if true_cost:
        metrics.append(("true_cost", "true cost"))
    names = ["raw" if img == "none" else img for img in images]
    header = [p] + [f"{label} {name}" for _, label in metrics for name in names] + ["routes"]
    params = sorted(set().union(*sels), reverse=risk == "cvar")
    body = []
    for param in params:
        row = [f"{param:g}"]
        for key, _ in metrics:
            d = 1 if key == "true_cost" else 3
            for sel in sels:
                s = sel.get(param)
                row.append(fmt_pm(s[f"{key}_mean"], s[f"{key}_sd"], d) if s else "-")
        row.append(str(next(sel[param]["routes"] for sel in sels if param in sel)))
        body.append(row)
    return header, body


# --------------------------------------------------------------------------- the report


def build_report(ev: Any, *, command: str = "") -> dict[str, bytes]:
    """Every file of the report, by name: index.html, report.md, figures, CSV, JSON."""
    from skyroute.experiments.masking import mask_stages  # lazy: cv2

    cfg = ev.config
    inpainted = ev.planning_inpainter
    images = sorted({r["image"] for r in ev.rows("routes")},
                    key=lambda name: (name != "none", name != inpainted, name))
    mask_rows, fill_rows, routes = ev.rows("masking"), ev.rows("inpainting"), ev.rows("routes")
    mask_sum = summarize_by(mask_rows, "mask", MASK_METRICS)
    fill_sum = summarize_by(fill_rows, "method", FILL_METRICS)
    plan_sum = planning_summary(routes)
    kernel_sets: dict[str, set] = {}
    for s in ev.scenes:
        for k, v in s.kernels.items():
            kernel_sets.setdefault(k, set()).add(v)
    kernels = {k: "/".join(str(x) for x in sorted(v)) for k, v in kernel_sets.items()}
    text = findings(mask_sum, fill_sum, plan_sum, routes, inpainted=inpainted,
                    lams=cfg.lams, alphas=cfg.alphas, mask_rows=mask_rows)

    files: dict[str, bytes] = {}
    fig0 = ev.scenes[0].figure
    scene0 = fig0["scene"]
    default_kernel = ev.scenes[0].kernels["default"]
    files["masking_stages.png"] = figures.stages_figure(
        scene0.image, mask_stages(fig0["pre_labels"], default_kernel), scene0.hidden_ground,
        default_kernel)
    files["masking_compare.png"] = figures.mask_comparison_figure(
        scene0, fig0["masks"], fig0["by_mask"], fig0["fills"]["none"], ev.scenes[0].kernels)
    files["inpainting_compare.png"] = figures.inpainting_figure(
        scene0, fig0["masks"]["default"], fig0["fills"])
    files["surprise.png"] = figures.surprise_figure(routes, cfg.lams, cfg.alphas, images)
    files["planning_metrics.png"] = figures.metrics_figure(plan_sum, cfg.lams, cfg.alphas,
                                                           images)
    pair, routes_by_image = pick_figure_pair(fig0["routes"], inpainted, cfg.lams)
    files["routes_lambda.png"] = figures.routes_figure(
        scene0, {"none": scene0.image, inpainted: fig0["by_mask"]["default"].inpainted},
        routes_by_image, cfg.lams,
        f"scene {scene0.seed}, points {pair[0]} → {pair[1]} (mean + λ·U)")

    route_cols = ["seed", "image", "risk", "param", "src", "dst", "start", "goal",
                  "planned_cost", "class_cost", "length_px", "true_cost", "optimal_cost", "regret",
                  "surprise", "surprise_ortho", "offroad", "u_mean"]
    files["routes.csv"] = csv_text(routes, route_cols).encode()
    files["planning.csv"] = csv_text(plan_sum).encode()
    files["masking.csv"] = csv_text(mask_sum).encode()
    files["inpainting.csv"] = csv_text(fill_sum).encode()
    files["masking_scenes.csv"] = csv_text(mask_rows).encode()
    files["inpainting_scenes.csv"] = csv_text(fill_rows).encode()

    doc = {"seeds": ev.seeds, "split": "test", "config": cfg.to_dict(), "command": command,
           "planning_inpainter": inpainted, "models": ev.models, "seconds": ev.seconds,
           "seconds_per_scene": [s.seconds for s in ev.scenes], "kernels": kernels,
           "u_stats": [s.u_stats for s in ev.scenes], "notes": ev.notes, "findings": text,
           "masking": mask_sum, "inpainting": fill_sum,
           "planning": plan_sum}
    files["results.json"] = (to_json(doc, indent=1, default=str) + "\n").encode()
    sections = _sections(ev, mask_sum, fill_sum, plan_sum, kernels, text, images, command)
    files["report.md"] = markdown_page(REPORT_TITLE, sections).encode()
    files["index.html"] = html_page("skyroute experiments", REPORT_TITLE, sections).encode()
    return files


def pick_figure_pair(routes: Sequence[dict], inpainted: str, lams: Sequence[float]
                     ) -> tuple[tuple, dict[str, list]]:
    """The ordered pair whose inpainted-image route changes most across λ (ties: the
    longest), and its routes per image in λ order, for the routes-for-several-λ figure."""
    by_pair: dict[tuple, dict[str, dict[float, Any]]] = {}
    for r in routes:
        if r["risk"] != "mean-var":
            continue
        by_pair.setdefault((r["src"], r["dst"]), {}).setdefault(r["image"], {})[r["param"]] = r

    def score(key):
        rs = by_pair[key].get(inpainted, {})
        distinct = {np.asarray(x["cells"]).tobytes() for x in rs.values()}
        longest = max((x["optimal_cost"] for x in rs.values()), default=0.0)
        return len(distinct), longest

    key = max(by_pair, key=score)
    first = next(iter(by_pair[key].values()))[lams[0]]
    out = {img: [by_pair[key][img][lam]["cells"] for lam in lams] for img in by_pair[key]}
    return (tuple(first["start"]), tuple(first["goal"])), out


def _sections(ev, mask_sum, fill_sum, plan_sum, kernels, text, images, command):
    cfg = ev.config
    inpainted = ev.planning_inpainter
    s0, s1 = ev.seeds[0], ev.seeds[-1]
    seeds = f"{s0}–{s1}" if ev.seeds == list(range(s0, s1 + 1)) else ", ".join(map(str, ev.seeds))
    n_routes = len(ev.rows("routes"))
    intro = (
        f"{len(ev.seeds)} held-out test scenes (seeds {seeds}), {cfg.size}×{cfg.size} px at "
        f"0.25 m/px, {cfg.samples} MC-dropout samples for the segmentations routes are planned "
        f"on and {cfg.table_samples} for those scored in the masking and inpainting tables, "
        f"{cfg.points} points "
        f"per scene (all {cfg.points * (cfg.points - 1)} ordered pairs), λ ∈ "
        f"{{{', '.join(f'{v:g}' for v in cfg.lams)}}}, CVaR α ∈ "
        f"{{{', '.join(f'{v:g}' for v in cfg.alphas)}}}; {n_routes} routes in all. "
        f"Inpainted routes use the automated mask and {inpainted}. Ground truth: the scene's "
        f"ground labels (what lies under every occluder). Mean ± sd over scenes (masking, "
        f"inpainting) or routes (planning). {ev.seconds:.0f} s in all.")
    cards = "; ".join(f"{k}: {v.get('sha256', '?')[:12]}" for k, v in ev.models.items())
    u = {k: summarize(s.u_stats.get(k) for s in ev.scenes)["mean"] for k in ("mean", "p99",
                                                                           "max")}
    intro += (f" Uncertainty U of the raw segmentation, averaged over scenes: mean "
              f"{u['mean']:.2g}, 99th percentile {u['p99']:.2g}, maximum {u['max']:.2g} "
              f"(λ·U competes with the class-cost gap of 9 only when λ·U is of order 1).")
    meta = [intro, f"Command: `{command}`" if command else "", f"Models (sha256): {cards}"]
    meta += [f"Note: {n}" for n in ev.notes]
    kern = (f"Kernels (pixels): the paper's 121 and 151 scaled to the camera at a reference "
            f"0.25 m/px ({kernels.get('paper-121', '-')} and {kernels.get('paper-151', '-')}); "
            f"the geometry-derived default (`MARKING_REACH_M` from the camera) is "
            f"{kernels.get('default', '-')}.")
    return [
        ("Setting", [p for p in meta if p], []),
        ("Headline: planning with and without inpainting (mean + λ·U)",
         [], [headline_table(plan_sum, images)], ["surprise.png"]),
        ("Findings", text, []),
        ("1. Masking", [kern, "Recall, precision and IoU against the true hidden ground; "
                              "segmentation road IoU after inpainting with the planning "
                              "inpainter."],
         [masking_table(mask_sum, kernels)], ["masking_stages.png", "masking_compare.png"]),
        ("2. Inpainting", ["All methods fill the default automated mask; scores inside the "
                           "part of the hole whose ground is really hidden."],
         [inpainting_table(fill_sum)], ["inpainting_compare.png"]),
        ("3. Planning", ["Mean + λ·U (top table) and CVaR (bottom table); every route is "
                         "listed in routes.csv."],
         [headline_table(plan_sum, images, true_cost=True),
          headline_table(plan_sum, images, "cvar", true_cost=True)],
         ["planning_metrics.png", "routes_lambda.png"]),
        ("Files", ["Tables as CSV: masking.csv, inpainting.csv, planning.csv, routes.csv, "
                   "masking_scenes.csv, inpainting_scenes.csv; everything in results.json."],
         []),
    ]
