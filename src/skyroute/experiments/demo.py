"""The demo experiment: render one synthetic city, plan between well-spread points on the
amodal, inpainted and raw perceptions of its photo for a few λ, and score every route
against the exact ground truth (true cost, regret, surprise, off-road share).

`run_demo` returns the report's files as bytes; `skyroute demo` writes them.
"""

from __future__ import annotations

import time
from typing import Any

from skyroute.experiments.common import pick_points

DEMO_LAMS = (0.0, 100.0, 1000.0, 10000.0, 100000.0)


def score_routes(results, scene, class_costs=None) -> list[dict]:
    """True cost, regret, surprise and off-road fraction of each route, from the scene's
    ground truth (what a UGV would really drive on)."""
    from skyroute import planning

    true_cost = planning.cost_map(scene.ground_labels, class_costs=class_costs)
    rows = []
    pred_costs: dict[int, Any] = {}
    for r in results:
        key = id(r.perception)
        if key not in pred_costs:
            pred_costs[key] = planning.cost_map(r.prediction.labels, class_costs=class_costs)
        cells = r.path.cells
        rows.append({
            "perception": r.perception.perception, "inpainter": r.perception.inpainter,
            "lam": r.lam,
            "start": list(r.start), "goal": list(r.goal),
            "planned_cost": float(r.path.cost), "length_px": float(r.path.length),
            "true_cost": planning.route_cost(cells, true_cost),
            "regret": planning.regret(cells, true_cost),
            "surprise": planning.surprise(cells, true_cost, pred_costs[key]),
            "offroad": planning.offroad_fraction(cells, scene.ground_labels),
        })
    return rows


DEMO_LABELS = {"amodal": "amodal network (the ground under everything; the default)",
               "inpaint": "inpainted with {fill} (the paper's method)",
               "raw": "raw photo (the paper's baseline)"}


