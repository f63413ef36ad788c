"""The viewer's HTTP API (`skyroute view`), through Starlette's test client, on a real
perception of the small loop city of fakes.py (contract-keeping fake segmenter,
real mask, inpainting, cost maps and planner)."""

import concurrent.futures
import io
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
from PIL import Image
from starlette.testclient import TestClient

import skyroute.pipeline as pipeline
from fakes import FakeSegmenter, loop_city, loop_perception, unsure_on_short_way
from skyroute import planning
from skyroute.classes import costs_from_mapping
from skyroute.cli import main
from skyroute.io.frames import MapFrame
from skyroute.io.images import write_png
from skyroute.io.outputs import route_files
from skyroute.viz.route import route_pictures
from skyroute.web.app import create_app, host_name
from skyroute.web.server import host_warning, is_loopback
from skyroute.web.viewer import UNCERTAIN_U, RouteQuery, Viewer

MPP = 0.5
START, GOAL = (12, 30), (52, 52)  # short way right-then-down crosses the unsure patch


@pytest.fixture(scope="module")
def perception():
    return loop_perception()


@pytest.fixture(scope="module")
def viewer(perception):
    return Viewer({"inpaint": perception}, frame=MapFrame.local(64, MPP), metres_per_pixel=MPP,
                  metres_per_pixel_source="--resolution", image_name="city.png",
                  inputs={"image": "city.png"})


@pytest.fixture(scope="module")
def client(viewer):
    return TestClient(create_app(viewer), base_url="http://127.0.0.1")


def route(client, **params):
    r = client.get("/api/route", params=params)
    return r.status_code, r.json()


def cell_param(cell):
    return f"{cell[0]},{cell[1]}"


def test_health_and_info(client):
    r = client.get("/api/health")
    assert r.status_code == 200 and r.json() == {"status": "ok", "perceptions": ["inpaint"]}
    info = client.get("/api/info").json()
    assert info["image"] == {"name": "city.png", "height": 64, "width": 64}
    assert info["risks"][0] == pipeline.DEFAULT_RISK  # what plan uses, first
    assert sorted(info["risks"]) == sorted(planning.RISKS)
    assert [p["name"] for p in info["perceptions"]] == ["inpaint"]
    assert "telea" in info["perceptions"][0]["label"]
    assert {l["name"] for l in info["layers"]} == {"photo", "inpainted", "segmentation",
                                                    "uncertainty", "hidden", "cost",
                                                    "observed"}
    assert {"route.geojson", "route.csv", "costmap.pgm", "costmap.yaml",
            "summary.json"} <= set(info["files"])
    assert info["frame"]["georeferenced"] is False and info["metres_per_pixel"] == MPP


def test_route_is_the_pipelines_route(client, perception):
    for lam in (0.0, 30.0, 1e5):
        status, d = route(client, start=cell_param(START), goal=cell_param(GOAL), lam=lam)
        assert status == 200, d
        direct = pipeline.route_on(perception, START, GOAL, lam=lam)
        assert d["cells"] == direct.path.cells.tolist()
        assert d["cost"] == pytest.approx(direct.path.cost)
        cost = pipeline.risk_cost(perception, lam)
        assert d["cost"] == pytest.approx(planning.route_cost(np.array(d["cells"]), cost))
        assert d["length_m"] == pytest.approx(d["length_px"] * MPP)
        assert d["lam"] == lam and d["waypoints"] == len(d["cells"])
        cells = np.array(d["cells"])
        u = perception.prediction.uncertainty[cells[:, 0], cells[:, 1]]
        assert d["uncertain_share"] == pytest.approx(float((u >= UNCERTAIN_U).mean()))
        assert d["hidden_share"] == pytest.approx(
            float(perception.mask[cells[:, 0], cells[:, 1]].mean()))


def test_lambda_moves_the_route_off_uncertain_ground(client):
    _, short = route(client, start=cell_param(START), goal=cell_param(GOAL), lam=0)
    _, cautious = route(client, start=cell_param(START), goal=cell_param(GOAL), lam=1e5)
    assert short["uncertain_share"] > 0 and cautious["uncertain_share"] == 0
    assert cautious["length_px"] > short["length_px"] + 20


