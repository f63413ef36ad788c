import json

import numpy as np
import pytest

from skyroute.errors import SkyrouteError
from skyroute.io.frames import MapFrame
from skyroute.io.routes import route_csv, route_geojson

rasterio = pytest.importorskip("rasterio", reason="GeoTIFF support is the optional [geo] extra")

from skyroute.io.crs import reproject_points  # noqa: E402
from skyroute.io.geotiff import read_geotiff, write_geotiff  # noqa: E402

# UTM zone 33N, 0.5 m pixels, upper-left corner near Berlin
UTM = MapFrame((0.5, 0.0, 390_000.0, 0.0, -0.5, 5_820_000.0), "EPSG:32633", "m")


def test_geotiff_roundtrip_frame(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)
    write_geotiff(tmp_path / "a.tif", img, UTM)
    out, frame = read_geotiff(tmp_path / "a.tif")
    assert np.array_equal(out, img)
    assert frame.transform == pytest.approx(UTM.transform) and "32633" in frame.crs
    assert frame.north_up and frame.units in ("m", "metre", "meter")
    x, y = frame.cells_to_xy(np.array([[10, 20]]))[0]
    assert (x, y) == pytest.approx((390_010.25, 5_819_994.75))
    assert frame.xy_to_cell(x, y) == (10, 20)


def test_geojson_is_wgs84(tmp_path):
    cells = np.array([[0, 0], [39, 59]])
    doc = json.loads(route_geojson(cells, UTM))
    (lon0, lat0), (lon1, lat1) = doc["features"][0]["geometry"]["coordinates"]
    assert 13.3 < lon0 < 13.5 and 52.4 < lat0 < 52.6  # Berlin, [lon, lat] order
    assert lon1 > lon0 and lat1 < lat0  # east and south
    # 59 columns east at 0.5 m is ~29.5 m: at 52.5° N that is ~0.000436° of longitude
    assert (lon1 - lon0) == pytest.approx(29.5 / (111_320 * np.cos(np.radians(lat0))), rel=0.02)
    back = reproject_points(np.array([[lon0, lat0]]), "EPSG:4326", "EPSG:32633")[0]
    assert back == pytest.approx(UTM.cells_to_xy(cells[:1])[0], abs=1e-3)


def test_csv_has_lon_lat():
    text = route_csv(np.array([[0, 0], [1, 1]]), UTM, 0.5)
    header = text.splitlines()[0].split(",")
    assert header[-2:] == ["lon", "lat"]


def test_unreadable_geotiff(tmp_path):
    (tmp_path / "bad.tif").write_bytes(b"II*\x00garbage")
    with pytest.raises(SkyrouteError, match="cannot read GeoTIFF"):
        read_geotiff(tmp_path / "bad.tif")
    with pytest.raises(SkyrouteError, match="not found"):
        read_geotiff(tmp_path / "none.tif")


def test_plain_tiff_has_no_frame(tmp_path, recwarn):
    from PIL import Image

    img = np.random.default_rng(2).integers(0, 256, (20, 30, 3), dtype=np.uint8)
    Image.fromarray(img).save(tmp_path / "plain.tif")
    out, frame = read_geotiff(tmp_path / "plain.tif")
    assert np.array_equal(out, img) and frame is None
    assert not [w for w in recwarn if "georeferenc" in str(w.message).lower()]
