"""`skyroute plan`: every output file, and every kind of bad input (one line, exit 2, no
partial files). The networks are replaced by the contract-keeping fake of
test_pipeline_fakes (fixtures `fake` and `city` in conftest.py; the real networks:
test_pipeline_real.py)."""

import csv
import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from fakes import FILES, loop_city, plan, unsure_on_short_way
from skyroute import planning
from skyroute.cli import main
from skyroute.io.rosmap import LETHAL, CostScale, costs_from_values, decode_pgm, parse_costmap_yaml


def test_writes_every_file(tmp_path, capsys, fake, city):
    path, lab = city
    out = tmp_path / "out"
    rc, stdout, err = plan(capsys, path, "--start", "12,30", "--goal", "52,52", "--lam", "1000",
                           "--inpaint", "telea", "--samples", "6", "--resolution", "0.5",
                           "--out", out)
    assert rc == 0, err
    assert {p.name for p in out.iterdir()} == FILES
    assert "route: cost" in stdout
    summary = json.loads((out / "summary.json").read_text())
    route = summary["route"]
    assert summary["inputs"]["lam"] == 1000.0 and summary["inputs"]["inpainter"] == "telea"
    assert summary["inputs"]["metres_per_pixel"] == 0.5
    assert route["start"] == [12, 30] and route["goal"] == [52, 52]
    assert route["length_m"] == pytest.approx(route["length_px"] * 0.5)
    assert summary["models"]["segmenter"]["name"] == "fake-segmenter"
    assert {"read", "segment", "inpaint", "cost", "plan", "write"} <= set(summary["timings_s"])
    assert summary["mask_fraction"] > 0

    rows = list(csv.DictReader(io.StringIO((out / "route.csv").read_text())))
    cells = np.array([[int(r["row"]), int(r["col"])] for r in rows])
    assert tuple(cells[0]) == (12, 30) and tuple(cells[-1]) == (52, 52)
    assert len(cells) == route["waypoints"]
    assert float(rows[-1]["distance_m"]) == pytest.approx(route["length_m"], abs=1e-3)
    # the cautious route (lambda 1000) keeps away from the uncertain stretch
    assert not unsure_on_short_way()[cells[:, 0], cells[:, 1]].any()

    gj = json.loads((out / "route.geojson").read_text())
    coords = gj["features"][0]["geometry"]["coordinates"]
    assert len(coords) == len(cells)
    assert coords[0] == pytest.approx([(30 + 0.5) * 0.5, (64 - 12 - 0.5) * 0.5])
    assert float(rows[0]["x"]) == pytest.approx(coords[0][0])

    y = parse_costmap_yaml((out / "costmap.yaml").read_text())
    assert y["image"] == "costmap.pgm" and y["resolution"] == 0.5
    values = decode_pgm((out / "costmap.pgm").read_bytes())
    assert values.shape == lab.shape and (values < LETHAL).all()
    scale = CostScale(summary["costmap"]["cost_min"], summary["costmap"]["cost_max"])
    back = costs_from_values(values, scale)
    # the route's cost on the map a robot would load is close to what the planner used
    assert planning.route_cost(cells, back) == pytest.approx(route["cost"], rel=0.02)
    # roads (cheap) are darker than vegetation (dear) in the PGM
    assert values[lab == 0].mean() < values[lab == 3].mean()

    png = np.asarray(Image.open(out / "route.png"))
    assert png.shape == (64, 64, 3)
    assert (png != np.asarray(Image.open(path))).any()
    assert np.asarray(Image.open(out / "panels.png")).shape[1] > 3 * 64


def test_quiet_prints_nothing(tmp_path, capsys, fake, city):
    rc, out, err = plan(capsys, city[0], "--start", "12,30", "--goal", "52,52", "--inpaint",
                        "none", "--samples", "2", "--out", tmp_path / "o", "--quiet")
    assert rc == 0 and out == "" and err == ""
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["inputs"]["metres_per_pixel_source"] == "assumed"
    assert summary["inputs"]["orthographic"] is False and set(fake.nadirs) == {"centre"}
    fake.nadirs.clear()  # an orthophoto: a network with a lean field reads no lean
    rc, _, err = plan(capsys, city[0], "--start", "12,30", "--goal", "52,52", "--samples",
                      "2", "--out", tmp_path / "o2", "--quiet", "--orthographic")
    assert rc == 0, err
    summary = json.loads((tmp_path / "o2" / "summary.json").read_text())
    assert summary["inputs"]["orthographic"] is True and set(fake.nadirs) == {None}