def test_cvar_and_where(client, viewer):
    status, d = route(client, start=cell_param(START), goal=cell_param(GOAL), risk="cvar")
    assert status == 200 and d["risk"] == "cvar"
    cost = pipeline.risk_cost(viewer.perceptions["inpaint"], 0.0, "cvar")
    assert d["cost"] == pytest.approx(planning.route_cost(np.array(d["cells"]), cost))
    w = client.get("/api/where", params={"cell": "3,5"}).json()
    x, y = MapFrame.local(64, MPP).cells_to_xy(np.array([[3, 5]]))[0]
    assert (w["x"], w["y"], w["lon"]) == (x, y, None)
    assert d["start_where"]["cell"] == list(START)


def test_snap_and_notes(client):
    on_building = "19,22"
    status, d = route(client, start=on_building, goal=cell_param(GOAL), lam=0)
    assert status == 200 and d["start"] == [19, 22] and "not navigable" in d["notes"][0]
    status, d = route(client, start=on_building, goal=cell_param(GOAL), lam=0, snap=1)
    assert status == 200 and d["requested_start"] == [19, 22] and d["start"] != [19, 22]
    assert "moved" in d["notes"][0]


@pytest.mark.parametrize("params, words", [
    ({"goal": "52,52"}, "missing parameter 'start'"),
    ({"start": "a,b", "goal": "52,52"}, "start must be two whole numbers"),
    ({"start": "12", "goal": "52,52"}, "start must be row,col"),
    ({"start": "12.5,3", "goal": "52,52"}, "start must be two whole numbers"),
    ({"start": "12,30", "goal": "64,52"}, "goal (64, 52) is outside the image"),
    ({"start": "-1,30", "goal": "52,52"}, "outside the image"),
    ({"start": "12,30", "goal": "52,52", "lam": "-1"}, "lam must be >= 0"),
    ({"start": "12,30", "goal": "52,52", "lam": "nan"}, "lam must be a finite number"),
    ({"start": "12,30", "goal": "52,52", "lam": "inf"}, "lam must be a finite number"),
    ({"start": "12,30", "goal": "52,52", "lam": "1e12"}, "lam must be <= 1e+08"),
    ({"start": "12,30", "goal": "52,52", "lam": "x"}, "lam must be a number"),
    ({"start": "12,30", "goal": "52,52", "risk": "worst"}, "unknown risk measure 'worst'"),
    ({"start": "12,30", "goal": "52,52", "perception": "amodal"}, "unknown perception"),
    ({"start": "12,30", "goal": "52,52", "snap": "maybe"}, "snap must be 1 or 0"),
    ({"start": "12,30", "goal": "52,52", "path": "/etc/passwd"}, "unknown parameter 'path'"),
    ({"start": "12,30", "goal": "5" * 70}, "parameter 'goal' is too long"),
    ({"start": "12,30", "goal": "52,52", "coords": "map"}, "needs a georeferenced GeoTIFF"),
    ({"start": "12,30", "goal": "52,52", "coords": "utm"}, "coords must be pixel or map"),
])
def test_bad_queries_are_400_with_a_message(client, params, words):
    status, d = route(client, **params)
    assert status == 400 and set(d) == {"error"} and words in d["error"], d


def test_repeated_and_too_many_parameters(client):
    r = client.get("/api/route?start=12,30&start=13,30&goal=52,52")
    assert r.status_code == 400 and "given twice" in r.json()["error"]
    r = client.get("/api/route?" + "&".join(f"lam={i}" for i in range(20)))
    assert r.status_code == 400 and "error" in r.json()


def test_unreachable_goal_is_422_with_the_planners_message(perception):
    walled = Viewer({"inpaint": perception}, frame=MapFrame.local(64, MPP), metres_per_pixel=MPP,
                    class_costs=costs_from_mapping({"vegetation": math.inf}))
    c = TestClient(create_app(walled), base_url="http://127.0.0.1")
    island = "31,31"  # road inside the loop, ringed by vegetation that may not be entered
    status, d = route(c, start=cell_param(START), goal=island, lam=0)
    assert status == 422 and "no route from" in d["error"] and "walled off" in d["error"]
    status, d = route(c, start="40,40", goal=island, lam=0)
    assert status == 400 and "lethal cell" in d["error"]


