"""Summaries, tables, findings and the report (Markdown, HTML, CSV, JSON) of an evaluation.

Everything here is a pure function of the measured rows: the findings text is computed from
the same summaries the tables show, so it cannot disagree with them.
"""

from __future__ import annotations

import csv
import html
import io
import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from skyroute.experiments.common import fmt, fmt_pm, summarize
from skyroute.experiments.planning import PAPER_LAMBDAS, paired_differences

MASK_METRICS = ("recall", "precision", "iou", "road_recall", "masked_frac",
                "seg_road_iou_hidden", "seg_road_recall_hidden", "seg_road_iou_image")
FILL_METRICS = ("psnr", "l1", "road_iou", "false_road", "u_in", "u_out", "u_ratio",
                "hole_frac")
ROUTE_METRICS = ("surprise", "surprise_ortho", "true_cost", "regret", "offroad", "u_mean",
                 "length_px")


# --------------------------------------------------------------------------- summaries


def _group(rows: Sequence[dict], key: str) -> dict[Any, list[dict]]:
    out: dict[Any, list[dict]] = {}
    for r in rows:
        out.setdefault(r[key], []).append(r)
    return out


def summarize_by(rows: Sequence[dict], key: str, metrics: Sequence[str]) -> list[dict]:
    """Mean and sd over scenes of each metric, one row per value of ``key`` (first-seen
    order); ``n`` counts the scenes where the metric is defined (the first metric's)."""
    out = []
    for name, group in _group(rows, key).items():
        row: dict[str, Any] = {key: name, "scenes": len(group)}
        for m in metrics:
            s = summarize(r.get(m) for r in group)
            row[f"{m}_mean"], row[f"{m}_sd"], row[f"{m}_n"] = s["mean"], s["sd"], s["n"]
        out.append(row)
    return out


def planning_summary(routes: Sequence[dict]) -> list[dict]:
    """One row per (risk, parameter, image): mean, sd, median and quartiles over routes."""
    groups: dict[tuple, list[dict]] = {}
    for r in routes:
        groups.setdefault((r["risk"], r["param"], r["image"]), []).append(r)
    out = []
    for (risk, param, image), group in groups.items():
        row: dict[str, Any] = {"risk": risk, "param": param, "image": image,
                               "routes": len(group)}
        for m in ROUTE_METRICS:
            s = summarize(r[m] for r in group)
            row[f"{m}_mean"], row[f"{m}_sd"] = s["mean"], s["sd"]
            if m in ("surprise", "regret"):
                row[f"{m}_median"], row[f"{m}_q1"], row[f"{m}_q3"] = (
                    s["median"], s["q1"], s["q3"])
        row["abs_surprise_mean"] = summarize(abs(r["surprise"]) for r in group)["mean"]
        row["regret_gt_1_share"] = float(np.mean([r["regret"] > 1 + 1e-9 for r in group]))
        out.append(row)
    return out


