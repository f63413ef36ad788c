"""`skyroute evaluate` (the paper's experiments): the report's files and numbers, checked
against the scenes' ground truth and recomputed independently.

The networks here are a colour-nearest-mean segmenter with seeded MC noise (keeps the
perception contract, so masks, uncertainty and routes are real) and an untrained pconv
network; the shipped networks run in tests/test_experiments_real.py.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from dataclasses import dataclass

import numpy as np
import pytest

from fakes import ColourSegmenter
from skyroute import planning
from skyroute.classes import NUM_CLASSES, default_costs, id_of, navigable
from skyroute.cli import main
from skyroute.errors import SkyrouteError
from skyroute.experiments import masking, report
from skyroute.experiments import planning as xplan
from skyroute.experiments.common import ExperimentModels, summarize
from skyroute.experiments.run import Config, check_seeds
from skyroute.perception.prediction import Prediction  # the real result type
from skyroute.world import make_scene

SIZE = 96
SEEDS = (200_000, 200_001)
LAMS = (0.0, 5.0, 50.0)
SAMPLES = 3


@pytest.fixture(scope="module")
def models():
    from skyroute.occlusion.inpainter import Inpainter
    from skyroute.occlusion.pconv import build

    seg = ColourSegmenter(make_scene(0, 192))  # fitted on a training seed
    return ExperimentModels(segmenter=seg,
                            inpainters={"pconv (test)": Inpainter.from_module(build())})


@pytest.fixture(scope="module")
def out(tmp_path_factory, models):
    """The quick CLI run, with the test networks in place of the shipped ones."""
    import skyroute.cli.experiments as cli_experiments

    d = tmp_path_factory.mktemp("eval") / "report"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cli_experiments, "load_experiment_models", lambda threads=None: models)
        code = main(["evaluate", "--quick", "--seed", str(SEEDS[0]), "--size", str(SIZE),
                     "--samples", str(SAMPLES), "--table-samples", "2",
                     "--lams", ",".join(map(str, LAMS)),
                     "--threads", "1", "--quiet", "--out", str(d)])
    assert code == 0
    return d


def _csv(path):
    return list(csv.DictReader(io.StringIO(path.read_text())))


def test_report_files_exist_and_link(out):
    names = {p.name for p in out.iterdir()}
    pngs = {"masking_stages.png", "masking_compare.png", "inpainting_compare.png",
            "surprise.png", "planning_metrics.png", "routes_lambda.png"}
    tables = {"masking.csv", "inpainting.csv", "planning.csv", "routes.csv",
              "masking_scenes.csv", "inpainting_scenes.csv"}
    assert names == pngs | tables | {"index.html", "report.md", "results.json"}
    for n in pngs:
        assert (out / n).read_bytes().startswith(b"\x89PNG")
    page = (out / "index.html").read_text()
    md = (out / "report.md").read_text()
    for img in re.findall(r'src="([^"]+)"', page) + re.findall(r"\]\(([^)]+)\)", md):
        assert (out / img).is_file()
    for text in (page, md):
        assert f"{SEEDS[0]}–{SEEDS[1]}" in text and "Findings" in text
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # staging removed
    doc = json.loads((out / "results.json").read_text())
    assert doc["seeds"] == list(SEEDS) and doc["split"] == "test"
    assert doc["config"]["lams"] == list(LAMS) and doc["config"]["samples"] == SAMPLES
    assert doc["config"]["table_samples"] == 2
    assert "--seed 200000" in doc["command"]


def test_routes_table_is_complete_and_valid(out):
    rows = _csv(out / "routes.csv")
    params = len(LAMS) + len(xplan.ALPHAS)
    assert len(rows) == len(SEEDS) * 3 * params * 20  # scenes × images × params × pairs
    assert {r["image"] for r in rows} == {"none", "pconv (test)", "pconv (test) + trees"}
    for r in rows:
        regret, off = float(r["regret"]), float(r["offroad"])
        assert regret >= 1.0 - 1e-9 and 0.0 <= off <= 1.0
        assert float(r["true_cost"]) == pytest.approx(regret * float(r["optimal_cost"]))
        assert r["start"] != r["goal"]
        # surprise is bounded by the class costs (1 and 10) times cells per unit length
        assert abs(float(r["surprise"])) <= 9.0 * 2.0 + 1e-9


def test_one_route_recomputed_independently(out, models):
    """Re-run the raw-image perception, plan one route, and compute surprise and regret by
    hand: the CSV's numbers must be exactly these."""
    from skyroute.pipeline import Models, perceive

    rows = [r for r in _csv(out / "routes.csv")
            if r["image"] == "none" and r["risk"] == "mean-var" and float(r["param"]) == 5.0
            and int(r["seed"]) == SEEDS[1]]
    row = rows[7]
    scene = make_scene(SEEDS[1], SIZE)
    p = perceive(scene.image, inpainter="none", samples=SAMPLES, seed=SEEDS[1],
                 models=Models(segmenter=models.segmenter)).prediction
    costs = np.where(navigable(), 1.0, 10.0)
    c_pred = costs[p.labels]
    c_true = costs[scene.ground_labels]
    start = tuple(int(v) for v in row["start"].split())
    goal = tuple(int(v) for v in row["goal"].split())
    cells = planning.plan_path(c_pred + 5.0 * p.uncertainty.astype(np.float64), start,
                               goal).cells
    steps = np.abs(np.diff(cells, axis=0)).sum(axis=1)
    length = np.count_nonzero(steps == 1) + math.sqrt(2) * np.count_nonzero(steps == 2)
    surprise = (c_true[cells[:, 0], cells[:, 1]] - c_pred[cells[:, 0], cells[:, 1]]).sum() \
        / length
    assert float(row["surprise"]) == pytest.approx(surprise, abs=1e-9)
    assert float(row["length_px"]) == pytest.approx(length)
    assert float(row["regret"]) == pytest.approx(planning.regret(cells, c_true))
    off = np.mean(~navigable()[scene.ground_labels[cells[:, 0], cells[:, 1]]])
    assert float(row["offroad"]) == pytest.approx(off)