def test_layers_are_pngs_of_the_photo(client, perception):
    for name in ("photo", "inpainted", "segmentation", "uncertainty", "hidden", "cost"):
        r = client.get(f"/api/layers/{name}.png")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        img = np.asarray(Image.open(io.BytesIO(r.content)))
        assert img.shape[:2] == (64, 64)
    photo = np.asarray(Image.open(io.BytesIO(client.get("/api/layers/photo.png").content)))
    assert np.array_equal(photo, perception.image)
    hidden = np.asarray(Image.open(io.BytesIO(client.get("/api/layers/hidden.png").content)))
    assert np.array_equal(hidden[:, :, 3] > 0, perception.mask)
    low = client.get("/api/layers/cost.png", params={"lam": 0}).content
    high = client.get("/api/layers/cost.png", params={"lam": 1e5}).content
    assert low != high
    r = client.get("/api/layers/depth.png")
    assert r.status_code == 400 and "unknown layer" in r.json()["error"]
    assert client.get("/api/layers/photo.jpg").status_code == 404
    assert client.get("/api/layers/cost.png", params={"risk": "x"}).status_code == 400


def test_downloads_are_what_plan_writes(client, perception):
    q = {"start": cell_param(START), "goal": cell_param(GOAL), "lam": 30}
    result = pipeline.route_on(perception, START, GOAL, lam=30)
    expected = route_files(result, pictures=route_pictures(result), frame=MapFrame.local(64, MPP),
                           metres_per_pixel=MPP)
    for name in ("route.geojson", "route.csv", "costmap.pgm", "costmap.yaml", "route.png"):
        r = client.get(f"/api/files/{name}", params=q)
        assert r.status_code == 200 and r.content == expected[name], name
        assert r.headers["content-disposition"] == f'attachment; filename="{name}"'
    summary = client.get("/api/files/summary.json", params=q).json()
    assert summary["route"]["cost"] == pytest.approx(result.path.cost)
    assert summary["inputs"]["lam"] == 30 and summary["inputs"]["perception"] == "inpaint"
    assert summary["inputs"]["start_given"] == list(START)
    geo = json.loads(client.get("/api/files/route.geojson", params=q).content)
    assert len(geo["features"][0]["geometry"]["coordinates"]) == len(result.path.cells)
    assert client.get("/api/files/secret.txt", params=q).status_code == 404
    r = client.get("/api/files/route.csv", params={**q, "lam": "-3"})
    assert r.status_code == 400 and "lam" in r.json()["error"]


def test_concurrent_requests_give_the_sequential_answers(client):
    queries = [{"start": cell_param(START), "goal": cell_param(GOAL), "lam": lam}
               for lam in (0, 1, 10, 30, 100, 1e3, 1e4, 1e5)]
    queries += [{"start": "12,5", "goal": "52,52", "lam": lam} for lam in (0, 1e5)]

    def ask(q):
        status, d = route(client, **q)
        d.pop("timings_s")
        return status, d

    alone = [ask(q) for q in queries]
    with concurrent.futures.ThreadPoolExecutor(max_workers=6) as pool:
        together = list(pool.map(ask, queries * 2))
    assert together == alone * 2 and all(status == 200 for status, _ in alone)


def test_cost_cache_is_bounded(perception):
    v = Viewer({"inpaint": perception}, frame=MapFrame.local(64, MPP), metres_per_pixel=MPP,
               cost_cache=3)
    for lam in range(10):
        v.route(RouteQuery("inpaint", START, GOAL, float(lam)))
    assert len(v._costs) == 3
    assert v.cost("inpaint", "mean-var", 9.0) is v.cost("inpaint", "mean-var", 9.0)


def test_route_cache_is_bounded_and_a_repeat_is_not_searched(perception, monkeypatch):
    v = Viewer({"inpaint": perception}, frame=MapFrame.local(64, MPP), metres_per_pixel=MPP,
               cost_cache=2, route_cache=2)
    searches = []
    plan_path = planning.plan_path
    monkeypatch.setattr(planning, "plan_path",
                        lambda *a, **k: searches.append(a[1:3]) or plan_path(*a, **k))
    qs = [RouteQuery("inpaint", START, goal, 0.0) for goal in (GOAL, (50, 50), (52, 48))]
    first = v.route(qs[0])
    assert v.route_info(qs[0])["cells"] == first.path.cells.tolist() and len(searches) == 1
    for q in qs:
        v.route(q)
    assert len(searches) == 3
    assert v.route(qs[0]) is not first and len(searches) == 4  # it was evicted: searched
    # the routes go with their cost map: two other λ push it out of the cost cache
    kept = v.route(qs[2])
    for lam in (1.0, 2.0):
        v.route(RouteQuery("inpaint", START, GOAL, lam))
    assert len(v._costs) == 2 and v.route(qs[2]) is not kept and len(searches) == 7


