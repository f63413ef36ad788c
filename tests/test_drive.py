"""The drive simulation (`skyroute.experiments.drive`) and `skyroute evaluate drive`: a
robot that follows its plan, sees the true ground within its sensor disc, and replans."""

import json
import math

import numpy as np
import pytest

from fakes import FakeSegmenter
from skyroute import planning
from skyroute.errors import SkyrouteError
from skyroute.experiments import drive_eval as ex
from skyroute.experiments.drive import (
    REPLAN_TOLERANCE,
    backtrack_px,
    drive,
    drive_scores,
    first_sighting,
    radius_px,
    seen_mask,
)
from skyroute.pipeline import Models


def step_by_step(belief, truth, start, goal, radius, tol=REPLAN_TOLERANCE):
    """The loop as the issue words it, one step at a time: observe the disc, update the
    map, replan when the remaining route crosses a cell whose cost changed."""
    belief = np.array(belief, dtype=np.float64)
    rp = planning.Replanner(belief, goal)
    route = rp.route(start).cells
    wrong = belief != truth
    worse = ~np.isclose(truth, belief, rtol=tol, atol=0.0)
    rows, cols = np.indices(belief.shape)
    driven, replans, i = [route[0]], [], 0
    while True:
        here = route[i]
        seen = (rows - here[0]) ** 2 + (cols - here[1]) ** 2 <= radius * radius
        ahead = np.zeros(belief.shape, bool)
        ahead[route[i + 1:, 0], route[i + 1:, 1]] = True
        trigger = (seen & worse & ahead).any()
        new = seen & wrong
        if new.any():
            rr, cc = np.nonzero(new)
            rp.update(np.stack([rr, cc], 1), truth[rr, cc])
            wrong[new] = worse[new] = False
        if trigger:
            route, i = rp.route(tuple(here)).cells, 0
            replans.append(tuple(here))
        if tuple(route[i]) == tuple(goal):
            return np.array(driven), replans
        i += 1
        driven.append(route[i])


def random_maps(seed, shape=(48, 64)):
    """A true map of distinct random costs and a belief that is wrong in blobs (too
    cheap, too dear, walls that are not there and walls it does not show)."""
    rng = np.random.default_rng(seed)
    truth = rng.uniform(1.0, 10.0, shape)
    belief = truth * rng.uniform(0.97, 1.03, shape)  # small errors: no replan for these
    for _ in range(8):
        r, c = rng.integers(0, shape[0]), rng.integers(0, shape[1])
        rad = rng.integers(2, 7)
        rows, cols = np.indices(shape)
        blob = (rows - r) ** 2 + (cols - c) ** 2 <= rad * rad
        kind = rng.integers(3)
        if kind == 0:
            belief[blob] = 1.0
        elif kind == 1:
            belief[blob] = 30.0
        else:
            truth[blob] = np.inf
    return belief, truth


@pytest.mark.parametrize("seed", range(12))
def test_the_event_driven_loop_drives_as_the_step_by_step_loop(seed):
    belief, truth = random_maps(seed)
    start, goal = (2, 2), (45, 61)
    truth[start] = truth[goal] = 1.0
    radius = 4.0 + seed % 3
    want, want_replans = step_by_step(belief, truth, start, goal, radius)
    d = drive(belief, truth, start, goal, radius=radius)
    assert d.reached and d.cells.tolist() == want.tolist()
    assert [tuple(c) for c in d.replan_cells.tolist()] == [tuple(map(int, c))
                                                          for c in want_replans]
    assert np.isfinite(planning.route_cost(d.cells, truth))  # never drove into a wall


def test_a_true_map_is_driven_without_replanning():
    _, truth = random_maps(3)
    truth[np.isinf(truth)] = 5.0
    d = drive(truth, truth, (0, 0), (47, 63), radius=5.0)
    best = planning.plan_path(truth, (0, 0), (47, 63))
    assert d.replans == 0 and d.cells.tolist() == d.planned.tolist()
    s = drive_scores(d, truth, best.cost, 0.25)
    assert s["executed_regret"] == pytest.approx(1.0) == s["planned_regret"]
    assert math.isnan(s["replan_ms"]) and s["backtrack_m"] == 0.0


