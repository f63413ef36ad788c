"""The findings of an evaluation: sentences computed from the same summaries the tables
show (so they cannot disagree with them), each saying whether the numbers bear out the
paper's claim."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from skyroute.experiments.common import fmt, fmt_pm
from skyroute.experiments.planning import PAPER_LAMBDAS, paired_differences
from skyroute.experiments.stats import wilcoxon_p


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
    masks = {r["mask"]: r for r in mask_sum}
    out = _masking(masks, mask_rows) + _inpainting({r["method"]: r for r in fill_sum})
    none_mv, inp_mv = _sel(plan_sum, "mean-var", "none"), _sel(plan_sum, "mean-var", inpainted)
    common = [lam for lam in lams if lam in none_mv and lam in inp_mv]
    paper = [lam for lam in common if lam in PAPER_LAMBDAS] or common
    if common:
        out += _inpainting_vs_surprise(routes, inpainted, none_mv, inp_mv, paper)
        out.append(_surprise_to_zero(inpainted, none_mv, inp_mv, paper, common))
        out += _tie_break(routes, inpainted, paper)
    out += _other_images(plan_sum, routes, inpainted, none_mv, paper, common)
    return out + _cvar_and_reference(plan_sum, inpainted, inp_mv, common)


def _masking(masks: dict[str, dict], mask_rows: Sequence[dict]) -> list[str]:
    """The masking findings: the paper's larger kernel, what the default mask leaves,
    tree canopy."""
    out: list[str] = []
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
    return out


def _inpainting(fills: dict[str, dict]) -> list[str]:
    """The inpainting findings: accuracy, over-inpainting, uncertainty in the hole."""
    methods = [m for m in fills if m != "none"]
    if not methods:
        return []
    out: list[str] = []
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
    return out


def _inpainting_vs_surprise(routes: Sequence[dict], inpainted: str, none_mv: dict,
                             inp_mv: dict, paper: list[float]) -> list[str]:
    """Whether inpainting lowers surprise, and regret and off-road share, over the
    paper's λ."""
    out: list[str] = []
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
    return out


def _surprise_to_zero(inpainted: str, none_mv: dict, inp_mv: dict, paper: list[float],
                     common: list[float]) -> str:
    """Whether surprise falls to 0 as λ grows, on the raw and the inpainted image."""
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
    return line


def _tie_break(routes: Sequence[dict], inpainted: str, paper: list[float]) -> list[str]:
    """Whether the smallest λ is a tie among equally cheap routes that the next λ breaks."""
    lo = paper[0]
    out: list[str] = []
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

    return out


def _other_images(plan_sum: list[dict], routes: Sequence[dict], inpainted: str,
                  none_mv: dict, paper: list[float], common: list[float]) -> list[str]:
    """Surprise and regret on every other planned image against the raw one."""
    out: list[str] = []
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
    return out


def _cvar_and_reference(plan_sum: list[dict], inpainted: str, inp_mv: dict,
                        common: list[float]) -> list[str]:
    """CVaR against mean + λ·U, and surprise scored against the orthographic view."""
    out: list[str] = []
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