def test_snap_moves_and_says_so(tmp_path, capsys, fake, city):
    (tmp_path / "c.toml").write_text("building = inf\n")
    rc, out, err = plan(capsys, city[0], "--start", "19,24", "--goal", "52,52", "--inpaint",
                        "none", "--samples", "2", "--costs", tmp_path / "c.toml", "--snap",
                        "--out", tmp_path / "o")
    assert rc == 0, err
    assert "start moved from (19, 24)" in err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["route"]["start"] == [14, 24] and summary["inputs"]["snap"] is True
    assert summary["notes"] and summary["inputs"]["class_costs"]["building"] == "inf"


def _assert_one_line_error(rc, out, err, match):
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("skyroute: error: "), err
    assert match in lines[0], lines[0]
    assert "Traceback" not in err


BAD = [
    # (description, extra files, args after IMAGE replaced by path, expected message)
    ("missing image", {}, ["{tmp}/nope.png", "--start", "1,1", "--goal", "2,2"], "not found"),
    ("non-image", {"t.png": b"hello"}, ["{tmp}/t.png", "--start", "1,1", "--goal", "2,2"],
     "not an image"),
    ("start outside", {}, ["{img}", "--start", "64,3", "--goal", "52,52"], "outside the image"),
    ("goal outside", {}, ["{img}", "--start", "12,30", "--goal", "5,-1"], "outside the image"),
    ("start not numbers", {}, ["{img}", "--start", "a,b", "--goal", "52,52"], "--start"),
    ("start one number", {}, ["{img}", "--start", "12", "--goal", "52,52"], "row,col"),
    ("negative lambda", {}, ["{img}", "--start", "12,30", "--goal", "52,52", "--lam", "-1"],
     "lambda must be"),
    ("lambda not a number", {}, ["{img}", "--start", "12,30", "--goal", "52,52", "--lam", "x"],
     "--lam"),
    ("unknown class", {"c.toml": b"bridge = 2\n"},
     ["{img}", "--start", "12,30", "--goal", "52,52", "--costs", "{tmp}/c.toml"],
     "unknown class 'bridge'"),
    ("invalid toml", {"c.toml": b"road = = 2\n"},
     ["{img}", "--start", "12,30", "--goal", "52,52", "--costs", "{tmp}/c.toml"],
     "not valid TOML"),
    ("lethal start", {"c.toml": b"building = inf\n"},
     ["{img}", "--start", "19,24", "--goal", "52,52", "--costs", "{tmp}/c.toml"], "lethal"),
    ("unreachable goal", {"c.toml": b"vegetation = inf\n"},
     ["{img}", "--start", "12,30", "--goal", "31,31", "--costs", "{tmp}/c.toml"], "no route"),
    ("unknown inpainter", {}, ["{img}", "--start", "1,1", "--goal", "2,2", "--inpaint", "x"],
     "--inpaint"),
    ("unknown risk", {}, ["{img}", "--start", "1,1", "--goal", "2,2", "--risk", "max"],
     "--risk"),
    ("zero samples", {}, ["{img}", "--start", "1,1", "--goal", "2,2", "--samples", "0"],
     "--samples"),
    ("map coords on a PNG", {}, ["{img}", "--start", "1,1", "--goal", "2,2", "--coords", "map"],
     "georeferenced"),
    ("bad camera file", {"cam.json": b"{nope"},
     ["{img}", "--start", "1,1", "--goal", "2,2", "--camera", "{tmp}/cam.json"], "camera"),
]


@pytest.mark.parametrize("name, files, args, match", BAD, ids=[b[0] for b in BAD])
def test_bad_input(tmp_path, capsys, fake, city, name, files, args, match):
    for fname, data in files.items():
        (tmp_path / fname).write_bytes(data)
    out = tmp_path / "out"
    args = [a.format(tmp=tmp_path, img=city[0]) for a in args]
    rc, stdout, err = plan(capsys, *_with_defaults(args), "--out", out)
    _assert_one_line_error(rc, stdout, err, match)
    assert not out.exists()  # nothing left behind, not even the folder


def _with_defaults(args):
    args = list(args)
    if "--inpaint" not in args:
        args += ["--inpaint", "none"]
    if "--samples" not in args:
        args += ["--samples", "2"]
    return args