def test_seeing_a_wall_beats_the_blind_plan():
    belief = np.ones((30, 60))
    truth = belief.copy()
    truth[:24, 25:35] = 10.0  # a thick wall across the road the photo shows open
    d = drive(belief, truth, (10, 0), (10, 59), radius=6.0)
    best = planning.plan_path(truth, (10, 0), (10, 59)).cost
    s = drive_scores(d, truth, best, 0.5)
    assert s["replans"] >= 1 and s["planned_regret"] > s["executed_regret"] >= 1.0
    assert (d.cells[:, 1] == 30).sum() == 1 and d.cells[d.cells[:, 1] == 30][0, 0] >= 24
    assert planning.route_cost(d.planned, truth) > planning.route_cost(d.cells, truth)
    assert s["driven_m"] == pytest.approx(planning.route_length(d.cells) * 0.5)


def test_a_dead_end_is_driven_back_out_of():
    """The photo shows a way out at the end of a pocket; only there does the robot see
    that it is shut, and it turns back over the cells it came by."""
    truth = np.full((40, 40), np.inf)
    truth[6, 3:37] = 1.0        # the pocket: a lane to the east
    truth[6:34, 3] = 1.0        # the long way round: south, east,
    truth[33, 3:37] = 1.0
    truth[20:34, 36] = 1.0      # ... and north to the goal
    belief = truth.copy()
    belief[6:20, 36] = 1.0      # the photo: a short way down at the pocket's end
    d = drive(belief, truth, (6, 3), (20, 36), radius=3.0)
    assert d.reached and d.replans >= 1
    assert backtrack_px(d.cells) > 25
    assert d.cells[:, 1].max() >= 30  # it went into the pocket first


def test_a_robot_walled_off_on_the_way_does_not_arrive():
    belief = np.ones((9, 20))
    truth = belief.copy()
    truth[:, 12] = np.inf
    d = drive(belief, truth, (4, 0), (4, 19), radius=3.0)
    assert not d.reached
    s = drive_scores(d, truth, 19.0, 0.25)
    assert s["executed_regret"] == math.inf and s["reached"] is False


def test_pieces():
    assert radius_px(10.0, 0.25) == 40.0
    for bad in ((0.0, 0.25), (10.0, 0.0), (0.2, 0.25), (math.nan, 1.0)):
        with pytest.raises(SkyrouteError):
            radius_px(*bad)
    m = seen_mask(np.array([[0, 0], [9, 9]]), 2.0, (10, 10))
    rows, cols = np.indices((10, 10))
    near = np.minimum(rows ** 2 + cols ** 2, (rows - 9) ** 2 + (cols - 9) ** 2) <= 4
    assert np.array_equal(m, near)
    route = np.array([[0, c] for c in range(20)])
    assert first_sighting(route, np.zeros(20, bool), 3.0) is None
    flagged = np.zeros(20, bool)
    flagged[[0, 15]] = True  # the start cell itself never triggers
    assert first_sighting(route, flagged, 3.0) == 12
    assert backtrack_px(np.array([[0, 0], [1, 1], [0, 0], [1, 1]])) == pytest.approx(
        2 * math.sqrt(2))


# --------------------------------------------------------------------------- statistics


def rows_for(seeds, diff):
    out = []
    for s in seeds:
        for name, add in (("raw", diff), ("auto", 0.0)):
            for src in range(3):
                out.append({"seed": s, "perception": name, "risk": "expected", "lam": 0.0,
                            "executed_regret": 1.0 + add + 0.01 * src + 0.001 * s,
                            "planned_regret": 1.1, "replans": src, "backtrack_m": 0.0,
                            "replan_ms": math.nan if src == 0 else 2.0, "reached": True})
    return out


def test_summary_averages_scenes_and_pairs_them_with_raw():
    rows = rows_for(range(10), 0.02)
    summ = {r["perception"]: r for r in ex.summary(rows)}
    assert summ["auto"]["scenes"] == 10
    assert summ["auto"]["executed_regret"] == pytest.approx(1.01 + 0.001 * 4.5)
    assert summ["auto"]["vs_raw_diff"] == pytest.approx(-0.02)
    assert summ["auto"]["vs_raw_p"] < 0.01  # every scene lower
    assert summ["auto"]["replan_ms"] == 2.0 and summ["auto"]["replans"] == 1.0
    assert "vs_raw_p" not in summ["raw"]
    lo, hi = summ["auto"]["executed_lo"], summ["auto"]["executed_hi"]
    assert lo <= summ["auto"]["executed_regret"] <= hi