def test_a_value_asked_for_by_many_threads_at_once_is_built_once():
    import threading

    from skyroute.web.viewer import LRU

    cache, calls, gate = LRU(4), [], threading.Event()

    def make():
        calls.append(1)
        gate.wait(5)
        return object()

    with concurrent.futures.ThreadPoolExecutor(max_workers=8) as pool:
        futures = [pool.submit(cache.get, "k", make) for _ in range(8)]
        time.sleep(0.2)
        gate.set()
        values = [f.result() for f in futures]
    assert len(calls) == 1 and all(v is values[0] for v in values)

    def fail():
        calls.append(2)
        gate.wait(5)
        raise ValueError("no")

    gate.clear()
    with concurrent.futures.ThreadPoolExecutor(max_workers=4) as pool:
        futures = [pool.submit(cache.get, "bad", fail) for _ in range(4)]
        time.sleep(0.2)
        gate.set()
        errors = [f.exception() for f in futures]
    assert all(isinstance(e, ValueError) for e in errors) and "bad" not in cache._items


def test_errors_are_json_and_hosts_are_checked(client):
    r = client.get("/no/such/page")
    assert r.status_code == 404 and "error" in r.json()
    r = client.post("/api/route")
    assert r.status_code == 405 and "error" in r.json()
    r = client.get("/api/health", headers={"host": "attacker.example"})
    assert r.status_code == 400 and "answers only to" in r.json()["error"]
    assert client.get("/api/health", headers={"host": "localhost:8000"}).status_code == 200
    assert [host_name(h) for h in ("[::1]:8000", "127.0.0.1:80", "LocalHost", "::1")] == \
        ["::1", "127.0.0.1", "localhost", "::1"]
    r = client.get("/")
    assert r.status_code == 200 and "default-src 'self'" in r.headers["content-security-policy"]
    assert r.headers["x-content-type-options"] == "nosniff"
    for path in ("/static/viewer.js", "/static/vendor/leaflet/leaflet.js",
                 "/static/vendor/leaflet/leaflet.css", "/static/vendor/leaflet/LICENSE"):
        assert client.get(path).status_code == 200, path
    assert client.get("/static/../app.py").status_code == 404


def test_page_loads_only_its_own_files(client):
    html = client.get("/").text
    assert "http://" not in html and "https://" not in html and "//cdn" not in html
    assert 'src="/static/vendor/leaflet/leaflet.js"' in html


def test_georeferenced_photo_gives_lon_lat(perception):
    pytest.importorskip("rasterio", reason="GeoTIFF support is the optional [geo] extra")
    frame = MapFrame((0.5, 0.0, 390_000.0, 0.0, -0.5, 5_820_000.0), "EPSG:32633", "m")
    v = Viewer({"inpaint": perception}, frame=frame, metres_per_pixel=0.5)
    c = TestClient(create_app(v), base_url="http://127.0.0.1")
    w = c.get("/api/where", params={"cell": "0,0"}).json()
    assert (w["x"], w["y"]) == (390_000.25, 5_819_999.75) and w["crs"] == "EPSG:32633"
    assert 13.3 < w["lon"] < 13.5 and 52.4 < w["lat"] < 52.6
    _, d = route(c, start=cell_param(START), goal=cell_param(GOAL), lam=0)
    assert d["goal_where"]["lon"] > d["start_where"]["lon"]
    xy = [f"{w['x']},{w['y']}" for w in (d["start_where"], d["goal_where"])]
    _, m = route(c, start=xy[0], goal=xy[1], coords="map", lam=0)
    assert m["cells"] == d["cells"]
    status, e = route(c, start="0,0", goal=xy[1], coords="map")
    assert status == 400 and "outside the raster" in e["error"]


