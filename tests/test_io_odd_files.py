"""Odd but ordinary input files (issue 32, case 6): an EXIF-rotated photo, a photo from a
pipe or /dev/stdin, /dev/zero where a file is expected, and route.csv's precision for a
raster in degrees. The networks of `plan` are the contract-keeping fake (conftest.py)."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import threading

import numpy as np
import pytest
from PIL import Image

from skyroute.cli import main
from skyroute.errors import SkyrouteError
from skyroute.io.files import MAX_INPUT_BYTES, read_input, regular_file
from skyroute.io.frames import MapFrame
from skyroute.io.images import read_image
from skyroute.io.routes import route_csv, route_geojson


def run(capsys, *args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def _exif(orientation: int) -> Image.Exif:
    exif = Image.Exif()
    exif[0x0112] = orientation  # Orientation
    return exif


@pytest.mark.parametrize("orientation, turn", [
    (1, lambda a: a),
    (3, lambda a: np.rot90(a, 2)),
    (6, lambda a: np.rot90(a, -1)),  # the sensor's rows, to be turned 90° clockwise
    (8, lambda a: np.rot90(a, 1)),
])
def test_an_exif_orientation_is_read_as_a_viewer_shows_it(tmp_path, orientation, turn):
    stored = np.random.default_rng(0).integers(0, 256, (20, 40, 3), dtype=np.uint8)
    path = tmp_path / "phone.png"  # PNG keeps the pixels exact; JPEG below for the size
    Image.fromarray(stored).save(path, exif=_exif(orientation))
    np.testing.assert_array_equal(read_image(path), turn(stored))
    Image.fromarray(stored).save(tmp_path / "phone.jpg", exif=_exif(orientation))
    assert read_image(tmp_path / "phone.jpg").shape == turn(stored).shape


def test_a_point_shown_in_a_rotated_photo_is_inside_it(tmp_path, capsys, fake, city):
    """A 64x64 city stored as 64x32 sideways halves would not do: a 96x64 photo stored
    sideways (64 wide, 96 high once turned), and a goal only the upright photo holds."""
    _, img = city[0], np.asarray(Image.open(city[0]))
    upright = np.concatenate([img, img[:32]], axis=0)  # 96 rows, 64 columns
    path = tmp_path / "sideways.jpg"
    Image.fromarray(np.rot90(upright, 1).copy()).save(path, exif=_exif(6), quality=95)
    rc, _, err = run(capsys, "plan", path, "--start", "12,30", "--goal", "90,12",
                     "--samples", "2", "--out", tmp_path / "o", "--quiet")
    assert rc == 0, err
    assert json.loads((tmp_path / "o/summary.json").read_text())["route"]["goal"] == [90, 12]


def _feed_fifo(path, data: bytes) -> threading.Thread:
    def write():
        with open(path, "wb") as f:
            f.write(data)

    t = threading.Thread(target=write, daemon=True)
    t.start()
    return t


def test_a_photo_from_a_pipe_is_read_once(tmp_path, capsys, fake, city):
    import os

    data = city[0].read_bytes()
    fifo = tmp_path / "photo.png"
    os.mkfifo(fifo)
    writer = _feed_fifo(fifo, data)
    rc, out, err = run(capsys, "plan", fifo, "--start", "12,30", "--goal", "52,52",
                       "--samples", "2", "--out", tmp_path / "o")
    writer.join(timeout=10)
    assert rc == 0, err
    summary = json.loads((tmp_path / "o/summary.json").read_text())
    assert summary["inputs"]["image"] == str(fifo)  # the name given, not the copy's
    assert summary["inputs"]["image_sha256"] == hashlib.sha256(data).hexdigest()


def test_regular_file_copies_a_stream_and_removes_the_copy(tmp_path):
    import os

    fifo = tmp_path / "in"
    os.mkfifo(fifo)
    writer = _feed_fifo(fifo, b"abc")
    with regular_file(fifo, "image file") as path:
        assert path != fifo and path.is_file() and path.read_bytes() == b"abc"
    writer.join(timeout=10)
    assert not path.exists()
    plain = tmp_path / "plain"
    plain.write_bytes(b"x")
    with regular_file(plain, "image file") as path:
        assert path == plain
    assert plain.exists()


def test_dev_zero_is_refused_at_the_cap():
    with pytest.raises(SkyrouteError, match=r"image file is too large \(over 4096 bytes\)"):
        read_input("/dev/zero", "image file", max_bytes=4096)
    assert MAX_INPUT_BYTES >= 4096 * 4096 * 4  # an uncompressed 4096² RGBA image fits


def test_dev_zero_as_the_photo_is_one_line(tmp_path, capsys, fake):
    rc, _, err = run(capsys, "plan", "/dev/zero", "--start", "1,1", "--goal", "2,2",
                     "--out", tmp_path / "o")
    assert rc == 2 and err.count("\n") == 1
    assert f"image file is too large (over {MAX_INPUT_BYTES} bytes): /dev/zero" in err
    assert not (tmp_path / "o").exists()


def test_csv_keeps_neighbouring_waypoints_apart_in_degrees():
    frame = MapFrame((1e-6, 0.0, 55.27, 0.0, -1e-6, 25.2), "EPSG:4326", "degree")
    cells = np.array([[0, 0], [0, 1], [1, 2], [2, 2]])
    rows = list(csv.DictReader(io.StringIO(route_csv(cells, frame, 0.1))))
    xy = [(r["x"], r["y"]) for r in rows]
    assert len(set(xy)) == len(xy)
    geo = json.loads(route_geojson(cells, frame))["features"][0]["geometry"]["coordinates"]
    decimals = max(len(str(v).split(".")[1]) for p in geo for v in p)
    assert all(len(r["x"].split(".")[1]) >= decimals for r in rows)
    np.testing.assert_allclose([float(r["x"]) for r in rows], [p[0] for p in geo], atol=1e-9)