def run_demo(*, seed: int, size: int = 512, points: int = 5, lams=DEMO_LAMS,
             samples: int = 20, inpainter: str = "pconv", progress=None, models=None
             ) -> dict[str, bytes]:
    """Render, plan and score; returns the report's files (index.html, figures, CSV, JSON).

    Routes are planned on three perceptions of the same photo: the amodal network (the
    default), the image inpainted with `inpainter` (the paper) and the raw image (its
    baseline), each named in the rows' "image" ("amodal", the inpainter, "none").
    """
    import itertools

    import numpy as np

    from skyroute.figures import (
        colour_scalar,
        draw_points,
        draw_routes,
        grid_picture,
        overlay_mask,
    )
    from skyroute.io.images import encode_png
    from skyroute.io.routes import to_json
    from skyroute.pipeline import load_models, perceive, plan_routes
    from skyroute.world import make_scene
    from skyroute.world.seeds import split_of

    say = progress or (lambda _m: None)
    times: dict[str, float] = {}
    t = time.perf_counter()
    say(f"rendering synthetic city, seed {seed} ({split_of(seed)} split), {size}x{size}")
    scene = make_scene(seed, size)
    times["render"] = time.perf_counter() - t
    pts = pick_points(scene, points, seed)
    pairs = list(itertools.combinations(pts, 2))
    t = time.perf_counter()
    say("loading models")
    models = models or load_models(inpainter, amodal=True)
    times["load_models"] = time.perf_counter() - t
    modes = {"amodal": ("amodal", None), inpainter: ("inpaint", inpainter), "none": ("raw", None)}
    perceptions = {}
    for name, (mode, fill) in modes.items():
        t = time.perf_counter()
        say(f"perceiving: {DEMO_LABELS[mode].format(fill=fill)}")
        perceptions[name] = perceive(scene.image, perception=mode, inpainter=fill,
                                     samples=samples, seed=seed, camera=scene.camera,
                                     models=models)
        times[f"perceive_{name}"] = time.perf_counter() - t
    t = time.perf_counter()
    say(f"planning {len(pairs)} pairs x {len(lams)} lambda x {len(perceptions)}")
    results = {name: plan_routes(p, pairs, lams) for name, p in perceptions.items()}
    times["plan"] = time.perf_counter() - t
    t = time.perf_counter()
    say("scoring against ground truth and writing the report")
    rows = [{"image": name, **row} for name in perceptions
            for row in score_routes(results[name], scene)]
    times["score"] = time.perf_counter() - t

    files: dict[str, bytes] = {}
    pa, pi, pn = perceptions["amodal"], perceptions[inpainter], perceptions["none"]
    from skyroute.classes import colorize

    u_max = float(max(p.prediction.uncertainty.max() for p in perceptions.values())) or None
    files["scene.png"] = encode_png(grid_picture([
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
        ("end points", draw_points(scene.image, pts)),
        ("segmentation, raw image", colorize(pn.prediction.labels)),
        ("uncertainty: raw | inpainted", np.concatenate(
            [colour_scalar(pn.prediction.uncertainty, 0, u_max)[:, : size // 2],
             colour_scalar(pi.prediction.uncertainty, 0, u_max)[:, size // 2:]], axis=1)),
    ]))
    for name in perceptions:
        tiles = []
        for i, lam in enumerate(lams):
            rs = results[name][i * len(pairs):(i + 1) * len(pairs)]
            picture = draw_routes(scene.image, [r.path.cells for r in rs])
            tiles.append((f"lambda = {lam:g}", picture))
        files[f"routes_{name}.png"] = encode_png(grid_picture(tiles, columns=min(3, len(tiles))))
    images = list(perceptions)
    files["metrics.png"] = _metrics_chart(rows, lams, images)
    files["routes.csv"] = _rows_csv(rows).encode()
    summary = _summarise(rows, lams, images)
    from skyroute.pipeline import DEFAULT_RISK

    doc = {"seed": seed, "inpainter": inpainter, "images": images, "risk": DEFAULT_RISK,
           "labels": {name: DEMO_LABELS[mode].format(fill=fill)
                      for name, (mode, fill) in modes.items()},
           "split": split_of(seed), "size": size, "points": [list(p) for p in pts],
           "lams": list(lams), "samples": samples, "timings_s": times,
           "models": {**pn.models, **pi.models, **pa.models}, "summary": summary,
           "routes": rows}
    files["results.json"] = (to_json(doc, indent=1) + "\n").encode()
    files["index.html"] = _demo_html(doc).encode()
    return files


def _summarise(rows: list[dict], lams, images: list[str]) -> list[dict]:
    import numpy as np

    out = []
    for name in images:
        for lam in lams:
            sel = [r for r in rows if r["image"] == name and r["lam"] == lam]
            if not sel:
                continue
            entry = {"image": name, "lam": lam, "routes": len(sel)}
            for key in ("true_cost", "regret", "surprise", "offroad"):
                v = np.array([r[key] for r in sel], dtype=np.float64)
                entry[f"{key}_mean"] = float(v.mean())
                entry[f"{key}_std"] = float(v.std())
            out.append(entry)
    return out


def _rows_csv(rows: list[dict]) -> str:
    head = ["image", "perception", "inpainter", "lam", "start_row", "start_col", "goal_row",
            "goal_col", "planned_cost", "true_cost", "regret", "surprise", "offroad",
            "length_px"]
    lines = [",".join(head)]
    for r in rows:
        lines.append(",".join(str(v) for v in (
            r["image"], r["perception"], r["inpainter"], r["lam"], *r["start"], *r["goal"],
            f"{r['planned_cost']:.4f}", f"{r['true_cost']:.4f}", f"{r['regret']:.5f}",
            f"{r['surprise']:.5f}", f"{r['offroad']:.4f}", f"{r['length_px']:.3f}")))
    return "\n".join(lines) + "\n"


def _metrics_chart(rows: list[dict], lams, images: list[str]) -> bytes:
    """Mean surprise, regret and off-road share against lambda for each perception."""
    import io

    import numpy as np
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 3.6), dpi=90)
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
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _demo_html(doc: dict) -> str:
    import html

    def f(v, nd=3):
        return html.escape(f"{v:.{nd}f}") if isinstance(v, float) else html.escape(str(v))

    summary_rows = "\n".join(
        f"<tr><td>{html.escape(doc['labels'][s['image']])}</td>"
        f"<td>{s['lam']:g}</td><td>{s['routes']}</td>"
        f"<td>{f(s['true_cost_mean'], 1)} ± {f(s['true_cost_std'], 1)}</td>"
        f"<td>{f(s['regret_mean'], 4)} ± {f(s['regret_std'], 4)}</td>"
        f"<td>{f(s['surprise_mean'], 4)} ± {f(s['surprise_std'], 4)}</td>"
        f"<td>{f(100 * s['offroad_mean'], 1)}%</td></tr>"
        for s in doc["summary"])
    route_rows = "\n".join(
        f"<tr><td>{f(r['image'])}</td><td>{r['lam']:g}</td>"
        f"<td>({r['start'][0]}, {r['start'][1]})</td><td>({r['goal'][0]}, {r['goal'][1]})</td>"
        f"<td>{f(r['planned_cost'], 1)}</td><td>{f(r['true_cost'], 1)}</td>"
        f"<td>{f(r['regret'], 4)}</td><td>{f(r['surprise'], 4)}</td>"
        f"<td>{f(100 * r['offroad'], 1)}%</td></tr>"
        for r in doc["routes"])
    models = ", ".join(
        f"{k}: {html.escape(str(v.get('name') or v.get('file', '?')))}"
        f" (sha256 {html.escape(str(v.get('sha256', '?'))[:12])})"
        for k, v in doc["models"].items())
    timings = ", ".join(f"{k} {v:.1f} s" for k, v in doc["timings_s"].items())
    route_pictures = "\n".join(
        f"<h2>Routes: {html.escape(doc['labels'][name])}</h2>"
        f'<img src="routes_{html.escape(name)}.png" alt="routes: {html.escape(name)}">'
        for name in doc["images"])
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<title>skyroute demo: seed {doc['seed']}</title>
<style>
body {{ font-family: system-ui, sans-serif; max-width: 1400px; margin: 2em auto; padding: 0 1em; }}
table {{ border-collapse: collapse; font-size: 14px; }}
td, th {{ border: 1px solid #ccc; padding: 3px 8px; text-align: right; }}
th {{ background: #f3f3f3; }} img {{ max-width: 100%; }}
</style></head><body>
<h1>skyroute demo</h1>
<p>A synthetic city (seed {doc['seed']}, {html.escape(doc['split'])} split,
{doc['size']}×{doc['size']} pixels) seen by a drone: buildings and trees lean over the roads.
Routes between
{len(doc['points'])} points (all {len(doc['routes']) // (len(doc['images']) * len(doc['lams']))}
pairs), for λ = {', '.join(f'{v:g}' for v in doc['lams'])} (risk measure
{html.escape(doc['risk'])}), planned on {len(doc['images'])} perceptions of the photo:
{html.escape('; '.join(doc['labels'].values()))}; {doc['samples']} MC-dropout samples.
Every route is scored against the exact ground truth under the occluders: <b>true cost</b> (the
route's cost on the
true map), <b>regret</b> (true cost over the best possible route's; 1.0 is optimal),
<b>surprise</b> (the paper's Σ(C_true − C_pred)/length; 0 means the planner's map was right
along the route) and the <b>off-road</b> share of the route.</p>
<p>Models: {models}. Timings: {html.escape(timings)}.</p>
<h2>The scene and the pipeline</h2><img src="scene.png" alt="scene and pipeline stages">
<h2>Surprise, regret and off-road share against λ</h2><img src="metrics.png" alt="metrics">
<table><tr><th>perception</th><th>λ</th><th>routes</th><th>true cost</th><th>regret</th>
<th>surprise</th><th>off-road</th></tr>
{summary_rows}
</table>
{route_pictures}
<h2>Every route</h2>
<p>Also as <a href="routes.csv">routes.csv</a> and <a href="results.json">results.json</a>.</p>
<table><tr><th>image</th><th>λ</th><th>start</th><th>goal</th><th>planned cost</th>
<th>true cost</th><th>regret</th><th>surprise</th><th>off-road</th></tr>
{route_rows}
</table>
<p>Reproduce: <code>skyroute demo --seed {doc['seed']} --size {doc['size']}
--points {len(doc['points'])} --samples {doc['samples']} --inpaint {doc['inpainter']}
--lams {','.join(f'{v:g}' for v in doc['lams'])}</code></p>
</body></html>
"""