def test_planning_summary_matches_routes(out):
    rows = _csv(out / "routes.csv")
    summary = _csv(out / "planning.csv")
    assert len(summary) == 3 * (len(LAMS) + len(xplan.ALPHAS))
    for s in summary:
        sel = [float(r["surprise"]) for r in rows if r["image"] == s["image"]
               and r["risk"] == s["risk"] and float(r["param"]) == float(s["param"])]
        assert int(s["routes"]) == len(sel) == len(SEEDS) * 20
        assert float(s["surprise_mean"]) == pytest.approx(np.mean(sel))
        assert float(s["surprise_sd"]) == pytest.approx(np.std(sel, ddof=1))
        assert float(s["regret_mean"]) >= 1.0 - 1e-9


def test_masking_scores(out):
    rows = _csv(out / "masking_scenes.csv")
    by = {(int(r["seed"]), r["mask"]): r for r in rows}
    for seed in SEEDS:
        true = by[(seed, "true")]
        assert float(true["recall"]) == float(true["precision"]) == float(true["iou"]) == 1.0
        # a larger kernel masks a superset, so its recall cannot be lower; trees add pixels
        small, large = by[(seed, "paper-121")], by[(seed, "paper-151")]
        assert float(large["recall"]) >= float(small["recall"])
        assert float(large["masked_frac"]) >= float(small["masked_frac"])
        assert float(by[(seed, "default+trees")]["masked_frac"]) >= \
            float(by[(seed, "default")]["masked_frac"])
        for r in (v for k, v in by.items() if k[0] == seed):
            for key in ("recall", "precision", "iou", "road_recall", "seg_road_iou_hidden",
                        "seg_road_iou_image"):
                if r[key] not in ("", "nan"):
                    assert 0.0 <= float(r[key]) <= 1.0
    assert any(float(by[(s, "default")]["masked_frac"]) > 0 for s in SEEDS)
    summary = {r["mask"]: r for r in _csv(out / "masking.csv")}
    vals = [float(by[(s, "paper-151")]["recall"]) for s in SEEDS]
    assert float(summary["paper-151"]["recall_mean"]) == pytest.approx(np.mean(vals))


