"""Measuring the out-of-domain check (`skyroute evaluate ood`).

Who is flagged: held-out synthetic test scenes (should not be), real aerial validation
photos, and photos that are not aerial at all (should be): scikit-image's bundled sample
images and charts drawn here with matplotlib. None of these fit or tune the check
(`training.ood` uses training and validation seeds only). On the real photos it also measures
how well the uncertainty U finds the pixels whose navigability is predicted wrong (AUROC).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from skyroute.classes import id_of, navigable
from skyroute.datasets.colourmasks import open_colour_dataset
from skyroute.errors import SkyrouteError
from skyroute.io.images import decode_image
from skyroute.perception.metrics import auroc
from skyroute.pipeline import perceive
from skyroute.viz.canvas import new_figure, png_bytes
from skyroute.world import make_scene

#: scikit-image sample images shipped inside the package (nothing is downloaded): natural
#: photos, textures, microscopy, astronomy, text, drawings.
SKIMAGE_SAMPLES = (
    "astronaut", "brick", "camera", "cell", "checkerboard", "chelsea", "clock", "coffee",
    "coins", "colorwheel", "grass", "gravel", "horse", "hubble_deep_field",
    "immunohistochemistry", "logo", "microaneurysms", "moon", "page", "retina", "rocket",
    "shepp_logan_phantom", "text",
)
#: Bundled too, but not looked at while the check was designed (`SKIMAGE_SAMPLES` were:
#: they compared window sizes and layers, docs/perception.md), like every chart.
SKIMAGE_UNSEEN = ("motorcycle left", "motorcycle right", "binary blobs", "faces")
CHARTS = ("line", "bars", "scatter", "pie", "histogram", "heatmap", "text", "table",
          "contour", "boxplot", "area", "polar")
GROUP_SEEN = "not aerial: scikit-image samples (seen in design)"
GROUP_UNSEEN = "not aerial: unseen (more scikit-image, charts)"
def as_uint8_rgb(a: np.ndarray) -> np.ndarray:
    """Any grey/RGB/RGBA, bool/float/int image as `uint8 (H,W,3)`.

    Examples
    --------
    >>> as_uint8_rgb(np.array([[0.0, 1.0]])).tolist()
    [[[0, 0, 0], [255, 255, 255]]]
    """
    a = np.asarray(a)
    if a.dtype == bool:
        a = a.astype(np.uint8) * 255
    elif a.dtype != np.uint8:
        lo, hi = float(a.min()), float(a.max())
        a = (255 * (a.astype(np.float64) - lo) / max(hi - lo, 1e-12)).round().astype(np.uint8)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    return np.ascontiguousarray(a[:, :, :3])


def skimage_samples() -> Iterable[tuple[str, str, np.ndarray]]:
    """`(group, name, image)` for `SKIMAGE_SAMPLES` and `SKIMAGE_UNSEEN` (needs
    scikit-image, the `test` extra).

    Examples
    --------
    >>> group, name, image = next(iter(skimage_samples()))
    >>> name, image.dtype
    ('skimage astronaut', dtype('uint8'))
    """
    try:
        import skimage.data as data  # scikit-image: optional (the test extra)
    except ImportError:
        raise SkyrouteError("evaluate ood needs scikit-image for its sample photos: "
                            "pip install 'skyroute[test]'") from None
    for name in SKIMAGE_SAMPLES:
        yield GROUP_SEEN, f"skimage {name}", as_uint8_rgb(getattr(data, name)())
    left, right, _ = data.stereo_motorcycle()
    faces = data.lfw_subset()[:16]  # 25x25 faces, tiled 4x4 and enlarged to 400x400
    mosaic = np.concatenate([np.concatenate(list(faces[i:i + 4]), axis=1)
                             for i in range(0, 16, 4)], axis=0)
    mosaic = np.kron(mosaic, np.ones((4, 4)))
    for name, image in zip(SKIMAGE_UNSEEN, (left, right, data.binary_blobs(rng=0), mosaic),
                           strict=True):
        yield GROUP_UNSEEN, f"skimage {name}", as_uint8_rgb(image)


def chart(kind: str, seed: int = 0) -> np.ndarray:
    """A chart, table or page of text drawn with matplotlib (640×480 RGB).

    Examples
    --------
    >>> chart("pie").dtype, chart("pie").shape[2]
    (dtype('uint8'), 3)
    """
    rng = np.random.default_rng(seed)
    fig = new_figure(6.4, 4.8, dpi=100)
    ax = fig.subplots()
    x = np.arange(30)
    if kind == "line":
        for i in range(3):
            ax.plot(x, np.cumsum(rng.normal(size=30)) + i, label=f"series {i}")
        ax.legend()
        ax.grid(alpha=0.3)
    elif kind == "bars":
        ax.bar([f"q{i}" for i in range(8)], rng.uniform(1, 10, 8), color="C2")
    elif kind == "scatter":
        ax.scatter(rng.normal(size=200), rng.normal(size=200), c=rng.uniform(size=200), s=12)
    elif kind == "pie":
        ax.pie(rng.uniform(1, 5, 5), labels=list("ABCDE"), autopct="%1.0f%%")
    elif kind == "histogram":
        ax.hist(rng.gamma(2.0, size=2000), bins=40, color="C1")
    elif kind == "heatmap":
        im = ax.imshow(rng.normal(size=(20, 30)).cumsum(0), cmap="magma")
        fig.colorbar(im)
    elif kind == "text":
        ax.axis("off")
        words = "the quick brown fox jumps over the lazy dog while routes wait".split()
        for i in range(22):
            ax.text(0.0, 1 - i / 22, " ".join(rng.choice(words, 9)), fontsize=11,
                    transform=ax.transAxes, va="top")
    elif kind == "table":
        ax.axis("off")
        cells = [[f"{v:.2f}" for v in row] for row in rng.uniform(0, 100, (12, 5))]
        ax.table(cellText=cells, colLabels=list("ABCDE"), loc="center")
    elif kind == "contour":
        gx, gy = np.meshgrid(np.linspace(-3, 3, 80), np.linspace(-2, 2, 60))
        ax.contourf(gx, gy, np.sin(gx * rng.uniform(1, 2)) * np.cos(gy), levels=12)
    elif kind == "boxplot":
        ax.boxplot([rng.normal(i, 1 + i / 3, 100) for i in range(6)])
    elif kind == "area":
        ax.stackplot(x, *rng.uniform(0, 3, (4, 30)).cumsum(axis=1))
    elif kind == "polar":
        ax.remove()
        ax = fig.add_subplot(projection="polar")
        t = np.linspace(0, 2 * np.pi, 200)
        ax.plot(t, 1 + 0.3 * np.sin(5 * t + rng.uniform(0, 3)))
    else:
        raise SkyrouteError(f"unknown chart {kind!r}; known: {', '.join(CHARTS)}")
    ax.set_title(f"{kind} chart")
    return decode_image(png_bytes(fig), name=f"{kind} chart")


def non_aerial() -> Iterable[tuple[str, str, np.ndarray]]:
    """`(group, name, image)` of every photo that is not aerial.

    Examples
    --------
    >>> names = [name for _, name, _ in non_aerial()]
    >>> names[0], names[-1]
    ('skimage astronaut', 'chart polar')
    """
    yield from skimage_samples()
    for i, kind in enumerate(CHARTS):
        yield GROUP_UNSEEN, f"chart {kind}", chart(kind, seed=i)


def real_truth(sets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`(navigable, valid, water)` bool maps of class-set labels (`datasets.colourmasks`):
    a pixel is navigable where every class its label allows is.

    Examples
    --------
    >>> nav, valid, water = real_truth(np.array([1 << id_of("road"), 1 << id_of("water"), 0]))
    >>> nav.tolist(), valid.tolist(), water.tolist()
    ([True, False, False], [True, True, False], [False, True, False])
    """
    nav_bits = sum(1 << int(k) for k in np.flatnonzero(navigable()))
    s = sets.astype(np.int64)
    valid = s != 0
    return valid & ((s & ~nav_bits) == 0), valid, s == (1 << id_of("water"))