def test_host_warning():
    for host in ("127.0.0.1", "localhost", "::1", "127.0.0.2"):
        assert is_loopback(host) and host_warning(host) is None
    for host in ("0.0.0.0", "192.168.1.5", "::"):
        assert not is_loopback(host) and "other machines" in host_warning(host)


# --------------------------------------------------------------------------- the command


@pytest.fixture
def fake(monkeypatch):
    seg = FakeSegmenter(unsure_on_short_way())
    monkeypatch.setattr(pipeline.models, "load_models", lambda inpainter="pconv", **k:
                        pipeline.Models(segmenter=seg))
    return seg


@pytest.fixture
def city(tmp_path):
    _, img = loop_city()
    write_png(tmp_path / "city.png", img)
    return tmp_path / "city.png"


def test_view_refuses_bad_options_before_perceiving(capsys, fake, city, tmp_path):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    cases = [
        (["--port", "x"], "--port must be a whole number"),
        (["--port", "70000"], "--port must be <= 65535"),
        (["--samples", "0"], "--samples must be >= 1"),
        (["--inpaint", "magic"], "--inpaint must be one of"),
        (["--port", str(port)], f"port {port} on 127.0.0.1 is in use"),
        (["--host", "no.such.host.invalid"], "is not an address of this machine"),
    ]
    try:
        for extra, words in cases:
            rc = main(["view", str(city), "--no-browser", *extra])
            out, err = capsys.readouterr()
            assert rc == 2 and err.count("\n") == 1 and words in err, (extra, err)
        rc = main(["view", str(tmp_path / "missing.png"), "--no-browser"])
        assert rc == 2 and "not found" in capsys.readouterr().err
    finally:
        busy.close()
    assert fake.calls == []  # nothing was perceived


