"""`skyroute demo`: the report's files and its numbers, recomputed from the scene's ground
truth. Networks are the contract-keeping fake (the real ones: test_pipeline_real.py)."""

import csv
import io
import json
import re

import numpy as np
import pytest

import skyroute.pipeline as pipeline
from fakes import FakeSegmenter
from skyroute import planning
from skyroute.classes import navigable
from skyroute.cli import main
from skyroute.experiments.common import pick_points
from skyroute.experiments.demo import run_demo
from skyroute.world import make_scene

SEED = 200_004


@pytest.fixture(scope="module")
def report():
    files = run_demo(seed=SEED, size=128, points=4, lams=[0.0, 500.0], samples=3,
                     inpainter="telea", models=pipeline.Models(segmenter=FakeSegmenter(),
                                                               amodal=FakeSegmenter()))
    return files


def test_report_files(report):
    assert set(report) == {"index.html", "scene.png", "metrics.png", "routes_amodal.png",
                           "routes_telea.png", "routes_none.png", "routes.csv", "results.json"}
    for name in ("scene.png", "metrics.png", "routes_amodal.png", "routes_telea.png",
                 "routes_none.png"):
        assert report[name].startswith(b"\x89PNG")
    page = report["index.html"].decode()
    for img in re.findall(r'src="([^"]+)"', page):
        assert img in report
    # 4 points -> 6 pairs, x 2 lambda x 3 perceptions = 36 routes in the full table
    assert page.count("<tr>") == 1 + 2 * 3 + 1 + 36
    assert f"seed {SEED}" in page
    for key, card in json.loads(report["results.json"])["models"].items():
        assert f"{key}: {card.get('name') or card['file']}" in page  # no "?" for a model


def test_report_numbers_match_ground_truth(report):
    doc = json.loads(report["results.json"])
    assert doc["seed"] == SEED and doc["split"] == "test" and len(doc["routes"]) == 36
    assert doc["images"] == ["amodal", "telea", "none"]
    assert {r["perception"] for r in doc["routes"]} == {"amodal", "inpaint", "raw"}
    scene = make_scene(SEED, 128)
    true_cost = planning.cost_map(scene.ground_labels)
    rows = list(csv.DictReader(io.StringIO(report["routes.csv"].decode())))
    assert len(rows) == 36
    for r in doc["routes"]:
        assert r["regret"] >= 1.0 - 1e-9 and 0.0 <= r["offroad"] <= 1.0
        assert np.isfinite(r["true_cost"]) and r["true_cost"] > 0
    # recompute one route's regret: optimal true cost between its end points
    r = doc["routes"][0]
    best = planning.plan_path(true_cost, r["start"], r["goal"]).cost
    assert r["true_cost"] / best == pytest.approx(r["regret"])
    for s in doc["summary"]:
        sel = [x["surprise"] for x in doc["routes"]
               if x["image"] == s["image"] and x["lam"] == s["lam"]]
        assert s["surprise_mean"] == pytest.approx(np.mean(sel))


def test_points_are_spread_on_visible_road():
    scene = make_scene(SEED, 128)
    pts = pick_points(scene, 5, SEED)
    assert len(set(pts)) == 5
    nav = navigable()
    for r, c in pts:
        assert nav[scene.ground_labels[r, c]] and not scene.occluded[r, c]
    d = min(np.hypot(a[0] - b[0], a[1] - b[1]) for i, a in enumerate(pts) for b in pts[i + 1:])
    assert d > 5
    assert pick_points(scene, 5, SEED) == pts


def test_demo_command(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(pipeline.models, "load_models", lambda inpainter="pconv", **k:
                        pipeline.Models(segmenter=FakeSegmenter(), amodal=FakeSegmenter()))
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--seed", "200000", "--size", "64", "--points", "3",
               "--lams", "0,100", "--samples", "2", "--inpaint", "mean", "--quiet"])
    assert rc == 0
    assert (out / "index.html").exists() and (out / "routes_mean.png").exists()
    assert (out / "routes_amodal.png").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("args, match", [
    (["--seed", "-3"], "--seed"),
    (["--lams", "0,-1"], "lambda"),
    (["--size", "8"], "--size"),
    (["--inpaint", "none"], "compares"),
    (["--points", "1"], "--points"),
])
def test_demo_bad_options(tmp_path, capsys, args, match):
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and match in err[0]
    assert not out.exists()
