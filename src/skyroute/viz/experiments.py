"""The report's figures, drawn with matplotlib's Agg canvas (no pyplot, no global state).

Each function takes arrays or result rows and returns PNG bytes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from skyroute.classes import colorize
from skyroute.viz.canvas import new_figure, png_bytes
from skyroute.viz.pictures import draw_routes, overlay_mask

IMAGE_COLOURS = ("#7f7f7f", "#d62728", "#1f77b4", "#2ca02c")


def _overlay(image: np.ndarray, mask: np.ndarray, colour=(255, 0, 0), alpha=0.55) -> np.ndarray:
    return overlay_mask(image, mask, colour, alpha)


def _panels(rows: Sequence[Sequence[tuple[str, np.ndarray, dict]]], side: float = 2.3
            ) -> bytes:
    """A grid of titled image panels; each entry is (title, array, imshow keywords)."""
    nr = len(rows)
    nc = max(len(r) for r in rows)
    fig = new_figure(side * nc, side * nr + 0.3)
    for i, row in enumerate(rows):
        for j in range(nc):
            ax = fig.add_subplot(nr, nc, i * nc + j + 1)
            ax.set_axis_off()
            if j < len(row):
                title, arr, kw = row[j]
                ax.imshow(arr, interpolation="nearest", **kw)
                ax.set_title(title, fontsize=8)
    fig.tight_layout(pad=0.4)
    return png_bytes(fig, 100)


def stages_figure(image: np.ndarray, stages: dict[str, np.ndarray], hidden: np.ndarray,
                  kernel: int) -> bytes:
    """The paper's Fig. 3: lane markings, buildings, dilated markings, final mask; with the
    input and the true hidden ground beside them for comparison."""
    row = [("input (perspective)", image, {})]
    for name, m in stages.items():
        title = f"{name} ({kernel} px kernel)" if name == "dilated markings" else name
        row.append((title, m, {"cmap": "gray", "vmin": 0, "vmax": 1}))
    row.append(("true hidden ground", hidden, {"cmap": "gray", "vmin": 0, "vmax": 1}))
    return _panels([row], side=2.6)


def mask_comparison_figure(scene: Any, masks: dict[str, np.ndarray], by_mask: dict[str, Any],
                           raw: Any, kernels: dict[str, int]) -> bytes:
    """The paper's Fig. 5 with ground truth: each mask, its inpainting and its segmentation."""
    u_max = max(float(np.max(p.prediction.uncertainty)) for p in [raw, *by_mask.values()])
    ukw = {"cmap": "viridis", "vmin": 0.0, "vmax": u_max or 1.0}
    rows = [[("input", scene.image, {}), ("orthographic", scene.ortho_image, {}),
             ("ground labels", colorize(scene.ground_labels), {}),
             ("segmentation, no inpainting", colorize(raw.prediction.labels), {})]]
    for name, m in masks.items():
        p = by_mask[name]
        k = f", {kernels[name]} px" if name in kernels else ""
        rows.append([(f"mask: {name}{k}", _overlay(scene.image, m), {}),
                     ("inpainted", p.inpainted, {}),
                     ("segmentation", colorize(p.prediction.labels), {}),
                     ("uncertainty U", p.prediction.uncertainty, ukw)])
    return _panels(rows)


def inpainting_figure(scene: Any, hole: np.ndarray, fills: dict[str, Any]) -> bytes:
    """The paper's Fig. 6 with ground truth: each method's fill, segmentation and U."""
    u_max = max(float(np.max(p.prediction.uncertainty)) for p in fills.values())
    ukw = {"cmap": "viridis", "vmin": 0.0, "vmax": u_max or 1.0}
    top, mid, bot = [], [], []
    for name, p in fills.items():
        img = _overlay(scene.image, hole, alpha=0.35) if name == "none" else p.inpainted
        top.append(("input + hole" if name == "none" else name, img, {}))
        mid.append(("segmentation", colorize(p.prediction.labels), {}))
        bot.append(("uncertainty U", p.prediction.uncertainty, ukw))
    top.append(("orthographic truth", scene.ortho_image, {}))
    mid.append(("ground labels", colorize(scene.ground_labels), {}))
    return _panels([top, mid, bot])


def _box_axis(ax, rows: Sequence[dict], risk: str, params: Sequence[float],
              images: Sequence[str], key: str, xlabel: str) -> None:
    width = 0.8 / max(len(images), 1)
    for k, image in enumerate(images):
        data = []
        for p in params:
            v = np.array([r[key] for r in rows
                          if r["risk"] == risk and r["param"] == p and r["image"] == image],
                         dtype=np.float64)
            data.append(v[np.isfinite(v)])
        pos = np.arange(len(params)) + (k - (len(images) - 1) / 2) * width
        colour = IMAGE_COLOURS[k % len(IMAGE_COLOURS)]
        bp = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True,
                        flierprops={"markersize": 2, "markeredgecolor": colour},
                        medianprops={"color": "black"}, manage_ticks=False)
        for box in bp["boxes"]:
            box.set_facecolor(colour)
            box.set_alpha(0.6)
        ax.plot([], [], color=colour, lw=6, alpha=0.6, label=image)
    ax.axhline(0.0, color="black", lw=0.6, ls=":")
    ax.set_xticks(np.arange(len(params)))
    ax.set_xticklabels([f"{p:g}" for p in params])
    ax.set_xlabel(xlabel)
    ax.legend(fontsize=8)