def evaluate_ood(*, models, perception: str | None = None, samples: int = 8,
                 test_seeds: Iterable[int] = range(200_000, 200_040),
                 sizes: Iterable[int] = (512,), real: str | Path | None = None,
                 real_tiles: Iterable[int] = (1, 5),
                 not_aerial: Iterable[tuple[str, str, np.ndarray]] | None = None,
                 progress: Callable[[str], None] | None = None) -> dict:
    """Run the pipeline's perception on every group of photos and record its domain check.

    `not_aerial` yields `(group, name, image)`; by default `non_aerial()`.
    Returns `{"rows", "groups", "real", "threshold", "samples", "perception"}`.
    """
    say = progress or (lambda _m: None)
    rows: list[dict] = []

    def run(group: str, name: str, image: np.ndarray):
        seen = perceive(image, perception=perception, samples=samples, seed=0, models=models)
        rows.append({"group": group, "name": name, "perception": seen.perception,
                     **seen.ood.to_dict()})  # the mode that ran ("auto" decides per photo)
        return seen

    test_seeds = list(test_seeds)
    for size in sizes:
        group = f"synthetic test {size}²"
        say(f"{group}: {len(test_seeds)} scenes")
        for seed in test_seeds:
            run(group, f"seed {seed}", make_scene(seed, size).image)
    aur = None
    if real is not None:
        tiles = list(real_tiles)
        group = "real aerial (Dubai tiles " + ",".join(map(str, tiles)) + ")"
        ds = open_colour_dataset(real, "dubai", [f"tile{t}" for t in tiles])
        say(f"{group}: {len(ds)} photos")
        nav = navigable()
        u_plan, u_raw, e_plan, e_raw = [], [], [], []
        inter = union = water_px = water_road = 0
        for i, name in enumerate(ds.names):
            image, sets = ds.load(i)
            road, valid, water = real_truth(sets)
            seen = run(group, name, image)
            raw = models.segmenter.predict(image, samples=samples, seed=0)
            for pred, us, es in ((seen.prediction, u_plan, e_plan), (raw, u_raw, e_raw)):
                wrong = nav[pred.labels] != road
                us.append(pred.uncertainty[valid])
                es.append(wrong[valid])
            pr = nav[seen.prediction.labels]
            inter += int((pr & road & valid).sum())
            union += int(((pr | road) & valid).sum())
            water_px += int(water.sum())
            water_road += int((pr & water).sum())
        aur = {
            "photos": len(ds),
            "auroc_u_planner": auroc(np.concatenate(u_plan), np.concatenate(e_plan)),
            "auroc_u_segmenter": auroc(np.concatenate(u_raw), np.concatenate(e_raw)),
            "error_rate_planner": float(np.concatenate(e_plan).mean()),
            "road_iou_planner": inter / max(union, 1),
            "water_read_as_road": water_road / max(water_px, 1),
        }
    say("photos that are not aerial")
    for group, name, image in (non_aerial() if not_aerial is None else not_aerial):
        run(group, name, image)
    groups: dict[str, dict] = {}
    for r in rows:
        g = groups.setdefault(r["group"], {"photos": 0, "flagged": 0, "feature_flagged": 0,
                                           "scores": []})
        g["photos"] += 1
        g["flagged"] += r["in_domain"] is False
        thr = r["threshold"]
        g["feature_flagged"] += r["ood_score"] is not None and r["ood_score"] > thr
        if r["ood_score"] is not None:
            g["scores"].append(r["ood_score"])
    for g in groups.values():
        s = np.asarray(g.pop("scores"), dtype=np.float64)
        g["share_flagged"] = g["flagged"] / g["photos"]
        g["score_median"] = float(np.median(s)) if s.size else None
        g["score_min"] = float(s.min()) if s.size else None
        g["score_max"] = float(s.max()) if s.size else None
    threshold = next((r["threshold"] for r in rows if r["threshold"] is not None), None)
    return {"rows": rows, "groups": groups, "real": aur, "threshold": threshold,
            "samples": samples, "perception": perception}