def test_truncated_image(tmp_path, capsys, fake, city):
    data = city[0].read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    rc, out, err = plan(capsys, tmp_path / "cut.png", "--start", "1,1", "--goal", "2,2",
                        "--out", tmp_path / "o")
    _assert_one_line_error(rc, out, err, "truncated or corrupt")
    assert not (tmp_path / "o").exists()


def test_failure_leaves_an_existing_folder_as_it_was(tmp_path, capsys, fake, city):
    out = tmp_path / "o"
    out.mkdir()
    (out / "route.csv").write_text("old")
    (tmp_path / "c.toml").write_text("vegetation = inf\n")
    rc, o, err = plan(capsys, city[0], "--start", "12,30", "--goal", "31,31", "--costs",
                      tmp_path / "c.toml", "--inpaint", "none", "--samples", "2", "--out", out)
    _assert_one_line_error(rc, o, err, "no route")
    assert [p.name for p in out.iterdir()] == ["route.csv"]
    assert (out / "route.csv").read_text() == "old"


def test_error_while_writing_leaves_nothing(tmp_path, capsys, fake, city, monkeypatch):
    from skyroute.io.outdir import StagedDir

    real = StagedDir.write_bytes
    written = []

    def disk_full_on_third(self, name, data):
        if len(written) == 2:
            raise OSError(28, "No space left on device")
        written.append(name)
        real(self, name, data)

    monkeypatch.setattr(StagedDir, "write_bytes", disk_full_on_third)
    out = tmp_path / "o"
    rc, o, err = plan(capsys, city[0], "--start", "12,30", "--goal", "52,52", "--inpaint",
                      "none", "--samples", "2", "--out", out)
    _assert_one_line_error(rc, o, err, "No space left on device")
    assert len(written) == 2 and not out.exists()


