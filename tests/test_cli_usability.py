"""What a newcomer meets: x,y points, the coordinate grid, the out-of-domain warning of
`skyroute plan`, panels.png's legend and title, and help text on every option. Networks are
the contract-keeping fake of fakes.py (the real ones: test_readme, test_ood)."""

import argparse
import json

import numpy as np
import pytest
from PIL import Image

import skyroute.pipeline as pipeline
from fakes import FakeSegmenter, loop_city, plan
from skyroute.classes import CLASSES
from skyroute.cli import build_parser, main
from skyroute.io.images import write_png
from skyroute.perception.ood import OODScore
from skyroute.viz.pictures import class_legend, coordinate_grid, panels_picture


def test_xy_points_plan_the_same_route_as_row_col(tmp_path, capsys, fake, city):  # noqa: F811
    path, _ = city
    rc, _, err = plan(capsys, path, "--start", "12,30", "--goal", "52,52", "--samples", "2",
                      "--out", tmp_path / "rc")
    assert rc == 0, err
    rc, out, err = plan(capsys, path, "--start-xy", "30,12", "--goal-xy", "52,52",
                        "--samples", "2", "--out", tmp_path / "xy")
    assert rc == 0, err
    a = json.loads((tmp_path / "rc/summary.json").read_text())
    b = json.loads((tmp_path / "xy/summary.json").read_text())
    assert a["route"]["cost"] == b["route"]["cost"] and b["route"]["start"] == [12, 30]
    assert b["route"]["start_xy"] == [30, 12] and b["inputs"]["start_xy_given"] == [30, 12]
    assert b["inputs"]["requested_start_xy"] == [30, 12]
    assert "(12, 30) [x,y 30,12]" in out  # the result line names both conventions


@pytest.mark.parametrize("args, match", [
    (["--goal", "52,52"], "give the start as --start ROW,COL or as --start-xy X,Y"),
    (["--start", "12,30", "--start-xy", "30,12", "--goal", "52,52"], "exactly one"),
    (["--start-xy", "64,12", "--goal", "52,52"], "--start-xy 64,12 is outside the image: x 0..63"),
    (["--start-xy", "a,b", "--goal", "52,52"], "--start-xy must be two whole numbers"),
    (["--start-xy", "3", "--goal", "52,52"], "--start-xy must be x,y"),
])
def test_bad_points(tmp_path, capsys, fake, city, args, match):  # noqa: F811
    path, _ = city
    rc, _, err = plan(capsys, path, *args, "--out", tmp_path / "o")
    assert rc == 2 and match in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_snap_note_names_both_conventions(tmp_path, capsys, fake, city):  # noqa: F811
    path, _ = city
    rc, _, err = plan(capsys, path, "--start", "19,24", "--goal", "52,52", "--snap",
                      "--costs", _costs(tmp_path), "--samples", "2", "--out", tmp_path / "o")
    assert rc == 0, err
    assert "start moved from (19, 24) [x,y 24,19] on building" in err