def test_risk_effect_is_paired_against_lambda_zero():
    rows = rows_for(range(6), 0.0)
    rows += [{**r, "lam": 1000.0, "executed_regret": r["executed_regret"] - 0.005}
             for r in rows]
    eff = [e for e in ex.risk_effect(rows) if e["metric"] == "executed_regret"]
    assert {(e["perception"], e["lam"]) for e in eff} == {("raw", 1000.0), ("auto", 1000.0)}
    assert all(e["diff"] == pytest.approx(-0.005) and e["scenes"] == 6 for e in eff)


# --------------------------------------------------------------------------- the command


def test_evaluate_drive_writes_the_report(tmp_path, capsys):
    from skyroute.cli import build_parser
    from skyroute.cli.drive import drive_command

    seg = FakeSegmenter()
    out = tmp_path / "drive"
    args = build_parser().parse_args(
        ["evaluate", "drive", "--seed", "100003", "--scenes", "2", "--out", str(out),
         "--size", "96", "--points", "3", "--samples", "2", "--sensor-radius", "3",
         "--quiet"])
    assert drive_command(args, models=Models(segmenter=seg, amodal=seg)) == 0
    doc = json.loads((out / "drive.json").read_text())
    routes = doc["routes"]
    # 2 scenes x 4 perceptions x 5 settings x 6 ordered pairs
    assert len(routes) == 2 * 4 * 5 * 6
    assert list(routes[0])[:9] == ["seed", "perception", "risk", "lam", "planned_regret",
                                   "executed_regret", "replans", "backtrack_m", "replan_ms"]
    assert {r["perception"] for r in routes} == {"raw", "inpaint", "amodal", "auto"}
    assert {(r["risk"], r["lam"]) for r in routes} == {
        ("expected", 0.0), ("expected", 10.0), ("expected", 1000.0), ("expected", 10000.0),
        ("cvar", None)}
    assert all(r["executed_regret"] >= 1 - 1e-9 and r["planned_regret"] >= 1 - 1e-9
               for r in routes if r["reached"])
    assert doc["config"]["sensor_radius_m"] == 3.0 and doc["seeds"] == [100003, 100004]
    md = (out / "drive.md").read_text()
    assert "| auto | expected, λ = 1000 |" in md and "Risk aversion" in md
    assert sorted(p.name for p in out.glob("*.png")) == ["drive-100003.png",
                                                         "drive-100004.png"]


@pytest.mark.parametrize("argv, words", [
    (["--seed", "5"], "or outside (>= 1000000) seeds, all of one split; got 5-14"),
    (["--seed", "199999", "--scenes", "2"], "got 199999-200000"),
    (["--seed", "200000", "--sensor-radius", "0.2"], "under 1.5 px"),
])
def test_evaluate_drive_refuses_bad_seeds_and_radii(tmp_path, capsys, argv, words):
    from skyroute.cli import main

    out = tmp_path / "x"
    assert main(["evaluate", "drive", "--out", str(out), *argv]) == 2
    assert words in capsys.readouterr().err and not out.exists()


def test_a_perception_like_an_earlier_one_reuses_its_drives_exactly():
    import copy

    from skyroute.pipeline import perceive
    from skyroute.world import make_scene

    scene = make_scene(100_005, 96)
    p = perceive(scene.image, perception="raw", samples=2, seed=1,
                 models=Models(segmenter=FakeSegmenter()))
    twin = copy.deepcopy(p)
    config = ex.DriveConfig(points=3, size=96, sensor_radius_m=2.0, lams=(0.0, 1000.0))
    keep = [("b", "expected", 1000.0)]
    both, kept = ex.drive_scene(scene, {"a": p, "b": twin}, config, keep=keep)
    alone, kept_alone = ex.drive_scene(scene, {"b": twin}, config, keep=keep)

    def strip(rows, name):
        return [{k: v for k, v in r.items() if k != "replan_ms"} for r in rows
                if r["perception"] == name]

    assert strip(both, "b") == strip(alone, "b") and len(strip(alone, "b")) == 3 * 6
    assert [d.cells.tolist() for d in kept[keep[0]]] == \
        [d.cells.tolist() for d in kept_alone[keep[0]]]
