import csv
import io
import json
import math

import numpy as np
import pytest

from skyroute.errors import SkyrouteError
from skyroute.io.frames import MapFrame
from skyroute.io.routes import route_csv, route_geojson, step_lengths, to_json


def test_local_frame_matches_ros_map_frame():
    # ROS map_server: pixel (row, col) centre is at x = (col+.5)·res, y = (H-row-.5)·res
    f = MapFrame.local(height=10, resolution=0.5)
    xy = f.cells_to_xy(np.array([[9, 0], [0, 3], [4, 7]]))
    assert np.allclose(xy, [[0.25, 0.25], [1.75, 4.75], [3.75, 2.75]])
    for (x, y), cell in zip(xy, [(9, 0), (0, 3), (4, 7)], strict=True):
        assert f.xy_to_cell(x, y) == cell
    assert f.lower_left(10) == (0.0, 0.0) and f.north_up and f.pixel_size == 0.5


def test_rotated_frame_inverse():
    t = (0.3, 0.1, 500.0, 0.1, -0.3, 900.0)
    f = MapFrame(t, "EPSG:32633", "m")
    rng = np.random.default_rng(0)
    cells = rng.integers(0, 200, (20, 2))
    for (x, y), cell in zip(f.cells_to_xy(cells), cells, strict=True):
        assert f.xy_to_cell(x, y) == tuple(cell)
    assert not f.north_up


def test_bad_resolution():
    with pytest.raises(SkyrouteError, match="positive number of metres, got 0.0"):
        MapFrame.local(10, 0.0)
    with pytest.raises(SkyrouteError, match="positive number of metres, got nan"):
        MapFrame.local(10, float("nan"))


def test_step_lengths():
    cells = np.array([[0, 0], [0, 1], [1, 2], [2, 2]])
    assert np.allclose(step_lengths(cells), [0, 1, 1 + math.sqrt(2), 2 + math.sqrt(2)])


def test_geojson_rfc7946_local():
    cells = np.array([[5, 0], [4, 1], [4, 2]])
    doc = json.loads(route_geojson(cells, MapFrame.local(6, 2.0), {"cost": 3.5}))
    assert doc["type"] == "FeatureCollection" and "crs" not in doc
    (feat,) = doc["features"]
    geom = feat["geometry"]
    assert geom["type"] == "LineString" and len(geom["coordinates"]) == 3
    assert geom["coordinates"][0] == [1.0, 1.0] and geom["coordinates"][2] == [5.0, 3.0]
    assert feat["properties"]["cost"] == 3.5 and "local" in feat["properties"]["coordinate_frame"]
    xs = [c[0] for c in geom["coordinates"]]
    ys = [c[1] for c in geom["coordinates"]]
    assert doc["bbox"] == [min(xs), min(ys), max(xs), max(ys)]


def test_geojson_wgs84_frame_gives_lon_lat_order():
    # a raster already in WGS84: x is longitude, y latitude
    f = MapFrame((0.001, 0.0, 13.0, 0.0, -0.001, 52.5), "EPSG:4326", "degree")
    doc = json.loads(route_geojson(np.array([[0, 0], [10, 20]]), f))
    (lon0, lat0), (lon1, lat1) = doc["features"][0]["geometry"]["coordinates"]
    assert lon0 == pytest.approx(13.0005) and lat0 == pytest.approx(52.4995)
    assert lon1 == pytest.approx(13.0205) and lat1 == pytest.approx(52.4895)


def test_single_cell_route_is_still_a_linestring():
    doc = json.loads(route_geojson(np.array([[3, 3]]), MapFrame.local(6, 1.0)))
    coords = doc["features"][0]["geometry"]["coordinates"]
    assert len(coords) == 2 and coords[0] == coords[1]


def test_no_nan_or_infinity_tokens():
    text = to_json({"a": float("inf"), "b": [np.float64("nan"), 1.0], "c": np.int64(3)})
    assert json.loads(text) == {"a": "inf", "b": ["nan", 1.0], "c": 3}


def test_csv_columns_and_distance():
    cells = np.array([[2, 0], [1, 1], [1, 2]])
    rows = list(csv.DictReader(io.StringIO(route_csv(cells, MapFrame.local(3, 0.5), 0.5))))
    assert [int(r["row"]) for r in rows] == [2, 1, 1]
    assert float(rows[1]["x"]) == pytest.approx(0.75) and float(rows[1]["y"]) == pytest.approx(0.75)
    assert float(rows[-1]["distance_m"]) == pytest.approx(0.5 * (1 + math.sqrt(2)), abs=1e-4)
    rows = list(csv.DictReader(io.StringIO(route_csv(cells, MapFrame.local(3, 0.5)))))
    assert float(rows[-1]["distance_px"]) == pytest.approx(1 + math.sqrt(2), abs=1e-4)


def test_bad_cells():
    with pytest.raises(SkyrouteError, match='needs \\(N,2\\) cells with N >= 1'):
        route_csv(np.zeros((0, 2)), MapFrame.local(3, 1.0))
