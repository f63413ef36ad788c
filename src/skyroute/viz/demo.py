"""The demo's figures: the scene and its perceptions, the routes for each λ, and the chart
of surprise, regret and off-road share against λ."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from skyroute.classes import colorize
from skyroute.viz.canvas import new_figure, png_bytes
from skyroute.viz.pictures import (
    colour_scalar,
    draw_points,
    draw_routes,
    grid_picture,
    overlay_mask,
)


def scene_picture(scene: Any, perceptions: Mapping[str, Any], inpainter: str,
                  points: Sequence[tuple[int, int]]) -> np.ndarray:
    """The scene, its truth and every stage of the three perceptions (`"amodal"`,
    `inpainter` and `"none"` in `perceptions`), one RGB picture; U on one shared scale."""
    pa, pi, pn = perceptions["amodal"], perceptions[inpainter], perceptions["none"]
    half = scene.image.shape[1] // 2
    u_max = float(max(p.prediction.uncertainty.max() for p in perceptions.values())) or None
    return grid_picture([
        ("input (perspective photo)", scene.image),
        ("ground truth under everything", colorize(scene.ground_labels)),
        (f"hidden ground ({100 * scene.hidden_ground.mean():.1f}%)",
         overlay_mask(scene.image, scene.hidden_ground, (255, 200, 0))),
        ("amodal: the ground under everything", colorize(pa.prediction.labels)),
        (f"amodal hidden-ground estimate ({100 * pa.mask.mean():.1f}%)",
         overlay_mask(scene.image, pa.mask, (255, 200, 0))),
        ("amodal uncertainty", colour_scalar(pa.prediction.uncertainty, 0, u_max)),
        (f"auto mask ({100 * pi.mask.mean():.1f}%)", overlay_mask(scene.image, pi.mask)),
        (f"inpainted ({inpainter})", pi.inpainted),
        ("segmentation, inpainted", colorize(pi.prediction.labels)),
        ("end points", draw_points(scene.image, points)),
        ("segmentation, raw image", colorize(pn.prediction.labels)),
        ("uncertainty: raw | inpainted", np.concatenate(
            [colour_scalar(pn.prediction.uncertainty, 0, u_max)[:, :half],
             colour_scalar(pi.prediction.uncertainty, 0, u_max)[:, half:]], axis=1)),
    ])


def routes_picture(image: np.ndarray, routes_by_lam: Sequence[Sequence[np.ndarray]],
                   lams: Sequence[float]) -> np.ndarray:
    """One tile per λ with that λ's routes drawn on the photo."""
    tiles = [(f"lambda = {lam:g}", draw_routes(image, list(routes)))
             for lam, routes in zip(lams, routes_by_lam, strict=True)]
    return grid_picture(tiles, columns=min(3, len(tiles)))


def metrics_chart(rows: Sequence[dict], lams: Sequence[float], images: Sequence[str]) -> bytes:
    """Mean surprise, regret and off-road share against λ for each perception (PNG)."""
    fig = new_figure(13, 3.6, dpi=90)
    axes = fig.subplots(1, 3)
    xs = np.arange(len(lams))
    for i, name in enumerate(images):
        for ax, key in zip(axes, ("surprise", "regret", "offroad"), strict=True):
            vals = [[r[key] for r in rows if r["image"] == name and r["lam"] == lam]
                    for lam in lams]
            mean = [np.mean(v) for v in vals]
            std = [np.std(v) for v in vals]
            ax.errorbar(xs + 0.06 * (i - 1), mean, yerr=std, marker="o", capsize=3,
                        label=name if name != "none" else "raw (baseline)", color=f"C{i}")
    for ax, title in zip(axes, ("surprise (0 is no surprise)", "regret (1.0 is optimal)",
                                "off-road fraction of the route"), strict=True):
        ax.set_xticks(xs, [f"{v:g}" for v in lams])
        ax.set_xlabel("lambda")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    return png_bytes(fig)
