"""The pipeline with the real, shipped networks (segmenter and pconv inpainter), end to end
on a small held-out synthetic city. Small image and few MC samples keep it fast."""

import json
import subprocess
import sys

import numpy as np
import pytest

from skyroute.classes import NUM_CLASSES
from skyroute.io.weights import resolve

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SEED, SIZE = 200_004, 128  # a test-split scene with plenty of road at 128²




@pytest.fixture(scope="module")
def scene():
    from skyroute.world import make_scene

    return make_scene(SEED, SIZE)


@pytest.fixture(scope="module")
def models():
    from skyroute.pipeline import load_models

    return load_models("pconv", amodal=True)


def test_plan_route_with_the_real_networks(scene, models):
    from skyroute import planning
    from skyroute.experiments.common import pick_points
    from skyroute.pipeline import plan_route

    a, b = pick_points(scene, 2, SEED)
    r = plan_route(scene.image, a, b, lam=100.0, samples=3, seed=1, camera=scene.camera,
                   perception="inpaint", risk="mean-var", models=models)
    p = r.prediction
    assert p.mean_probs.shape == (NUM_CLASSES, SIZE, SIZE) and p.labels.shape == (SIZE, SIZE)
    assert np.allclose(p.mean_probs.sum(0), 1.0, atol=1e-3)
    assert (p.uncertainty >= 0).all() and p.uncertainty.max() <= 0.25 + 1e-6
    assert r.mask.dtype == bool and r.mask.shape == (SIZE, SIZE)
    assert (r.inpainted[~r.mask] == scene.image[~r.mask]).all()
    expect = planning.cost_map(p.labels, p.uncertainty, lam=100.0)
    assert np.array_equal(r.cost, expect)
    cells = r.path.cells
    assert tuple(cells[0]) == a and tuple(cells[-1]) == b
    assert r.path.cost == pytest.approx(planning.route_cost(cells, r.cost))
    assert {"segment", "cost", "plan"} <= set(r.timings)
    cards = r.perception.models
    assert cards["segmenter"]["sha256"] == models.segmenter.card["sha256"]
    assert cards["inpainter"]["sha256"] == models.inpainter.card["sha256"]
    # same seed, same route
    again = plan_route(scene.image, a, b, lam=100.0, samples=3, seed=1, camera=scene.camera,
                       perception="inpaint", risk="mean-var", models=models)
    assert np.array_equal(again.path.cells, cells)


def test_amodal_network_sees_more_of_the_hidden_ground_than_the_photo(models):
    from skyroute.classes import navigable
    from skyroute.pipeline import perceive
    from skyroute.world import make_scene

    scene = make_scene(200_002, 128)  # 800 px of road hidden under trees and walls

    amodal = perceive(scene.image, perception="amodal", samples=3, seed=0, models=models)
    raw = perceive(scene.image, perception="raw", samples=3, seed=0, models=models)
    assert models.amodal.card["target"] == "ground_labels"
    nav = navigable()
    hidden = scene.hidden_ground
    truth = nav[scene.ground_labels][hidden]

    def road_iou(p):  # of navigable ground, where the camera cannot see it
        said = nav[p.prediction.labels][hidden]
        return (said & truth).sum() / max((said | truth).sum(), 1)

    assert road_iou(amodal) > road_iou(raw) + 0.2, (road_iou(amodal), road_iou(raw))
    # the hidden-ground estimate is where the ground differs from what is seen
    assert np.array_equal(amodal.mask, amodal.prediction.labels != amodal.visible.labels)
    assert (amodal.mask & hidden).sum() > 0.3 * hidden.sum()


def test_real_networks_segment_the_city_sensibly(scene, models):
    from skyroute.classes import navigable
    from skyroute.pipeline import perceive

    p = perceive(scene.image, inpainter="none", samples=3, models=models)
    nav = navigable()
    visible = ~scene.occluded
    agree = (nav[p.prediction.labels] == nav[scene.labels])[visible].mean()
    assert agree > 0.8, f"navigable/not agreement on visible ground only {agree:.2f}"


def test_skyroute_plan_from_the_shell(tmp_path, scene):
    from skyroute.experiments.common import pick_points
    from skyroute.io.images import write_png

    write_png(tmp_path / "city.png", scene.image)
    a, b = pick_points(scene, 2, SEED)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "skyroute.cli", "plan", str(tmp_path / "city.png"),
                        "--start", f"{a[0]},{a[1]}", "--goal", f"{b[0]},{b[1]}", "--samples",
                        "2", "--resolution", "0.25", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert len(list(out.iterdir())) == 7
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["perception"] == "amodal"  # the default
    assert summary["inputs"]["inpainter"] == "none"
    for key, name in (("segmenter", "segmenter-default"), ("amodal", "segmenter-amodal")):
        card = json.loads(resolve(name)[1].read_text())
        assert summary["models"][key]["sha256"] == card["sha256"]
    assert summary["route"]["start"] == list(a) and summary["route"]["goal"] == list(b)


def test_demo_with_the_real_networks(models):
    from skyroute.experiments.demo import run_demo

    files = run_demo(seed=SEED, size=SIZE, points=3, lams=[0.0, 1000.0], samples=2,
                     models=models)
    doc = json.loads(files["results.json"])
    assert len(doc["routes"]) == 3 * 2 * 3  # pairs x lambda x perceptions
    assert all(r["regret"] >= 1.0 - 1e-9 for r in doc["routes"])
    assert "routes_pconv.png" in files and b"<table>" in files["index.html"]
    assert "routes_amodal.png" in files
