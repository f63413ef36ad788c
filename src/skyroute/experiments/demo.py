"""The demo experiment: render one synthetic city, plan between well-spread points on the
amodal, inpainted and raw perceptions of its photo for a few λ, and score every route
against the exact ground truth (true cost, regret, surprise, off-road share).

`run_demo` returns the report's files as bytes; `skyroute demo` writes them.
"""

from __future__ import annotations

import time

import numpy as np

from skyroute import pipeline
from skyroute.datasets.seeds import split_of
from skyroute.experiments.common import pick_points
from skyroute.experiments.planning import plan_scene
from skyroute.io.images import encode_png
from skyroute.io.routes import to_json
from skyroute.io.tables import csv_text
from skyroute.pipeline import DEFAULT_RISK, perceive, risk_cost
from skyroute.viz import demo as viz
from skyroute.viz.report import html_page

DEMO_LAMS = (0.0, 100.0, 1000.0, 10000.0, 100000.0)


DEMO_LABELS = {"amodal": "amodal network (the ground under everything; what the default runs "
                         "on photos like the synthetic city)",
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
    from skyroute.world import make_scene  # lazy: cv2, numba

    say = progress or (lambda _m: None)
    times: dict[str, float] = {}
    t = time.perf_counter()
    say(f"rendering synthetic city, seed {seed} ({split_of(seed)} split), {size}x{size}")
    scene = make_scene(seed, size)
    times["render"] = time.perf_counter() - t
    pts = pick_points(scene, points, seed)
    pairs = len(pts) * (len(pts) - 1) // 2
    t = time.perf_counter()
    say("loading models")
    models = models or pipeline.models.load_models(inpainter, amodal=True)  # looked up when called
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
    say(f"planning {pairs} pairs x {len(lams)} lambda x {len(perceptions)} and scoring them "
        "against the ground truth")
    planned = plan_scene(scene, perceptions, pts, keep_cells=True, ordered=False, maps=lambda p: [
        (DEFAULT_RISK, float(lam), risk_cost(p, lam, DEFAULT_RISK)) for lam in lams])
    rows = [{"image": r["image"], "perception": perceptions[r["image"]].perception,
             "inpainter": perceptions[r["image"]].inpainter, "lam": r["param"],
             "start": list(r["start"]), "goal": list(r["goal"]),
             **{k: r[k] for k in ("planned_cost", "length_px", "true_cost", "regret",
                                  "surprise", "offroad")}} for r in planned]
    times["plan_and_score"] = time.perf_counter() - t

    files: dict[str, bytes] = {"scene.png": encode_png(
        viz.scene_picture(scene, perceptions, inpainter, pts))}
    for name in perceptions:
        by_lam = [[r["cells"] for r in planned if r["image"] == name and r["param"] == lam]
                  for lam in lams]
        files[f"routes_{name}.png"] = encode_png(viz.routes_picture(scene.image, by_lam, lams))
    images = list(perceptions)
    files["metrics.png"] = viz.metrics_chart(rows, lams, images)
    files["routes.csv"] = _rows_csv(rows).encode()
    summary = _summarise(rows, lams, images)

    doc = {"seed": seed, "inpainter": inpainter, "images": images, "risk": DEFAULT_RISK,
           "labels": {name: DEMO_LABELS[mode].format(fill=fill)
                      for name, (mode, fill) in modes.items()},
           "split": split_of(seed), "size": size, "points": [list(p) for p in pts],
           "lams": list(lams), "samples": samples, "timings_s": times,
           "models": {**perceptions["none"].models, **perceptions[inpainter].models,
                      **perceptions["amodal"].models}, "summary": summary,
           "routes": rows}
    files["results.json"] = (to_json(doc, indent=1) + "\n").encode()
    files["index.html"] = html_page(f"skyroute demo: seed {seed}", "skyroute demo",
                                    demo_sections(doc)).encode()
    return files


def _summarise(rows: list[dict], lams, images: list[str]) -> list[dict]:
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


#: routes.csv: its columns, and the format of each number.
CSV_COLUMNS = ("image", "perception", "inpainter", "lam", "start_row", "start_col", "goal_row",
               "goal_col", "planned_cost", "true_cost", "regret", "surprise", "offroad",
               "length_px")
CSV_FORMATS = {"planned_cost": ".4f", "true_cost": ".4f", "regret": ".5f", "surprise": ".5f",
               "offroad": ".4f", "length_px": ".3f", "lam": ""}


def _rows_csv(rows: list[dict]) -> str:
    flat = [{**r, "start_row": r["start"][0], "start_col": r["start"][1],
             "goal_row": r["goal"][0], "goal_col": r["goal"][1]} for r in rows]
    return csv_text(flat, CSV_COLUMNS, CSV_FORMATS)


def demo_sections(doc: dict) -> list[tuple]:
    """The report's sections (`viz.report`) from the demo's results.json document."""
    labels = doc["labels"]
    pairs = len(doc["routes"]) // (len(doc["images"]) * len(doc["lams"]))
    lams = ", ".join(f"{v:g}" for v in doc["lams"])
    intro = (
        f"A synthetic city (seed {doc['seed']}, {doc['split']} split, "
        f"{doc['size']}×{doc['size']} pixels) seen by a drone: buildings and trees lean over "
        f"the roads. Routes between {len(doc['points'])} points (all {pairs} pairs), for "
        f"λ = {lams} (risk measure {doc['risk']}), planned on {len(doc['images'])} "
        f"perceptions of the photo: {'; '.join(labels.values())}; {doc['samples']} "
        "MC-dropout samples. Every route is scored against the exact ground truth under the "
        "occluders: **true cost** (the route's cost on the true map), **regret** (true cost "
        "over the best possible route's; 1.0 is optimal), **surprise** (the paper's "
        "Σ(C_true − C_pred)/length; 0 means the planner's map was right along the route) "
        "and the **off-road** share of the route.")
    models = ", ".join(f"{k}: {v.get('name') or v.get('file', '?')} "
                       f"(sha256 {str(v.get('sha256', '?'))[:12]})"
                       for k, v in doc["models"].items())
    timings = ", ".join(f"{k} {v:.1f} s" for k, v in doc["timings_s"].items())
    summary = (["perception", "λ", "routes", "true cost", "regret", "surprise", "off-road"],
               [[labels[s["image"]], f"{s['lam']:g}", str(s["routes"]),
                 f"{s['true_cost_mean']:.1f} ± {s['true_cost_std']:.1f}",
                 f"{s['regret_mean']:.4f} ± {s['regret_std']:.4f}",
                 f"{s['surprise_mean']:.4f} ± {s['surprise_std']:.4f}",
                 f"{100 * s['offroad_mean']:.1f}%"] for s in doc["summary"]])
    every = (["image", "λ", "start", "goal", "planned cost", "true cost", "regret", "surprise",
              "off-road"],
             [[r["image"], f"{r['lam']:g}", f"({r['start'][0]}, {r['start'][1]})",
               f"({r['goal'][0]}, {r['goal'][1]})", f"{r['planned_cost']:.1f}",
               f"{r['true_cost']:.1f}", f"{r['regret']:.4f}", f"{r['surprise']:.4f}",
               f"{100 * r['offroad']:.1f}%"] for r in doc["routes"]])
    command = (f"skyroute demo --seed {doc['seed']} --size {doc['size']} --points "
               f"{len(doc['points'])} --samples {doc['samples']} --inpaint {doc['inpainter']} "
               f"--lams {','.join(f'{v:g}' for v in doc['lams'])}")
    return [
        ("The scene and the pipeline", [intro, f"Models: {models}. Timings: {timings}."], [],
         ["scene.png"]),
        ("Surprise, regret and off-road share against λ", [], [summary], ["metrics.png"]),
        *((f"Routes: {labels[name]}", [], [], [f"routes_{name}.png"])
          for name in doc["images"]),
        ("Every route", ["Also as routes.csv and results.json."], [every]),
        ("Reproduce", [f"`{command}`"], []),
    ]