def test_inpainting_scores(out):
    rows = _csv(out / "inpainting_scenes.csv")
    methods = {r["method"] for r in rows}
    assert methods == {"none", "mean", "patch", "navier-stokes", "telea", "pconv (test)"}
    for r in rows:
        if r["u_in"] not in ("", "nan"):
            assert float(r["u_ratio"]) == pytest.approx(float(r["u_in"]) / float(r["u_out"]))
            assert 0 <= float(r["u_in"]) <= 0.25 and 0 <= float(r["u_out"]) <= 0.25
        if r["psnr"] not in ("", "nan"):
            assert float(r["psnr"]) > 0 and 0 <= float(r["l1"]) <= 1
    # every method fills the same hole
    assert len({(r["seed"], r["hole_frac"]) for r in rows}) == len(SEEDS)


def test_mask_stages_and_scores_by_hand():
    lab = np.full((40, 40), id_of("vegetation"), np.uint8)
    lab[20, 5:35] = id_of("lane_marking")
    lab[10:30, 30:38] = id_of("building")
    stages = masking.mask_stages(lab, 5)
    # markings at cols 5-29 (the building covers 30-34): dilated to rows 18-22, cols 3-31
    assert stages["dilated markings"].sum() == 5 * 29
    assert np.array_equal(stages["final mask"], stages["dilated markings"] & stages["buildings"])

    @dataclass
    class S:
        occluded: np.ndarray
        ground_labels: np.ndarray

    ground = np.full((10, 10), id_of("road"), np.uint8)
    occ = np.zeros((10, 10), bool)
    occ[:, :4] = True  # 40 hidden pixels
    mask = np.zeros((10, 10), bool)
    mask[:, 2:6] = True  # 40 masked, 20 of them hidden
    sc = masking.mask_scores(mask, S(occ, ground))
    assert sc["recall"] == 0.5 and sc["precision"] == 0.5
    assert sc["iou"] == pytest.approx(20 / 60) and sc["road_recall"] == 0.5


def test_paper_kernel_scales_with_ground_distance():
    @dataclass
    class Cam:
        metres_per_pixel: float

    assert masking.paper_kernel(121, Cam(0.25)) == 121
    assert masking.paper_kernel(151, Cam(0.25)) == 151
    assert masking.paper_kernel(121, Cam(0.5)) == 61  # twice as high: half the pixels
    for gsd in (0.1, 0.3, 0.77, 2.0):
        assert masking.paper_kernel(151, Cam(gsd)) % 2 == 1
        assert abs(masking.paper_kernel(151, Cam(gsd)) - 151 * 0.25 / gsd) <= 1.0


def test_cvar_map_equals_the_pipelines_over_samples():
    """The experiment's CVaR map (from the mean probabilities) is the pipeline's CVaR of the
    n samples."""
    from skyroute.pipeline import PerceptionResult

    rng = np.random.default_rng(3)
    logits = rng.normal(size=(6, NUM_CLASSES, 12, 12))
    sp = (np.exp(logits) / np.exp(logits).sum(1, keepdims=True)).astype(np.float32)
    mean = sp.mean(0)
    pred = Prediction(mean, mean.argmax(0).astype(np.uint8),
                       sp.var(0).mean(0).astype(np.float32), mean[0], mean[0], sp)
    per = PerceptionResult(image=np.zeros((12, 12, 3), np.uint8), mask=np.zeros((12, 12), bool),
                     inpainted=np.zeros((12, 12, 3), np.uint8), prediction=pred,
                     masker="none", inpainter="none", samples=6, seed=0, timings={})
    maps = xplan.risk_maps(per, [2.0], [0.5, 0.1])
    assert [(risk, p) for risk, p, _ in maps] == [("mean-var", 2.0), ("cvar", 0.5), ("cvar", 0.1)]
    # Eq. 1 by hand: the class table's cost of the arg-max label plus λ·U
    eq1 = default_costs()[pred.labels] + 2.0 * pred.uncertainty.astype(np.float64)
    np.testing.assert_allclose(maps[0][2], eq1, rtol=1e-6)
    for (_, _, cost), alpha in zip(maps[1:], (0.5, 0.1), strict=True):
        # the CVaR of the n samples themselves, which the map never sees
        np.testing.assert_allclose(cost, planning.cvar_cost(sp, alpha=alpha), rtol=1e-5)