def test_output_folder_not_writable(tmp_path, capsys, fake, city, monkeypatch):
    (tmp_path / "file").write_text("")
    rc, out, err = plan(capsys, city[0], "--start", "12,30", "--goal", "52,52",
                        "--out", tmp_path / "file")
    _assert_one_line_error(rc, out, err, "not a folder")
    rc, out, err = plan(capsys, city[0], "--start", "12,30", "--goal", "52,52",
                        "--out", tmp_path / "file" / "sub")
    _assert_one_line_error(rc, out, err, "cannot write to output folder")
    import tempfile

    def deny(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkdtemp", deny)
    rc, out, err = plan(capsys, city[0], "--start", "12,30", "--goal", "52,52",
                        "--out", tmp_path / "ro")
    _assert_one_line_error(rc, out, err, "not writable")
    assert fake.calls == []  # refused before any network ran
    assert sorted(p.name for p in tmp_path.iterdir()) == ["city.png", "file"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_output_folder_read_only(tmp_path, capsys, fake, city):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        rc, out, err = plan(capsys, city[0], "--start", "12,30", "--goal", "52,52", "--out", ro)
        _assert_one_line_error(rc, out, err, "not writable")
    finally:
        ro.chmod(0o700)


def test_error_as_a_program_has_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "skyroute.cli", "plan", str(tmp_path / "x.png"),
                        "--start", "1,1", "--goal", "2,2", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "not found" in r.stderr
    assert not (tmp_path / "o").exists()


def test_geotiff_map_coordinates(tmp_path, capsys, fake):
    pytest.importorskip("rasterio", reason="GeoTIFF support is the optional [geo] extra")
    from skyroute.io.frames import MapFrame
    from skyroute.io.geotiff import write_geotiff

    lab, img = loop_city()
    frame = MapFrame((0.5, 0.0, 390_000.0, 0.0, -0.5, 5_820_000.0), "EPSG:32633", "m")
    write_geotiff(tmp_path / "city.tif", img, frame)
    sx, sy = frame.cells_to_xy(np.array([[12, 30]]))[0]
    gx, gy = frame.cells_to_xy(np.array([[52, 52]]))[0]
    out = tmp_path / "o"
    rc, o, err = plan(capsys, tmp_path / "city.tif", "--coords", "map", "--start", f"{sx},{sy}",
                      "--goal", f"{gx},{gy}", "--inpaint", "none", "--samples", "2",
                      "--out", out)
    assert rc == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["route"]["start"] == [12, 30] and summary["route"]["goal"] == [52, 52]
    assert summary["inputs"]["metres_per_pixel_source"] == "geotiff"
    assert set(fake.nadirs) == {None}  # a georeferenced GeoTIFF is an orthomosaic
    assert summary["inputs"]["orthographic"] is True  # as used, not only as asked
    lon, lat = json.loads((out / "route.geojson").read_text())["features"][0]["geometry"][
        "coordinates"][0]
    assert 13.3 < lon < 13.5 and 52.4 < lat < 52.6
    y = parse_costmap_yaml((out / "costmap.yaml").read_text())
    assert y["origin"][:2] == [390_000.0, 5_820_000.0 - 64 * 0.5] and y["resolution"] == 0.5
    rc, o, err = plan(capsys, tmp_path / "city.tif", "--coords", "map", "--start", "0,0",
                      "--goal", f"{gx},{gy}", "--out", tmp_path / "o2")
    _assert_one_line_error(rc, o, err, "outside the raster")


def test_progress_only_on_a_terminal(tmp_path, fake, city, monkeypatch):
    class Tty(io.StringIO):
        def isatty(self):
            return True

    for quiet, expect in ((False, True), (True, False)):
        err = Tty()
        monkeypatch.setattr(sys, "stderr", err)
        args = ["plan", str(city[0]), "--start", "12,30", "--goal", "52,52", "--inpaint",
                "telea", "--samples", "2", "--out", str(tmp_path / f"o{quiet}")]
        assert main(args + (["--quiet"] if quiet else [])) == 0
        text = err.getvalue()
        assert ("segmenting" in text and "inpainting" in text and "writing" in text) == expect
        if quiet:
            assert text == ""


@pytest.mark.parametrize("mode", ["amodal", "raw", "inpaint"])
def test_every_perception_writes_every_file(tmp_path, capsys, fake, city, mode):
    path, _ = city
    out = tmp_path / mode
    rc, _, err = plan(capsys, path, "--start", "12,30", "--goal", "52,52", "--perception",
                      mode, "--risk", "expected", "--samples", "4", "--out", out)
    assert rc == 0, err
    assert {p.name for p in out.iterdir()} == FILES
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["perception"] == mode
    assert summary["inputs"]["risk"] == "expected"
    assert summary["inputs"]["inpainter"] == ("pconv" if mode == "inpaint" else "none")
    geo = json.loads((out / "route.geojson").read_text())
    assert geo["features"][0]["properties"]["perception"] == mode


@pytest.mark.parametrize("args, match", [
    (["--perception", "xray"], "unknown perception"),
    (["--perception", "amodal", "--inpaint", "telea"], "only used with perception 'inpaint'"),
    (["--perception", "raw", "--trees"], "need --perception inpaint"),
    (["--perception", "amodal", "--kernel", "31"], "need --perception inpaint"),
    (["--risk", "worst"], "--risk must be one of"),
])
def test_bad_perception_options(tmp_path, capsys, fake, city, args, match):
    path, _ = city
    rc, _, err = plan(capsys, path, "--start", "12,30", "--goal", "52,52", *args,
                      "--out", tmp_path / "o")
    assert rc == 2 and match in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists() and fake.calls == []


def test_the_default_routes_a_real_photo_on_the_segmenter(tmp_path, capsys):
    """The example Dubai photo is out of domain for the amodal network (it has seen no real
    photo): the default (auto) plans on the segmenter's labels, and says so."""
    from pathlib import Path

    photo = Path(__file__).resolve().parents[1] / "examples/dubai.jpg"
    runs = {}
    for mode in (None, "amodal"):
        out = tmp_path / str(mode)
        extra = [] if mode is None else ["--perception", mode]
        assert main(["plan", str(photo), "--start-xy", "131,451", "--goal-xy", "392,510",
                     "--samples", "2", "--out", str(out), *extra]) == 0
        runs[mode] = (json.loads((out / "summary.json").read_text()), capsys.readouterr().err)
    auto, err = runs[None]
    assert auto["inputs"]["perception"] == "raw" and auto["in_domain"] is False
    assert auto["inputs"]["perception_chosen_by"].startswith("auto: raw, because the photo "
                                                             "looks unlike the synthetic city")
    assert auto["notes"][0].startswith("perception auto ran raw")
    assert "note: perception auto ran raw" in err
    forced, err = runs["amodal"]
    assert forced["inputs"]["perception"] == "amodal"
    assert forced["inputs"]["perception_chosen_by"] is None
    assert "perception auto" not in err and not any("auto" in n for n in forced["notes"])