def surprise_figure(rows: Sequence[dict], lams: Sequence[float], alphas: Sequence[float],
                    images: Sequence[str]) -> bytes:
    """The paper's Fig. 8: surprise per λ with and without inpainting (box plots over every
    route of every scene), and the same for CVaR over α."""
    fig = new_figure(12, 4.2)
    ax = fig.add_subplot(1, 2, 1)
    _box_axis(ax, rows, "mean-var", lams, images, "surprise", "λ (cost C + λ·U)")
    ax.set_ylabel("surprise  Σ(C_true − C_pred) / length")
    ax.set_title("mean + λ·variance (Eq. 1)", fontsize=10)
    ax = fig.add_subplot(1, 2, 2)
    _box_axis(ax, rows, "cvar", alphas, images, "surprise", "CVaR tail fraction α")
    ax.set_title("CVaR_α of the class cost", fontsize=10)
    fig.tight_layout()
    return png_bytes(fig, 100)


def metrics_figure(summary: Sequence[dict], lams: Sequence[float], alphas: Sequence[float],
                   images: Sequence[str]) -> bytes:
    """Mean regret, off-road share and true cost against λ (top) and α (bottom)."""
    keys = (("regret", "regret (1 = optimal)"), ("offroad", "off-road share"),
            ("surprise", "surprise"))
    fig = new_figure(12, 6.4)
    for row, (risk, params, xlabel) in enumerate((("mean-var", lams, "λ"),
                                                  ("cvar", alphas, "CVaR α"))):
        for col, (key, label) in enumerate(keys):
            ax = fig.add_subplot(2, 3, row * 3 + col + 1)
            x = np.arange(len(params))
            for k, image in enumerate(images):
                sel = {s["param"]: s for s in summary if s["risk"] == risk and s["image"] == image}
                m = np.array([sel[p][f"{key}_mean"] if p in sel else np.nan for p in params])
                e = np.array([sel[p][f"{key}_sd"] if p in sel else np.nan for p in params])
                colour = IMAGE_COLOURS[k % len(IMAGE_COLOURS)]
                ax.errorbar(x + 0.06 * (k - 0.5), m, yerr=e, color=colour, marker="o",
                            ms=3, capsize=2, lw=1.2, label=image)
            ax.set_xticks(x)
            ax.set_xticklabels([f"{p:g}" for p in params])
            ax.set_xlabel(xlabel)
            ax.set_ylabel(label + " (mean ± sd)")
            if row == 0 and col == 0:
                ax.legend(fontsize=8)
    fig.tight_layout()
    return png_bytes(fig, 100)


def _route_groups(routes: Sequence[np.ndarray], lams: Sequence[float]
                  ) -> list[tuple[np.ndarray, list[float], int]]:
    """Identical routes merged: (cells, the λ values that gave them, index of the first)."""
    groups: dict[bytes, tuple[np.ndarray, list[float], int]] = {}
    for i, (cells, lam) in enumerate(zip(routes, lams, strict=True)):
        key = np.asarray(cells).tobytes()
        if key not in groups:
            groups[key] = (np.asarray(cells), [], i)
        groups[key][1].append(lam)
    return list(groups.values())


def routes_figure(scene: Any, images: dict[str, np.ndarray], routes: dict[str, list],
                  lams: Sequence[float], title: str) -> bytes:
    """One source–goal pair planned for several λ on each image (the paper's λ figure);
    the bottom row shows the same routes on the ground labels (what was really driven).
    λ values that gave the same route share one line; colours run from low to high λ."""
    from matplotlib import colormaps
    from matplotlib.lines import Line2D


    cmap = colormaps["plasma"]
    shade = [tuple(int(255 * c) for c in cmap(0.9 * i / max(len(lams) - 1, 1))[:3])
             for i in range(len(lams))]
    cols = len(images)
    fig = new_figure(4.6 * cols, 9.8)
    for j, (name, img) in enumerate(images.items()):
        groups = _route_groups(routes[name], lams)
        cells = [g[0] for g in groups]
        colours = [shade[g[2]] for g in groups]
        for row, (base, what) in enumerate(((img, "routes for each λ"),
                                            (colorize(scene.ground_labels), "on ground labels"))):
            ax = fig.add_subplot(2, cols, row * cols + j + 1)
            ax.imshow(draw_routes(base, cells, colours))
            ax.set_title(f"{name}: {what}", fontsize=9)
            ax.set_axis_off()
        handles = [Line2D([], [], color=np.array(c) / 255.0, lw=3,
                          label="λ = " + ", ".join(f"{v:g}" for v in g[1]))
                   for c, g in zip(colours, groups, strict=True)]
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.02),
                  fontsize=7, ncol=2, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.97))
    return png_bytes(fig, 100)