def wilcoxon_p(diffs: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p-value of paired differences (NaN when all are 0)."""
    d = np.asarray(diffs, dtype=np.float64)
    d = d[np.isfinite(d)]
    if d.size == 0 or not np.any(d != 0):
        return float("nan")
    from scipy.stats import wilcoxon

    try:
        return float(wilcoxon(d, zero_method="wilcox").pvalue)
    except ValueError:
        return float("nan")


# --------------------------------------------------------------------------- findings


def _ok(*values: float) -> bool:
    """All values finite: a comparison of them can be judged."""
    return all(v is not None and math.isfinite(float(v)) for v in values)


UNDEFINED = "cannot be judged here (a score is undefined on these scenes)"


def _ties(routes: Sequence[dict], lam0: float, lam1: float | None
          ) -> tuple[float, float, float] | None:
    """Share of λ1 routes whose class-only cost equals that of the λ0 route for the same
    scene, image and pair, and the mean regret at λ0 and λ1 (None without both λ)."""
    if lam1 is None:
        return None
    base = {(r["seed"], r["image"], r["src"], r["dst"]): r for r in routes
            if r["risk"] == "mean-var" and r["param"] == lam0 and "class_cost" in r}
    same, r0, r1 = [], [], []
    for r in routes:
        k = (r["seed"], r["image"], r["src"], r["dst"])
        if r["risk"] == "mean-var" and r["param"] == lam1 and k in base:
            a, b = base[k]["class_cost"], r["class_cost"]
            same.append(abs(a - b) <= 1e-6 * max(1.0, abs(a)))
            r0.append(base[k]["regret"])
            r1.append(r["regret"])
    if not same:
        return None
    return float(np.mean(same)), float(np.mean(r0)), float(np.mean(r1))


def _set(values: Sequence[float]) -> str:
    return "{" + ", ".join(f"{v:g}" for v in values) + "}"


def _over_lams(rows: dict, lams, key: str) -> float:
    """Mean of one summary column over a set of λ (rows keyed by λ)."""
    return float(np.mean([rows[lam][key] for lam in lams]))


def _signed(v: float) -> str:
    return f"{v:+.3f}" if _ok(v) else "-"


def _p(p: float) -> str:
    """A p-value for text ("p = 0.03", "p < 1e-6"): two significant digits."""
    if not _ok(p):
        return "p: - (all differences are 0)"
    return "p < 1e-6" if p < 1e-6 else f"p = {p:.2g}"


def _sel(summary: Sequence[dict], risk: str, image: str) -> dict[float, dict]:
    return {s["param"]: s for s in summary if s["risk"] == risk and s["image"] == image}


def findings(mask_sum: list[dict], fill_sum: list[dict], plan_sum: list[dict],
             routes: Sequence[dict], *, inpainted: str, lams: Sequence[float],
             alphas: Sequence[float], mask_rows: Sequence[dict] = ()) -> list[str]:
    """The findings text: each sentence states measured numbers and whether they bear out
    the paper's claim (Sec. IV). Returns Markdown paragraphs."""
    out: list[str] = []
    masks = {r["mask"]: r for r in mask_sum}
    fills = {r["method"]: r for r in fill_sum}

    # --- masking: the larger kernel
    small, large = masks.get("paper-121"), masks.get("paper-151")
    if small and large:
        a, b = small["seg_road_iou_hidden_mean"], large["seg_road_iou_hidden_mean"]
        per_scene: dict[int, dict[str, float]] = {}
        for r in mask_rows:
            if r["mask"] in ("paper-121", "paper-151"):
                per_scene.setdefault(r["seed"], {})[r["mask"]] = r["seg_road_iou_hidden"]
        d = np.array([v["paper-151"] - v["paper-121"] for v in per_scene.values()
                      if len(v) == 2], dtype=np.float64)
        p = wilcoxon_p(d) if d.size else float("nan")
        test = f" (paired over {d.size} scenes: Wilcoxon {_p(p)})" if d.size else ""
        if not _ok(a, b):
            verdict = f"so the paper's choice {UNDEFINED}"
        elif d.size and not (_ok(p) and p < 0.05):
            verdict = (f"no clear difference{test}: the paper's preference is not borne out "
                       f"(nor contradicted)")
        else:
            better = b > a
            verdict = (f"so the larger kernel {'was' if better else 'was not'} better here"
                       f"{test} ({'bears out' if better else 'does not bear out'} the "
                       f"paper's choice)")
        out.append(
            f"**Masking: larger kernel.** The paper preferred the 151 kernel. Scaled to the "
            f"camera, it raised the mask's recall of hidden ground from "
            f"{fmt(small['recall_mean'])} to {fmt(large['recall_mean'])} at a precision of "
            f"{fmt(large['precision_mean'])} (vs {fmt(small['precision_mean'])}); after "
            f"inpainting, the segmentation's road IoU inside the hidden ground was "
            f"{fmt(large['seg_road_iou_hidden_mean'])} with the large kernel and "
            f"{fmt(small['seg_road_iou_hidden_mean'])} with the small one, {verdict}.")
    default, true, none = masks.get("default"), masks.get("true"), masks.get(
        "none (no inpainting)")
    if default and true and none:
        out.append(
            f"**Masking: how much is left on the table.** The geometry-derived default mask "
            f"found {fmt(default['recall_mean'])} of the hidden ground (IoU "
            f"{fmt(default['iou_mean'])}, {fmt(default['road_recall_mean'])} of hidden road). "
            f"Road IoU inside the hidden ground: {fmt(none['seg_road_iou_hidden_mean'])} "
            f"without inpainting, {fmt(default['seg_road_iou_hidden_mean'])} with the default "
            f"mask and {fmt(true['seg_road_iou_hidden_mean'])} with the true hidden ground as "
            f"the mask (the ideal manual mask).")
    trees = masks.get("default+trees")
    if default and trees:
        out.append(
            f"**Masking: tree canopy.** Counting canopy as an occluder raised recall of the "
            f"hidden ground from {fmt(default['recall_mean'])} to {fmt(trees['recall_mean'])} "
            f"and hidden-road recall from {fmt(default['road_recall_mean'])} to "
            f"{fmt(trees['road_recall_mean'])}; the paper's building-only mask misses "
            f"roads under trees.")

    # --- inpainting
    methods = [m for m in fills if m != "none"]
    if methods:
        def best(key: str, high: bool = True) -> str:
            vals = {m: fills[m][f"{key}_mean"] for m in methods
                    if math.isfinite(fills[m][f"{key}_mean"])}
            if not vals:
                return "-"
            return (max if high else min)(vals, key=vals.get)

        pconvs = [m for m in methods if m.startswith("pconv")]
        text = (f"**Inpainting: accuracy.** Highest PSNR in the hole: {best('psnr')}; lowest "
                f"L1: {best('l1', False)}; highest road IoU in the hidden part of the hole: "
                f"{best('road_iou')}.")
        if pconvs:
            p_best = max(pconvs, key=lambda m: np.nan_to_num(fills[m]["road_iou_mean"], nan=-1))
            classical = [m for m in methods if not m.startswith("pconv")]
            c_best = max(classical, key=lambda m: np.nan_to_num(fills[m]["road_iou_mean"],
                                                                nan=-1))
            a, b = fills[p_best]["road_iou_mean"], fills[c_best]["road_iou_mean"]
            verdict = ("holds" if a > b else "does not hold") if _ok(a, b) else UNDEFINED
            text += (f" The best network, {p_best}, reached road IoU {fmt(a)} against "
                     f"{fmt(b)} for the best classical method ({c_best}): the paper's claim "
                     f"that the GAN is \"more accurate\" {verdict}.")
        out.append(text)
        if "patch" in fills:
            fr = {m: fills[m]["false_road_mean"] for m in methods}
            worst = max(fr, key=lambda m: np.nan_to_num(fr[m], nan=-1))
            x = fr["patch"]
            verdict = (("holds" if x > 0.5 else "does not hold") if _ok(x) else UNDEFINED)
            text = (f"**Inpainting: over-inpainting.** Share of truly non-navigable hole "
                    f"pixels segmented as navigable: patch {fmt(x)}, "
                    + ", ".join(f"{m} {fmt(fr[m])}" for m in methods if m != "patch")
                    + f" (highest: {worst}). The paper's \"patch-replacement makes most of the "
                    f"building navigable\" {verdict} (the share is "
                    f"{'above' if _ok(x) and x > 0.5 else 'not above'} one half).")
            if "mean" in fr and "none" in fills:
                y, y0 = fr["mean"], fills["none"]["false_road_mean"]
                like = _ok(y, y0) and abs(y - y0) < 0.05
                text += (f" Mean replacement: {fmt(y)}, against {fmt(y0)} for the unfilled "
                         f"image; the paper's \"masked areas identified as obstacles, almost "
                         f"similar to the input\" "
                         + (("holds" if like else "does not hold") if _ok(y, y0) else UNDEFINED)
                         + " (within 0.05 of the unfilled image or not).")
            out.append(text)
        if pconvs:
            p = pconvs[0]
            ratio = fills[p]["u_ratio_mean"]
            u_in, u_out = fills[p]["u_in_mean"], fills[p]["u_out_mean"]
            more = u_in > u_out
            verdict = (f"the network's fill is {'more' if more else 'less'} uncertain inside "
                       f"the mask, which {'bears out' if more else 'does not bear out'} the "
                       f"paper" if _ok(u_in, u_out) else f"the paper's claim {UNDEFINED}")
            line = (f"**Inpainting: uncertainty.** With {p}, mean U inside the hole was "
                    f"{fmt(u_in, 4)} and outside {fmt(u_out, 4)} (ratio {fmt(ratio, 2)}): "
                    f"{verdict}.")
            if "mean" in fills and _ok(fills["mean"]["u_in_mean"], u_in):
                m_in, m_ratio = fills["mean"]["u_in_mean"], fills["mean"]["u_ratio_mean"]
                lower = m_in < u_in
                line += (f" Mean replacement had U inside {fmt(m_in, 4)}, "
                         f"{'lower' if lower else 'not lower'} than the network's "
                         f"({'as' if lower else 'unlike what'} the paper says), and "
                         f"{fmt(m_ratio, 2)} times its own U outside the hole.")
            out.append(line)

    # --- planning: inpainting vs surprise, regret
    none_mv, inp_mv = _sel(plan_sum, "mean-var", "none"), _sel(plan_sum, "mean-var", inpainted)
    common = [lam for lam in lams if lam in none_mv and lam in inp_mv]
    paper = [lam for lam in common if lam in PAPER_LAMBDAS] or common
    if common:
        diffs = paired_differences(routes, "surprise", "none", inpainted)
        pooled = np.concatenate([diffs.get(("mean-var", lam), np.zeros(0)) for lam in paper])
        lower = [lam for lam in paper
                 if inp_mv[lam]["surprise_mean"] < none_mv[lam]["surprise_mean"]]
        d_mean = float(pooled.mean()) if pooled.size else float("nan")
        p = wilcoxon_p(pooled)
        if not _ok(d_mean):
            verdict = f"the paper's claim {UNDEFINED}"
        elif d_mean < 0:
            verdict = ("this bears out the paper's \"slightly lesser surprise, on average\""
                       + ("" if _ok(p) and p < 0.05 else
                          ", though the difference is not significant at the 5 % level"))
        else:
            verdict = "this does not bear out the paper's \"slightly lesser surprise, on average\""
        out.append(
            f"**Planning: does inpainting lower surprise?** Over the paper's λ "
            f"({_set(paper)}), inpainting with {inpainted} changed a route's surprise by "
            f"{_signed(d_mean)} on average (paired by scene, pair and λ over {pooled.size} "
            f"routes; Wilcoxon signed-rank {_p(p)}); the inpainted mean was the lower one "
            f"at {len(lower)} of {len(paper)} λ values. So {verdict}.")
        r_none, r_inp = _over_lams(none_mv, paper, "regret_mean"), _over_lams(
            inp_mv, paper, "regret_mean")
        o_none, o_inp = _over_lams(none_mv, paper, "offroad_mean"), _over_lams(
            inp_mv, paper, "offroad_mean")
        out.append(
            f"**Planning: regret and off-road share.** Mean regret (true cost over the optimal "
            f"true cost; 1 is perfect), averaged over the paper's λ: {fmt(r_none)} raw, "
            f"{fmt(r_inp)} inpainted; share of the route on truly non-navigable ground "
            f"{fmt(o_none)} raw, {fmt(o_inp)} inpainted. Inpainting "
            f"{'lowered' if r_inp < r_none else 'did not lower'} regret.")
        lo, hi, top = paper[0], paper[-1], common[-1]
        parts, verdicts = [], []
        for name, sel in (("raw", none_mv), (inpainted, inp_mv)):
            a, b, c = sel[lo], sel[hi], sel[top]
            verdicts.append(abs(b["surprise_mean"]) < abs(a["surprise_mean"])
                            and b["surprise_sd"] < a["surprise_sd"])
            text = (f"{name}: {fmt_pm(a['surprise_mean'], a['surprise_sd'])} at λ = {lo:g}, "
                    f"{fmt_pm(b['surprise_mean'], b['surprise_sd'])} at λ = {hi:g}")
            if top != hi:
                text += f", {fmt_pm(c['surprise_mean'], c['surprise_sd'])} at λ = {top:g}"
            parts.append(text)
        near = {name: abs(sel[hi]["surprise_mean"]) < 0.05
                for name, sel in (("raw", none_mv), (inpainted, inp_mv))}
        near0 = all(near.values())
        shrink = ("mean and spread both shrink" if all(verdicts)
                  else "mean and spread do not both shrink for both images")
        yes = [n for n, v in near.items() if v]
        no = [n for n, v in near.items() if not v]
        if not no:
            close = "the mean is within 0.05 of zero for both images"
        elif not yes:
            close = "the mean is not within 0.05 of zero for either image"
        else:
            close = f"the mean is within 0.05 of zero for {yes[0]} but not for {no[0]}"
        line = ("**Planning: does surprise fall to 0 as λ grows?** Surprise (mean ± sd) "
                + "; ".join(parts) + f". From λ = {lo:g} to {hi:g} the {shrink}, and at "
                f"λ = {hi:g} {close}: the paper's claim "
                f"{'holds' if all(verdicts) and near0 else 'does not hold'} over its λ range"
                + ("" if all(verdicts) and near0 or not yes else f" (it holds for {yes[0]})")
                + ".")
        if len(paper) > 2:
            first = paper[1]
            drops = [(s[lo]["surprise_mean"] - s[first]["surprise_mean"],
                      s[lo]["surprise_mean"] - s[hi]["surprise_mean"]) for s in (none_mv, inp_mv)]
            share = [a / b for a, b in drops if _ok(a, b) and b > 0]
            if share:
                a, b = f"{100 * min(share):.0f}", f"{100 * max(share):.0f}"
                line += (f" Of the fall from λ = {lo:g} to {hi:g}, {a if a == b else a + '–' + b}"
                         f" % happens between λ = {lo:g} and λ = {first:g}.")
        out.append(line)
        ties = _ties([r for r in routes if r["image"] in ("none", inpainted)], lo,
                     paper[1] if len(paper) > 1 else None)
        if ties is not None:
            share, r0, r1 = ties
            head = (f"**Planning: λ = {lo:g} versus λ = {paper[1]:g}.** On the raw and the "
                    f"inpainted image, {100 * share:.0f} % of the λ = {paper[1]:g} routes "
                    f"cost exactly as little under the class costs alone as the λ = {lo:g} "
                    f"routes (within 1e-6); mean regret {fmt(r0)} at "
                    f"λ = {lo:g} and {fmt(r1)} at λ = {paper[1]:g}. ")
            if share >= 0.5:
                head += (f"So λ = {lo:g} is mostly a tie: the class-cost map has many equally "
                         f"cheap routes and the search returns an arbitrary one; a small λ·U "
                         f"breaks the ties towards confident cells.")
            else:
                head += (f"Most λ = {paper[1]:g} routes are dearer under the class costs: the "
                         f"change is a real trade of class cost against uncertainty.")
            out.append(head)

    others = sorted({r["image"] for r in plan_sum} - {"none", inpainted})
    for other in others:
        sel = _sel(plan_sum, "mean-var", other)
        lam_o = [lam for lam in paper if lam in sel and lam in none_mv] if common else []
        if not lam_o:
            continue
        d = paired_differences(routes, "surprise", "none", other)
        pooled = np.concatenate([d.get(("mean-var", lam), np.zeros(0)) for lam in lam_o])
        reg = _over_lams(sel, lam_o, "regret_mean")
        reg0 = _over_lams(none_mv, lam_o, "regret_mean")
        out.append(
            f"**Planning: {other}.** Planned on the image inpainted with the tree-canopy "
            f"mask, a route's surprise changed by "
            f"{_signed(float(pooled.mean()) if pooled.size else float('nan'))} on average "
            f"against the raw image (Wilcoxon {_p(wilcoxon_p(pooled))}); mean regret over the "
            f"paper's λ {fmt(reg)} against {fmt(reg0)} raw.")
    none_cv, inp_cv = _sel(plan_sum, "cvar", "none"), _sel(plan_sum, "cvar", inpainted)
    if none_cv and inp_cv and common:
        best_mv = min(common, key=lambda lam: inp_mv[lam]["regret_mean"])
        best_cv = min(inp_cv, key=lambda a: inp_cv[a]["regret_mean"])
        out.append(
            f"**Planning: CVaR versus mean + λ·U.** On the inpainted image the lowest mean "
            f"regret was {fmt(inp_mv[best_mv]['regret_mean'])} at λ = {best_mv:g} and "
            f"{fmt(inp_cv[best_cv]['regret_mean'])} for CVaR at α = {best_cv:g} (surprise "
            f"{fmt(inp_mv[best_mv]['surprise_mean'])} and "
            f"{fmt(inp_cv[best_cv]['surprise_mean'])}).")
    ortho = [r for r in plan_sum if r["risk"] == "mean-var" and r["image"] in ("none",
                                                                            inpainted)]
    if ortho:
        s_g = float(np.mean([r["surprise_mean"] for r in ortho]))
        s_o = float(np.mean([r["surprise_ortho_mean"] for r in ortho]))
        out.append(
            f"**Reference view.** Scored against the orthographic labels (the paper's "
            f"reference, where canopies cover roads) instead of the ground labels, mean "
            f"surprise over the mean-var routes on the raw and inpainted images would be "
            f"{fmt(s_o)} instead of {fmt(s_g)}.")
    return out


# --------------------------------------------------------------------------- tables


def csv_text(rows: Sequence[dict], columns: Sequence[str] | None = None) -> str:
    """Rows as CSV (floats with full precision; tuples as ``r c``)."""
    cols = list(columns or (rows[0].keys() if rows else []))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        vals = []
        for c in cols:
            v = r.get(c)
            if isinstance(v, tuple | list):
                v = " ".join(str(int(x)) for x in v)
            elif isinstance(v, float | np.floating):
                v = repr(float(v))
            vals.append("" if v is None else v)
        w.writerow(vals)
    return buf.getvalue()


def markdown_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def html_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    """The same table as HTML."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
                   for row in body)
    return f"<table><tr>{head}</tr>{rows}</table>"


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
    """Per λ (or α): surprise, regret and off-road share (and, with ``true_cost``, the mean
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


def _json_default(v: Any) -> Any:
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, tuple):
        return list(v)
    return str(v)


def _clean(v: Any) -> Any:
    """JSON has no NaN/inf: write them as strings."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if isinstance(v, float | np.floating) and not math.isfinite(float(v)):
        return "nan" if math.isnan(float(v)) else ("inf" if v > 0 else "-inf")
    return v


def build_report(ev: Any, *, command: str = "") -> dict[str, bytes]:
    """Every file of the report, by name: index.html, report.md, figures, CSV, JSON."""
    from skyroute.experiments import figures
    from skyroute.experiments.masking import mask_stages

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
    files["results.json"] = (json.dumps(_clean(doc), indent=1, default=_json_default)
                             + "\n").encode()
    sections = _sections(ev, mask_sum, fill_sum, plan_sum, kernels, text, images, command)
    files["report.md"] = _markdown(sections).encode()
    files["index.html"] = _html(sections).encode()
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


def _parts(section):
    title, paras, tables = section[:3]
    imgs = section[3] if len(section) > 3 else []
    return title, paras, tables, imgs


def _markdown(sections) -> str:
    out = ["# skyroute experiments: the paper's Sec. IV, quantified", ""]
    for sec in sections:
        title, paras, tables, imgs = _parts(sec)
        out += [f"## {title}", ""]
        for p in paras:
            out += [p, ""]
        for h, b in tables:
            out += [markdown_table(h, b), ""]
        for name in imgs:
            out += [f"![{name}]({name})", ""]
    return "\n".join(out)


def _inline_md(text: str) -> str:
    """Markdown bold and code spans to HTML (the findings use only these)."""
    import re

    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", t)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", t)


def _html(sections) -> str:
    body = ["<h1>skyroute experiments: the paper's Sec. IV, quantified</h1>"]
    for sec in sections:
        title, paras, tables, imgs = _parts(sec)
        body.append(f"<h2>{html.escape(title)}</h2>")
        body += [f"<p>{_inline_md(p)}</p>" for p in paras]
        body += [html_table(h, b) for h, b in tables]
        body += [f'<p><img src="{html.escape(n)}" alt="{html.escape(n)}"></p>' for n in imgs]
    style = ("body{font-family:sans-serif;max-width:1300px;margin:auto;padding:1em}"
             "table{border-collapse:collapse;margin:0.5em 0}"
             "td,th{border:1px solid #bbb;padding:2px 6px;font-size:13px}"
             "img{max-width:100%}")
    return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>skyroute experiments"
            f"</title><style>{style}</style></head><body>\n" + "\n".join(body)
            + "\n</body></html>\n")
