"""The viewer's observations (`POST /api/observe`, `POST /api/reset`) through Starlette's
test client, on a real perception of the small loop city of fakes.py: observed cells are
certain of their class in every later route, layer and download, and a bad body changes
nothing."""

import io
import math

import numpy as np
import pytest
from PIL import Image
from starlette.testclient import TestClient

import skyroute.pipeline as pipeline
from fakes import loop_perception
from skyroute.classes import id_of
from skyroute.io.frames import MapFrame
from skyroute.web.app import create_app
from skyroute.web.viewer import Viewer

MPP = 0.5
START, GOAL = (12, 30), (52, 52)  # short way right-then-down crosses the unsure patch


@pytest.fixture(scope="module")
def perception():
    return loop_perception()


def route(client, **params):
    r = client.get("/api/route", params=params)
    return r.status_code, r.json()


def cell_param(cell):
    return f"{cell[0]},{cell[1]}"



@pytest.fixture
def fresh(perception):
    """A viewer of its own: observations change it."""
    v = Viewer({"inpaint": perception}, frame=MapFrame.local(64, MPP), metres_per_pixel=MPP)
    return v, TestClient(create_app(v), base_url="http://127.0.0.1")


def observe(client, cells, classes, **kw):
    r = client.post("/api/observe", json={"cells": cells, "classes": classes}, **kw)
    return r.status_code, r.json()


# a band of cells across the top road on the short way (rows 10-14, cols 40-41)
WALL = [[r, c] for r in range(10, 15) for c in (40, 41)]


def test_observed_water_closes_the_short_way_and_reset_restores_it(fresh, perception):
    v, c = fresh
    q = {"start": cell_param(START), "goal": cell_param(GOAL), "lam": 0}
    _, before = route(c, **q)
    pgm_before = c.get("/api/files/costmap.pgm", params=q).content
    assert any(cell in WALL for cell in before["cells"])  # the short way
    status, d = observe(c, WALL, ["water"] * len(WALL))
    assert status == 200 and d["observed_cells"] == len(WALL) == d["changed_cells"], d
    _, after = route(c, **q)
    assert not any(cell in WALL for cell in after["cells"])
    assert after["length_px"] > before["length_px"] + 20 and after["observed_cells"] == 10
    # planned on the observed perception, the same as the pipeline on it
    from skyroute.observe import observation_map, observed_perception

    ids = np.full(len(WALL), 7)
    seen = observed_perception(perception, observation_map((64, 64), np.array(WALL), ids))
    direct = pipeline.route_on(seen, START, GOAL, lam=0)
    assert after["cells"] == direct.path.cells.tolist()
    # the downloads carry the edit: the cost map marks the wall lethal (254)
    pgm = c.get("/api/files/costmap.pgm", params=q).content
    assert pgm != pgm_before
    img = np.asarray(Image.open(io.BytesIO(pgm)))
    assert (img[10:15, 40:42] == 254).all() and not (img[10:15, 30:32] == 254).any()
    csv_rows = c.get("/api/files/route.csv", params=q).text.strip().splitlines()
    assert len(csv_rows) == len(after["cells"]) + 1
    # the observed layer shows the cells in the class colour
    layer = np.asarray(Image.open(io.BytesIO(c.get("/api/layers/observed.png",
                                                   params={"v": 1}).content)))
    assert np.array_equal(layer[:, :, 3] > 0, observation_map(
        (64, 64), np.array(WALL), ids) >= 0)
    r = c.post("/api/reset", json={})
    assert r.status_code == 200 and r.json()["observed_cells"] == 0
    _, back = route(c, **q)
    assert back["cells"] == before["cells"] and back["observed_cells"] == 0
    assert c.get("/api/files/costmap.pgm", params=q).content == pgm_before