def test_paired_differences_and_summary():
    rows = [{"seed": 1, "src": 0, "dst": 1, "risk": "mean-var", "param": 0.0, "image": img,
             "surprise": v} for img, v in (("none", 0.5), ("x", 0.2))]
    d = xplan.paired_differences(rows, "surprise", "none", "x")
    assert d[("mean-var", 0.0)] == pytest.approx([-0.3])
    s = summarize([1.0, 2.0, float("nan"), None, 3.0])
    assert s["n"] == 3 and s["n_missing"] == 2 and s["mean"] == 2.0 and s["sd"] == 1.0


def _routes(surprise: dict[tuple[str, float], list[float]]) -> list[dict]:
    """Synthetic route rows: the given surprises per (image, λ), other metrics fixed."""
    rows = []
    for (image, lam), values in surprise.items():
        for k, v in enumerate(values):
            rows.append({"seed": 200_000, "src": k, "dst": k + 1, "risk": "mean-var",
                         "param": lam, "image": image, "surprise": v, "surprise_ortho": v,
                         "true_cost": 10.0, "regret": 1.5, "offroad": 0.1, "u_mean": 0.0,
                         "length_px": 10.0})
    return rows


def test_findings_follow_the_numbers():
    """The verdicts flip when the numbers do: they are computed, not written in."""
    kw = {"inpainted": "p", "lams": (0.0, 1.0, 50.0), "alphas": ()}
    good = _routes({("none", 0.0): [2.0, -1.0, 1.5, 0.5], ("p", 0.0): [1.0, -1.2, 1.0, 0.2],
                    ("none", 1.0): [0.5, 0.1, 0.3, 0.2], ("p", 1.0): [0.4, 0.0, 0.2, 0.1],
                    ("none", 50.0): [0.02, 0.0, 0.01, 0.03], ("p", 50.0): [0.0, 0.0, 0.01,
                                                                           -0.01]})
    bad = [dict(r, image={"none": "p", "p": "none"}[r["image"]]) for r in good]  # swapped
    for r in bad:
        if r["param"] == 50.0:
            r["surprise"] = 3.0 * (r["src"] + 1)
    g = " ".join(report.findings([], [], report.planning_summary(good), good, **kw))
    b = " ".join(report.findings([], [], report.planning_summary(bad), bad, **kw))
    diff = np.mean([-1.0, -0.2, -0.5, -0.3, -0.1, -0.1, -0.1, -0.1, -0.02, 0.0, 0.0, -0.04])
    assert f"{diff:+.3f}" in g  # the measured mean difference, computed from the rows
    # every verdict flips with the numbers (the wording is free; the negation is not)
    assert "does not" not in g and "does not bear out" in b and "does not hold" in b