def _costs(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("building = inf\n")
    return p


class FlaggingSegmenter(FakeSegmenter):
    """The fake, with a feature score attached to every prediction."""

    def __init__(self, score):
        super().__init__()
        self.score = score

    def predict(self, image, samples=20, seed=None, keep_samples=False):
        from dataclasses import replace

        return replace(super().predict(image, samples, seed, keep_samples),
                       ood=OODScore(self.score, 0.5, 1))


@pytest.mark.parametrize("score, flagged", [(0.9, True), (0.2, False)])
def test_plan_warns_once_when_out_of_domain(tmp_path, capsys, monkeypatch, score, flagged,
                                            city):  # noqa: F811
    seg = FlaggingSegmenter(score)
    monkeypatch.setattr(pipeline.models, "load_models", lambda inpainter="pconv", **k:
                        pipeline.Models(segmenter=seg, amodal=seg))
    path, _ = city
    for quiet in ((), ("--quiet",)):
        out_dir = tmp_path / f"o{len(quiet)}"
        rc, _, err = plan(capsys, path, "--start", "12,30", "--goal", "52,52", "--samples", "2",
                          *quiet, "--out", out_dir)
        assert rc == 0, err
        warnings = [ln for ln in err.splitlines() if ln.startswith("skyroute: warning:")]
        assert len(warnings) == (1 if flagged else 0)  # printed with --quiet too
        summary = json.loads((out_dir / "summary.json").read_text())
        assert summary["in_domain"] is (not flagged)
        assert summary["ood_score"] == pytest.approx(score)
    if flagged:
        assert "unlike anything the models were trained on" in warnings[0]
        assert "0.900 > threshold 0.500" in warnings[0] and "--resolution" in warnings[0]


def test_grid_command_draws_labelled_lines(tmp_path, capsys):
    _, img = loop_city()
    write_png(tmp_path / "city.png", img)
    out = tmp_path / "new" / "grid.png"
    assert main(["grid", str(tmp_path / "city.png"), "--out", str(out), "--step", "20"]) == 0
    assert "x (column) 0..63, y (row) 0..63" in capsys.readouterr().out
    pic = np.asarray(Image.open(out).convert("RGB"))
    assert pic.shape[0] > 64 and pic.shape[1] > 64
    assert main(["grid", str(tmp_path / "city.png"), "--out", str(tmp_path / "g.jpg")]) == 2
    assert "--out must be a .png" in capsys.readouterr().err
    assert main(["grid", str(tmp_path / "city.png"), "--out", str(out), "--step", "2"]) == 2


def test_coordinate_grid_lines_fall_on_the_labelled_pixels():
    img = np.zeros((100, 160, 3), np.uint8)
    pic = coordinate_grid(img, step=50)
    yellow = (pic[..., 0] > 80) & (pic[..., 1] > 80) & (pic[..., 2] < 40)
    rows = np.nonzero(yellow.sum(axis=1) > 100)[0]  # horizontal lines span the photo
    cols = np.nonzero(yellow.sum(axis=0) > 60)[0]   # vertical lines span its height
    assert len(rows) == 2 and rows[1] - rows[0] == 50  # y = 0 and 50
    assert len(cols) == 4 and np.all(np.diff(cols) == 50)  # x = 0, 50, 100, 150


def test_panels_have_a_legend_a_title_and_a_warning():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (40, 40, 3), dtype=np.uint8)
    lab = rng.integers(0, 7, (40, 40)).astype(np.uint8)
    args = (img, lab == 5, img, lab, rng.random((40, 40)).astype(np.float32),
            rng.uniform(1, 10, (40, 40)), np.array([[0, 0], [1, 1]]))
    plain = panels_picture(*args, mode="raw")
    legend = class_legend(plain.shape[1])
    assert np.array_equal(plain[-legend.shape[0]:], legend)
    for c in CLASSES:  # every class colour is in the legend
        assert (legend.reshape(-1, 3) == np.array(c.colour)).all(axis=1).any(), c.name
    full = panels_picture(*args, mode="raw", title="perception raw, lambda = 10000",
                          warning="unlike the training data")
    assert full.shape[0] > plain.shape[0] + 30
    red = (full[..., 0] > 150) & (full[..., 1] < 60) & (full[..., 2] < 60)
    assert red[: full.shape[0] - plain.shape[0]].any()  # the warning, in red, on top


def test_every_option_of_every_command_has_help():
    missing = []

    def walk(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(sub, [*path, name])
            elif not isinstance(action, argparse._HelpAction) and not action.help:
                missing.append(" ".join([*path, *(action.option_strings or [action.dest])]))

    walk(build_parser(), ["skyroute"])
    assert not missing, f"options without help: {missing}"


def test_resolution_help_says_what_it_changes(capsys):
    with pytest.raises(SystemExit):
        main(["plan", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "resampled into its range" in text and "segmented as it is" in text
    assert "--orthographic" in text


@pytest.mark.parametrize("extra, error", [
    ([], "is on a lethal cell"),  # the start on a building the costs make lethal
    (["--snap", "--goal", "31,31"], "no route"),  # the road island, walled off by the costs
])
def test_the_out_of_domain_warning_comes_first_when_the_plan_fails(
        tmp_path, capsys, monkeypatch, city, extra, error):  # noqa: F811
    seg = FlaggingSegmenter(0.9)
    monkeypatch.setattr(pipeline.models, "load_models", lambda inpainter="pconv", **k:
                        pipeline.Models(segmenter=seg, amodal=seg))
    path, labels = city
    costs = tmp_path / "c.toml"
    costs.write_text("building = inf\nvegetation = inf\nsidewalk = inf\nbare_ground = inf\n")
    goal = ["--goal", "52,52"] if "--goal" not in extra else []
    rc, _, err = plan(capsys, path, "--start", "19,24", *goal, *extra, "--costs", costs,
                      "--samples", "2", "--out", tmp_path / "o")
    lines = err.splitlines()
    assert rc == 2 and len(lines) == 2, err
    assert lines[0].startswith("skyroute: warning:") and "unlike anything" in lines[0]
    assert lines[1].startswith("skyroute: error:") and error in lines[1]
    assert not (tmp_path / "o").exists()