def _score_text(score: float | None) -> str:
    """A photo's feature score for the report ("no score" without fitted statistics)."""
    return "no score" if score is None else f"{score:.3f}"


def format_report(result: dict) -> str:
    """The table `skyroute evaluate ood` prints.

    Examples
    --------
    >>> format_report({"threshold": None, "groups": {}, "rows": []}).splitlines()[0]
    'out-of-domain check (no feature statistics: sanity checks only)'
    """
    thr = result["threshold"]
    lines = [f"out-of-domain check (feature threshold {thr:.3f})" if thr is not None else
             "out-of-domain check (no feature statistics: sanity checks only)", "",
             "| photos | n | flagged | by features | score median (min-max) |",
             "|---|---|---|---|---|"]
    for name, g in result["groups"].items():
        score = ("-" if g["score_median"] is None else
                 f"{g['score_median']:.3f} ({g['score_min']:.3f}-{g['score_max']:.3f})")
        lines.append(f"| {name} | {g['photos']} | {100 * g['share_flagged']:.1f} % | "
                     f"{g['feature_flagged']} | {score} |")
    aerial = [g for n, g in result["groups"].items() if n.startswith("not aerial")]
    if aerial:
        n, f = sum(g["photos"] for g in aerial), sum(g["flagged"] for g in aerial)
        lines.append(f"| not aerial, all | {n} | {100 * f / n:.1f} % | | |")
    missed = [r for r in result["rows"] if r["group"].startswith("not aerial")
              and r["in_domain"] is not False]
    if missed:
        lines += ["", "not flagged although not aerial: " + ", ".join(
            f"{r['name']} ({_score_text(r['ood_score'])})" for r in missed)]
    flagged = [r for r in result["rows"] if r["group"].startswith("synthetic")
               and r["in_domain"] is False]
    if flagged:
        lines += ["", "synthetic scenes flagged: " + ", ".join(
            f"{r['group']} {r['name']} ({'; '.join(r['reasons'])})" for r in flagged)]
    real = result.get("real")
    if real:
        lines += ["", f"real aerial photos ({real['photos']}): road IoU "
                  f"{real['road_iou_planner']:.3f}, navigability wrong on "
                  f"{100 * real['error_rate_planner']:.1f} % of pixels, water read as road "
                  f"{100 * real['water_read_as_road']:.1f} %; AUROC of U for those errors: "
                  f"{real['auroc_u_planner']:.3f} (planner's prediction), "
                  f"{real['auroc_u_segmenter']:.3f} (segmenter on the photo)"]
    return "\n".join(lines)