@pytest.mark.parametrize("risk, lam", [("mean-var", 1e5), ("expected", 1e5), ("cvar", 0.0)])
def test_an_observed_cell_costs_its_class_with_no_uncertainty(fresh, risk, lam):
    v, c = fresh
    patch = [[r, col] for r in range(10, 15) for col in range(38, 45)]  # the unsure patch
    assert (v.cost("inpaint", risk, lam)[10:15, 38:45] > 1).any()
    status, _ = observe(c, patch, ["road"] * len(patch))
    assert status == 200
    cost = v.cost("inpaint", risk, lam)
    assert (cost[10:15, 38:45] == 1.0).all()
    assert (v.perceptions["inpaint"].prediction.uncertainty[10:15, 38:45] == 0).all()
    painted = [[40, 40]]
    observe(c, painted, ["building"])
    assert v.cost("inpaint", risk, lam)[40, 40] == 10.0 and v.observed_count == 36


def test_later_observations_of_a_cell_win(fresh):
    v, c = fresh
    status, d = observe(c, [[5, 5], [5, 5]], ["water", "road"])
    assert status == 200 and d["observed_cells"] == 1
    assert v.cost("inpaint", "expected", 0.0)[5, 5] == 1.0
    observe(c, [[5, 5]], ["water"])
    assert v.cost("inpaint", "expected", 0.0)[5, 5] == math.inf