def test_seeds_reserved_for_outside_evaluation_are_accepted(tmp_path, capsys):
    """`evaluate --seed 1000001` passes the seed check (and stops only at the next one, an
    output path that is a file, before any scene is rendered)."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    for seed, match in (("999999", "held-out seeds only"),
                        ("1000001", "output path exists and is not a folder")):
        code = main(["evaluate", "--scenes", "2", "--seed", seed, "--out", str(blocker)])
        assert code == 2 and match in capsys.readouterr().err


def test_bad_seeds_and_out_are_errors(tmp_path, capsys):
    with pytest.raises(SkyrouteError, match="held-out seeds only"):
        check_seeds([5])
    with pytest.raises(SkyrouteError, match="held-out seeds only"):
        check_seeds([999_999])  # between the test split and the reserved seeds
    assert check_seeds([1_000_001, 200_000]) == [1_000_001, 200_000]  # reserved ones too
    target = tmp_path / "r"
    assert main(["evaluate", "--seed", "100000", "--scenes", "1", "--out", str(target)]) == 2
    assert "held-out seeds only" in capsys.readouterr().err
    assert not target.exists()
    assert main(["evaluate"]) == 2
    assert main(["evaluate", "--quick", "--size", "8", "--out", str(target)]) == 2
    assert not target.exists()


@pytest.mark.parametrize("part", ["inpaint", "mask", "segment"])
def test_other_evaluate_parts_reach_their_own_handlers(tmp_path, capsys, part):
    """`evaluate PART` runs that part (each reads its --data folder), not the experiments
    (which render their scenes and need no --data)."""
    missing = tmp_path / "no-dataset"
    assert main(["evaluate", part, "--data", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err == f"skyroute: error: dataset folder not found: {missing}\n"


def test_without_pconv_weights_the_routes_use_telea(models):
    from skyroute.experiments.run import evaluate_scene

    bare = ExperimentModels(segmenter=models.segmenter)
    res = evaluate_scene(make_scene(SEEDS[0], 64), bare,
                         Config(size=64, samples=2, table_samples=2, lams=(0.0,), alphas=(1.0,),
                                plan_trees=False))
    assert {r["image"] for r in res.routes} == {"none", "telea"}
    assert [r["method"] for r in res.inpainting] == ["none", "mean", "patch", "navier-stokes",
                                                     "telea"]
    assert len(res.routes) == 2 * 2 * 20


def test_plan_trees_adds_the_canopy_mask_routes(models):
    from skyroute.experiments.run import evaluate_scene

    cfg = Config(size=64, samples=2, table_samples=2, lams=(0.0,), alphas=(1.0,),
                 plan_trees=True)
    res = evaluate_scene(make_scene(SEEDS[0], 64), models, cfg, keep_figure=True)
    assert {r["image"] for r in res.routes} == {"none", "pconv (test)", "pconv (test) + trees"}
    assert len(res.routes) == 3 * 2 * 20
    rows = res.routes
    text = report.findings([], [], report.planning_summary(rows), rows,
                           inpainted="pconv (test)", lams=(0.0,), alphas=(1.0,))
    assert any(t.startswith("**Planning: pconv (test) + trees.**") for t in text)


def test_inpainting_findings_follow_the_numbers():
    def fill(method, false_road, u_in, u_out):
        row = {"method": method}
        for m in report.FILL_METRICS:
            row[f"{m}_mean"] = 0.5
        row.update({"false_road_mean": false_road, "u_in_mean": u_in, "u_out_mean": u_out,
                    "u_ratio_mean": u_in / u_out})
        return row

    def text(patch, mean, u_in):
        rows = [fill("none", 0.01, 0.001, 0.001), fill("mean", mean, 0.001, 0.001),
                fill("patch", patch, 0.001, 0.001), fill("pconv (x)", 0.05, u_in, 0.001)]
        return " ".join(report.findings([], rows, [], [],
                                        inpainted="pconv (x)", lams=(), alphas=()))

    a, b = text(0.7, 0.02, 0.003), text(0.3, 0.4, 0.0005)
    assert "building navigable\" holds" in a and "building navigable\" does not hold" in b
    assert "similar to the input\" holds" in a and "similar to the input\" does not hold" in b
    assert "more uncertain inside the mask, which bears out" in a
    assert "less uncertain inside the mask, which does not bear out" in b


def test_kernel_finding_needs_a_paired_difference():
    def summ(v121, v151):
        return [{"mask": m, "recall_mean": 0.2, "precision_mean": 0.2,
                 "seg_road_iou_hidden_mean": v} for m, v in (("paper-121", v121),
                                                            ("paper-151", v151))]

    def rows(diffs):
        return [{"seed": i, "mask": m, "seg_road_iou_hidden": 0.3 + (d if m == "paper-151"
                                                                      else 0.0)}
                for i, d in enumerate(diffs) for m in ("paper-121", "paper-151")]

    kw = {"inpainted": "p", "lams": (), "alphas": ()}
    clear = [0.05 + 0.001 * i for i in range(12)]
    noisy = [0.2, -0.19, 0.1, -0.12, 0.05, -0.03]
    a = " ".join(report.findings(summ(0.3, 0.36), [], [], [], mask_rows=rows(clear), **kw))
    b = " ".join(report.findings(summ(0.3, 0.302), [], [], [], mask_rows=rows(noisy), **kw))
    assert "the larger kernel was better here (paired over 12 scenes" in a
    assert "bears out the paper's choice" in a
    assert "no clear difference (paired over 6 scenes" in b