def test_view_command_serves_until_interrupted(tmp_path, city):
    """The real command in its own process, with the shipped networks on a small photo: a
    flat-coloured drawing of a city, which the default (auto) segments as it is, saying so
    and warning as `plan` does."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "skyroute.cli", "view", str(city), "--port", "0", "--no-browser",
         "--samples", "2", "--resolution", "0.5"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert "viewer at http://127.0.0.1:" in line, (line, proc.stderr.read())
        url = line.split("viewer at ")[1].split()[0]
        health = json.loads(_get(url + "api/health"))
        assert health["status"] == "ok" and health["perceptions"] in (["raw"], ["amodal"])
        # a flat drawing is no photo: the shipped segmenter may read its roads as anything,
        # so the ends are snapped to the nearest cell it finds free
        d = json.loads(_get(url + "api/route?start=12,30&goal=52,52&lam=100&snap=1"))
        for end, want in ((d["cells"][0], (12, 30)), (d["cells"][-1], (52, 52))):
            assert np.hypot(end[0] - want[0], end[1] - want[1]) <= 12, (end, want)
        assert d["length_m"] == pytest.approx(d["length_px"] * 0.5)
        assert _get(url).startswith(b"<!doctype html>")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
        err = proc.stderr.read()
        assert "Traceback" not in err
        assert "skyroute: warning: this photo looks unlike anything" in err
        # far enough from the city (or not) for auto to segment it as it is, and said so
        assert ("skyroute: note: perception auto ran raw" in err) == \
            (health["perceptions"] == ["raw"])
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _get(url: str) -> bytes:
    deadline = time.monotonic() + 20
    while True:
        try:
            with urllib.request.urlopen(url, timeout=20) as r:
                return r.read()
        except (ConnectionError, urllib.error.URLError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def test_a_real_server_answers_simultaneous_requests(viewer):
    from skyroute.web.server import running

    urls = [f"api/route?start=12,30&goal=52,52&lam={lam}" for lam in (0, 3, 30, 300, 3e3, 3e4)]
    with running(create_app(viewer)) as base:
        assert base.startswith("http://127.0.0.1:")
        with concurrent.futures.ThreadPoolExecutor(max_workers=6) as pool:
            answers = list(pool.map(lambda u: json.loads(_get(base + u)), urls * 2))
    for u, d in zip(urls * 2, answers, strict=True):
        assert d["lam"] == float(u.rsplit("=", 1)[1]) and d["cells"][-1] == [52, 52]


def test_cvar_needs_no_kept_samples(perception):
    _, img = loop_city()
    lean = pipeline.perceive(img, inpainter="none", samples=4, keep_samples=False,
                             models=pipeline.Models(segmenter=FakeSegmenter()))
    v = Viewer({"raw": lean}, frame=MapFrame.local(64, MPP), metres_per_pixel=MPP)
    c = TestClient(create_app(v), base_url="http://127.0.0.1")
    assert "cvar" in c.get("/api/info").json()["risks"]
    status, d = route(c, start=cell_param(START), goal=cell_param(GOAL), risk="cvar")
    assert status == 200 and d["cells"][0] == list(START)


def test_build_viewer_from_a_geotiff(tmp_path):
    pytest.importorskip("rasterio", reason="GeoTIFF support is the optional [geo] extra")
    from skyroute.cli import build_parser
    from skyroute.cli.options import parse_perception_options, read_photo
    from skyroute.cli.view import build_viewer
    from skyroute.io.geotiff import write_geotiff

    _, img = loop_city()
    frame = MapFrame((0.5, 0.0, 390_000.0, 0.0, -0.5, 5_820_000.0), "EPSG:32633", "m")
    write_geotiff(tmp_path / "city.tif", img, frame)
    args = build_parser().parse_args(["view", str(tmp_path / "city.tif"), "--inpaint", "telea",
                                      "--samples", "3"])
    image, read_frame = read_photo(args.image)
    v = build_viewer(image, read_frame, parse_perception_options(args), image_path=args.image,
                     models=pipeline.Models(segmenter=FakeSegmenter()))
    info = v.info()
    assert info["image"]["name"] == "city.tif" and info["frame"]["crs"] == "EPSG:32633"
    assert (v.metres_per_pixel, v.metres_per_pixel_source) == (0.5, "geotiff")
    assert list(v.perceptions) == ["inpaint"] and v.perceptions["inpaint"].samples == 3
    assert v.inputs["image_sha256"] and v.risks[0] == pipeline.DEFAULT_RISK
    assert 13.3 < v.where((0, 0))["lon"] < 13.5


def test_compare_serves_every_perception(tmp_path):
    from skyroute.cli import build_parser
    from skyroute.cli.options import parse_perception_options, read_photo
    from skyroute.cli.view import build_viewer
    from skyroute.io.images import write_png

    _, img = loop_city()
    write_png(tmp_path / "city.png", img)
    args = build_parser().parse_args(["view", str(tmp_path / "city.png"), "--compare",
                                      "--samples", "3"])
    image, frame = read_photo(args.image)
    fake = FakeSegmenter(unsure_on_short_way())
    v = build_viewer(image, frame, parse_perception_options(args), image_path=args.image,
                     compare=True, models=pipeline.Models(segmenter=fake, amodal=fake))
    assert list(v.perceptions) == ["amodal", "inpaint", "raw"]  # the default first
    assert v.perceptions["inpaint"].inpainter == "pconv"
    c = TestClient(create_app(v), base_url="http://127.0.0.1")
    assert [p["name"] for p in c.get("/api/info").json()["perceptions"]] == list(v.perceptions)
    for name in v.perceptions:
        status, d = route(c, start=cell_param(START), goal=cell_param(GOAL), perception=name)
        assert status == 200 and d["perception"] == name and d["cells"][0] == list(START)
    # a photo the out-of-domain check flags: the default ran raw, which comes first
    from dataclasses import replace

    from skyroute.perception.ood import OODScore

    class Flagged(FakeSegmenter):
        def predict(self, image, **kw):
            return replace(super().predict(image, **kw),
                           ood=OODScore(score=1.6, threshold=0.5, windows=16))

    w = build_viewer(image, frame, parse_perception_options(args), image_path=args.image,
                     compare=True, models=pipeline.Models(segmenter=Flagged(), amodal=fake))
    assert list(w.perceptions) == ["raw", "amodal", "inpaint"]
    assert w.perceptions["raw"].chosen_by.startswith("auto: raw")
    from skyroute.web.viewer import describe

    assert "the default, auto: raw, because" in describe(w.perceptions["raw"])
    assert "default" not in describe(w.perceptions["amodal"])