@pytest.mark.parametrize("body, words", [
    (b"{not json", "not JSON"),
    (b"[]", "the body must be"),
    (b'{"cells": []}', "the body must be"),
    (b'{"cells": [], "classes": [], "x": 1}', "the body must be"),
    (b'{"cells": {}, "classes": []}', "must be lists"),
    (b'{"cells": [[1, 2]], "classes": []}', "1 cells but 0 classes"),
    (b'{"cells": [[1, 2, 3]], "classes": ["road"]}', "cell 0 must be [row, col]"),
    (b'{"cells": [[1.5, 2]], "classes": ["road"]}', "whole numbers"),
    (b'{"cells": [[true, 2]], "classes": ["road"]}', "whole numbers"),
    (b'{"cells": [[1, NaN]], "classes": ["road"]}', "not JSON"),
    (b'{"cells": [[0, 0], [64, 2]], "classes": ["road", "road"]}', "cell 1 (64, 2) is outside"),
    (b'{"cells": [[-1, 2]], "classes": ["road"]}', "outside the image"),
    (b'{"cells": [[1, 2]], "classes": ["lava"]}', "unknown class 'lava'"),
    (b'{"cells": [[1, 2]], "classes": [7]}', "unknown class 7"),
    (b"", "the body is empty"),
])
def test_bad_observations_are_400_and_change_nothing(fresh, body, words):
    v, c = fresh
    observe(c, [[3, 3]], ["building"])
    generation, cost = v.generation, v.cost("inpaint", "expected", 0.0).copy()
    r = c.post("/api/observe", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 400 and set(r.json()) == {"error"} and words in r.json()["error"], \
        r.json()
    assert v.generation == generation and v.observed_count == 1
    assert np.array_equal(v.cost("inpaint", "expected", 0.0), cost)


def test_observation_limits_and_methods(fresh):
    from skyroute.web.query import MAX_BODY, MAX_OBSERVED

    v, c = fresh
    many = [[0, 0]] * (MAX_OBSERVED + 1)
    status, d = observe(c, many, ["road"] * len(many))
    assert status == 400 and "too many cells" in d["error"]
    r = c.post("/api/observe", content=b" " * (MAX_BODY + 1),
               headers={"content-type": "application/json"})
    assert r.status_code == 413 and "over" in r.json()["error"]
    r = c.post("/api/observe", content=b'{"cells": [[1, 1]], "classes": ["road"]}',
               headers={"content-type": "text/plain"})  # what a page elsewhere could send
    assert r.status_code == 415 and "application/json" in r.json()["error"]
    assert c.post("/api/reset").status_code == 415  # no content type
    r = c.post("/api/reset", json={"all": True})
    assert r.status_code == 400 and "no options" in r.json()["error"]
    assert c.get("/api/observe").status_code == 405
    assert c.post("/api/observe?x=1", json={"cells": [], "classes": []}).status_code == 400
    assert v.generation == 0 and v.observed_count == 0
    status, d = observe(c, [], [])
    assert status == 200 and d["changed_cells"] == 0 and v.generation == 0
    assert client_info_counts(c) == (0, 0)


def client_info_counts(c):
    info = c.get("/api/info").json()
    return info["observed_cells"], info["generation"]


def test_routes_asked_while_observing_are_each_of_one_map(fresh):
    """Routes asked from many threads while the wall comes and goes: each answer is the
    route of the map with the wall or of the map without it, never of a mix."""
    import concurrent.futures

    v, c = fresh
    q = {"start": cell_param(START), "goal": cell_param(GOAL), "lam": 0}
    _, open_way = route(c, **q)
    observe(c, WALL, ["water"] * len(WALL))
    _, walled = route(c, **q)
    c.post("/api/reset", json={})
    allowed = {tuple(map(tuple, open_way["cells"])), tuple(map(tuple, walled["cells"]))}

    def ask(i):
        if i % 4 == 0:
            return observe(c, WALL, ["water"] * len(WALL))[0]
        if i % 4 == 2:
            return c.post("/api/reset", json={}).status_code
        status, d = route(c, **q)
        return status if tuple(map(tuple, d["cells"])) in allowed else "mixed"

    with concurrent.futures.ThreadPoolExecutor(max_workers=6) as pool:
        answers = list(pool.map(ask, range(40)))
    assert set(answers) == {200}


def test_the_caches_are_keyed_by_the_observations(fresh):
    """A repeated query is answered from the route cache (no search), and /api/observe and
    /api/reset each leave no cached route or cost map of the map before them."""
    from skyroute.web.viewer import RouteQuery

    v, c = fresh
    q = RouteQuery("inpaint", START, GOAL, 0.0, v.risks[0])  # what the API asks
    first, cost = v.route(q), v.cost("inpaint", q.risk, 0.0)
    assert v.route(q) is first and v.cost("inpaint", q.risk, 0.0) is cost
    assert any(list(cell) in WALL for cell in first.path.cells.tolist())
    observe(c, WALL, ["water"] * len(WALL))
    walled = v.route(q)
    assert walled is not first and not any(list(cell) in WALL
                                           for cell in walled.path.cells.tolist())
    assert np.isinf(v.cost("inpaint", q.risk, 0.0)[10:15, 40:42]).all()
    _, d = route(c, start=cell_param(START), goal=cell_param(GOAL), lam=0)
    assert d["cells"] == walled.path.cells.tolist()
    assert c.post("/api/reset", json={}).status_code == 200
    back = v.route(q)
    assert back is not walled and back.path.cells.tolist() == first.path.cells.tolist()
    assert np.array_equal(v.cost("inpaint", q.risk, 0.0), cost)
    _, d = route(c, start=cell_param(START), goal=cell_param(GOAL), lam=0)
    assert d["cells"] == first.path.cells.tolist()


def test_a_cost_picture_is_of_the_observations_it_is_keyed_by(fresh, monkeypatch):
    """Observations arriving while a cost layer is drawn: the picture cached under the
    observations the request read is of their cost map, not of the newer one."""
    from skyroute.web.viewer import cost_picture, encode_png

    v, c = fresh
    risk = v.risks[0]
    before = encode_png(cost_picture(v.cost("inpaint", risk, 0.0)))
    state, reads = v._state, []

    def read_then_observe():
        s = state()
        if not reads:  # the request has read its state; then the wall arrives
            reads.append(s)
            v.observe(np.array(WALL), np.full(len(WALL), id_of("water"), np.uint8))
        return s

    monkeypatch.setattr(v, "_state", read_then_observe)
    assert v.layer_png("cost", "inpaint", risk, 0.0) == before
    monkeypatch.undo()
    assert v.generation == 1 and v.layer_png("cost", "inpaint", risk, 0.0) != before


def test_a_query_s_and_a_layer_s_default_risk_is_the_viewer_s(fresh):
    """`RouteQuery` and `layer_png` without a risk use the pipeline's default, as the API
    and `plan` do."""
    from skyroute.web.viewer import RouteQuery, cost_picture, encode_png

    v, _ = fresh
    assert v.risks[0] == pipeline.DEFAULT_RISK
    assert v.route(RouteQuery("inpaint", START, GOAL, 0.0)).risk == pipeline.DEFAULT_RISK
    assert v.layer_png("cost", "inpaint", lam=0.0) == encode_png(
        cost_picture(v.cost("inpaint", pipeline.DEFAULT_RISK, 0.0)))
