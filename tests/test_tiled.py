"""The tiled path (issue 15): disk-backed arrays, windowed input, blending, band-wise cost
maps, coarse-to-fine planning, the COG, and `skyroute plan` on a real Dask LocalCluster
reached through --scheduler (real networks, a small image, few samples)."""

import json
import os

import numpy as np
import pytest
import torch

from skyroute import planning
from skyroute.cli import main
from skyroute.errors import SkyrouteError
from skyroute.io.frames import MapFrame
from skyroute.tiled import perceive as tp
from skyroute.tiled.perceive import perceive_tiled
from skyroute.tiled.plan import coarse_cost, cost_to_scratch, plan_coarse_to_fine
from skyroute.tiled.source import spool_image
from skyroute.tiled.store import Scratch

rasterio = pytest.importorskip("rasterio")
UTM = MapFrame((0.25, 0.0, 500000.0, 0.0, -0.25, 4000000.0), "EPSG:32633", "m")


def test_scratch_maps_rows_and_is_removed_even_on_error():
    with pytest.raises(RuntimeError), Scratch() as s:
        s.create("a", (10, 3, 4), np.float32)
        band = s.rows("a", 2, 5, write=True)
        band[:] = 7.0
        band.flush()
        del band
        full = s.full("a")
        assert full[2:5].min() == 7.0 and full[:2].max() == 0.0 and full[5:].max() == 0.0
        folder = s.dir
        raise RuntimeError("boom")
    assert not folder.exists()


def test_spool_keeps_pixels_and_georeferencing(tmp_path):
    from skyroute.io.geotiff import read_geotiff, write_geotiff
    from skyroute.io.images import read_image, write_png

    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (300, 170, 3), dtype=np.uint8)
    write_geotiff(tmp_path / "a.tif", img, UTM)
    write_png(tmp_path / "a.png", img)
    for name in ("a.tif", "a.png"):
        with Scratch() as s:
            sp = spool_image(tmp_path / name, s)
            assert sp.shape == (300, 170)
            assert np.array_equal(s.full("image"), read_image(tmp_path / name)
                                  if name.endswith("png") else read_geotiff(tmp_path / name)[0])
            if name.endswith("tif"):
                assert sp.frame == read_geotiff(tmp_path / name)[1]
                assert sp.frame.transform == UTM.transform
            else:
                assert sp.frame is None
    # 16-bit data is rescaled by the whole image's range, as the in-memory reader does
    from affine import Affine

    data = rng.integers(100, 40000, (3, 600, 40)).astype(np.uint16)
    with rasterio.open(tmp_path / "b.tif", "w", driver="GTiff", height=600, width=40, count=3,
                       dtype="uint16", crs="EPSG:32633", transform=Affine(*UTM.transform)) as d:
        d.write(data)
    with Scratch() as s:
        spool_image(tmp_path / "b.tif", s)
        assert np.array_equal(s.full("image"), read_geotiff(tmp_path / "b.tif")[0])
    with Scratch() as s, pytest.raises(SkyrouteError, match="not found"):
        spool_image(tmp_path / "missing.tif", s)


@pytest.mark.parametrize(("margin", "mode"), [(0, "amodal"), (8, "amodal"), (8, "raw")])
def test_tiles_blend_seamlessly_and_match_the_in_memory_cut(margin, mode):
    from skyroute.perception.predict import _finish, blend_ramp, tile_starts

    h, w, tile, overlap = 300, 233, 96, 24
    grid = tp.tile_grid((h, w), tile, overlap)
    assert {(g.r0, g.c0) for g in grid} == {(r, c) for r in tile_starts(h, tile, overlap)
                                          for c in tile_starts(w, tile, overlap)}
    assert all(g.r0 % 16 == 0 and g.c0 % 16 == 0 for g in grid)  # the keyed noise's grid
    norm = np.zeros((h, w))
    for g in grid:
        norm[g.r0:g.r1, g.c0:g.c1] += np.outer(blend_ramp(g.r1 - g.r0, overlap, margin),
                                               blend_ramp(g.c1 - g.c0, overlap, margin))
    assert np.allclose(np.outer(tp.coverage(h, tile, overlap, margin),
                                tp.coverage(w, tile, overlap, margin)), norm)
    # tiles that agree where they overlap blend back into exactly the field they came from
    yy, xx = np.mgrid[:h, :w]
    field = np.stack([np.sin(yy / 17.0 + k) + np.cos(xx / 11.0) + 2.5 for k in range(9)])
    field = (field / field.sum(0)).astype(np.float32)
    u = (yy * xx / (h * w)).astype(np.float32)
    ment = (0.5 + 0.4 * np.sin(xx / 9.0)).astype(np.float32)
    stripes = (yy + xx) % 7 < 3
    mask = stripes if mode == "amodal" else None  # raw has no hidden-ground estimate
    with Scratch() as s:
        for name, shape in (("probs", (h, 9, w)), ("u", (h, w)), ("mi", (h, w)),
                            ("mask_sum", (h, w))):
            if name != "mask_sum" or mode == "amodal":
                s.create(name, shape, np.float32)
        for g in grid:
            sl = (slice(g.r0, g.r1), slice(g.c0, g.c1))
            res = {"probs": field[(slice(None), *sl)], "u": u[sl], "ment": ment[sl],
                   "mask": None if mask is None else mask[sl]}
            weighted = tp.weight_tile(res, overlap, margin)  # what a worker sends back
            assert weighted["probs"].flags.c_contiguous
            assert weighted["probs"].shape == (g.r1 - g.r0, 9, g.c1 - g.c0)
            tp._blend(s, g, res, overlap, margin)
        tp._finish(s, (h, w), tile, overlap, mode, margin)
        want = _finish(field, u, ment, None)  # what predict makes of untiled moments
        assert np.allclose(s.full("probs").transpose(1, 0, 2), field, atol=1e-6)
        assert np.allclose(s.full("u"), u, atol=1e-6)
        assert np.allclose(s.full("entropy"), want.entropy, atol=1e-5)
        assert np.allclose(s.full("mi"), want.mutual_information, atol=1e-5)
        assert np.array_equal(s.full("labels"), field.argmax(0))
        assert np.array_equal(s.full("hidden"), np.zeros((h, w), bool) if mask is None
                              else mask)
        # a tile whose maps do not fit this perception's sums (a worker of another version)
        res["mask"] = None if mode == "amodal" else stripes[sl]
        with pytest.raises(SkyrouteError, match="same skyroute installed on every worker"):
            tp._blend(s, grid[-1], res, overlap, margin)


def test_a_discarded_margin_takes_each_pixel_from_the_tile_that_saw_it_in_context():
    from skyroute.perception.predict import MARGIN_WEIGHT, blend_ramp

    ramp = blend_ramp(96, 24, 8)
    assert ramp[:8].max() == MARGIN_WEIGHT and ramp[-8:].max() == MARGIN_WEIGHT
    assert ramp[12] == pytest.approx(4.5 / 8) and ramp[24:-24].min() == 1.0
    # two tiles overlapping by 24 px: in the first/last 8 of the overlap one tile stands
    a, b = np.zeros(96, np.float32), np.ones(96, np.float32)
    total, weight = np.zeros(168), np.zeros(168)
    for start, vals in ((0, a), (72, b)):
        total[start:start + 96] += vals * ramp
        weight[start:start + 96] += ramp
    blended = total / weight
    assert blended[72:80].max() < 1e-5 and blended[88:96].min() > 1 - 1e-5
    assert np.all(np.diff(blended) >= -1e-9)


def test_tile_starts_stay_on_the_network_grid():
    from skyroute.perception.predict import tile_starts

    for size, tile, overlap in ((1000, 512, 128), (1031, 512, 100), (4099, 512, 192),
                                (600, 512, 0)):
        starts = tile_starts(size, tile, overlap)
        assert all(s % 16 == 0 for s in starts) and starts[0] == 0
        ends = [min(s + tile, size) for s in starts]
        assert ends[-1] == size and size - starts[-1] > tile - 16
        assert all(e - s2 >= overlap for e, s2 in zip(ends[:-1], starts[1:], strict=True))


def test_input_tiling_makes_network_sized_tiles():
    assert tp.input_tiling(512, 128, 0, 1.0) == (512, 128, 0)
    assert tp.input_tiling(512, 128, 32, 2.0) == (256, 64, 16)  # a coarse photo, enlarged
    assert tp.input_tiling(512, 128, 0, 0.01)[0] == tp.MAX_INPUT_TILE


@pytest.mark.parametrize("risk", ["mean-var", "expected", "cvar"])
def test_band_cost_map_equals_the_in_memory_one(risk, monkeypatch):
    from types import SimpleNamespace

    from skyroute.pipeline import risk_cost
    from skyroute.tiled import plan as tplan

    monkeypatch.setattr(tplan, "COST_ROWS", 7)  # many bands, a ragged last one
    rng = np.random.default_rng(1)
    p = rng.dirichlet(np.ones(9), size=(40, 31)).transpose(2, 0, 1).astype(np.float32)
    u = rng.random((40, 31)).astype(np.float32) * 1e-3
    pred = SimpleNamespace(mean_probs=p, labels=p.argmax(0).astype(np.uint8), uncertainty=u)
    with Scratch() as s:
        for name, arr in (("probs", p.transpose(1, 0, 2)), ("u", u), ("labels", pred.labels)):
            s.create(name, arr.shape, arr.dtype)
            m = s.rows(name, 0, arr.shape[0], write=True)
            m[:] = arr
            del m
        got = cost_to_scratch(s, lam=500.0, risk=risk, class_costs=None, alpha=0.3)
        want = risk_cost(SimpleNamespace(prediction=pred), 500.0, risk, None, 0.3)
        assert np.array_equal(np.asarray(got), want)


def test_coarse_to_fine_is_a_valid_route_close_to_optimal():
    rng = np.random.default_rng(2)
    cost = np.ones((240, 260))
    cost[rng.random(cost.shape) < 0.3] = 10.0
    cost[100:110, 20:200] = np.inf  # a wall with a way round
    start, goal = (5, 5), (230, 250)
    exact = planning.plan_path(cost, start, goal)
    approx = plan_coarse_to_fine(cost, start, goal, factor=8, segment=6)
    cells = approx.cells
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
    assert np.abs(np.diff(cells, axis=0)).max() <= 1 and np.isfinite(cost[tuple(cells.T)]).all()
    assert approx.cost == pytest.approx(planning.route_cost(cells, cost))
    assert exact.cost <= approx.cost <= 1.10 * exact.cost
    assert coarse_cost(cost, 8).shape == (30, 33)
    near = plan_coarse_to_fine(cost, (1, 1), (6, 4), factor=8)  # both ends in one block
    assert near.cost == pytest.approx(planning.plan_path(cost, (1, 1), (6, 4)).cost, rel=0.2)


def test_cog_keeps_costs_and_georeferencing(tmp_path):
    from skyroute.tiled.outputs import write_cog

    cost = np.random.default_rng(3).random((700, 530)) * 9 + 1
    cost[5:9, 5:9] = np.inf
    with Scratch() as s:
        write_cog(tmp_path / "c.tif", cost, UTM, s)
    with rasterio.open(tmp_path / "c.tif") as d:
        assert d.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        assert d.crs.to_epsg() == 32633 and tuple(d.transform)[:6] == UTM.transform
        assert d.overviews(1)
        assert np.array_equal(d.read(1), cost.astype(np.float32))


def test_plan_on_a_real_local_cluster_through_scheduler(tmp_path, capsys):
    from distributed import LocalCluster

    from skyroute.io.geotiff import write_geotiff
    from skyroute.world import make_scene

    scene = make_scene(200007, size=160)
    write_geotiff(tmp_path / "city.tif", scene.image, UTM)
    out = tmp_path / "out"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster:
        rc = main(["plan", str(tmp_path / "city.tif"), "--start", "10,10", "--goal",
                   "150,150", "--snap", "--samples", "2", "--tile", "64", "--overlap", "16",
                   "--scheduler", cluster.scheduler_address, "--out", str(out)])
    stdout, err = capsys.readouterr()
    assert rc == 0, err
    names = {p.name for p in out.iterdir()}
    assert names == {"route.png", "panels.png", "route.geojson", "route.csv", "costmap.pgm",
                     "costmap.yaml", "summary.json", "costmap.tif"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["tiled"]["scheduler"] == cluster.scheduler_address
    assert summary["inputs"]["tiled"]["workers"] == 1
    assert summary["inputs"]["tiled"]["margin"] == 8  # the default's 32, at most overlap/2
    assert summary["inputs"]["orthographic"] is True  # tiles of an orthomosaic: no lean
    assert summary["frame"]["crs"] == "EPSG:32633"
    assert summary["models"]["amodal"]["name"]
    with rasterio.open(out / "costmap.tif") as d:
        cost = d.read(1).astype(np.float64)
    cells = np.array([[int(v) for v in line.split(",")[1:3]]
                      for line in (out / "route.csv").read_text().splitlines()[1:]])
    assert list(cells[0]) == summary["route"]["start"] and list(cells[-1]) == \
        summary["route"]["goal"]
    # the route is the optimal one on the cost map written (float32 rounding aside)
    best = planning.plan_path(cost, tuple(cells[0]), tuple(cells[-1]))
    assert summary["route"]["cost"] == pytest.approx(best.cost, rel=1e-5)
    assert "route: cost" in stdout
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".skyroute")]


def test_tiled_plan_imports_torch_neither_in_the_client_nor_in_its_workers(tmp_path):
    """On ONNX Runtime the tiled path needs no torch: `import torch` costs 2.5-3.3 s of
    serial time on a 2-core machine (measured: it was 9 % of a 2048² run with 2 workers)."""
    import subprocess
    import sys

    from skyroute.io.geotiff import write_geotiff
    from skyroute.world import make_scene

    write_geotiff(tmp_path / "city.tif", make_scene(200007, size=96).image, UTM)
    program = (
        "import sys\n"
        "from distributed import Client, LocalCluster\n"
        "from skyroute.cli import main\n"
        "with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,\n"
        "                  host='127.0.0.1', dashboard_address='127.0.0.1:0') as cluster,\\\n"
        "        Client(cluster) as client:\n"
        f"    rc = main(['plan', {str(tmp_path / 'city.tif')!r}, '--start', '5,5', '--goal',\n"
        "               '90,90', '--snap', '--samples', '2', '--tile', '64', '--overlap',\n"
        f"               '16', '--quiet', '--out', {str(tmp_path / 'out')!r},\n"
        "               '--scheduler', cluster.scheduler_address])\n"
        "    workers = client.run(lambda: 'torch' in sys.modules)\n"
        "print(rc, 'torch' in sys.modules, sorted(workers.values()))\n"
    )
    out = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip().splitlines()[-1] == "0 False [False]", out.stderr[-2000:]


def test_tiled_refuses_what_it_cannot_do(tmp_path, capsys):
    from skyroute.io.geotiff import write_geotiff

    write_geotiff(tmp_path / "a.tif", np.zeros((64, 64, 3), np.uint8), UTM)
    base = ["plan", str(tmp_path / "a.tif"), "--start", "1,1", "--goal", "60,60", "--tiled",
            "--out", str(tmp_path / "o")]
    for extra, words in ((["--perception", "inpaint"], "does not run tiled"),
                         (["--workers", "0"], "--workers"),
                         (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "one of"),
                         (["--coarse", "1"], "--coarse")):
        assert main(base + extra) == 2
        err = capsys.readouterr().err
        assert words in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


def test_small_images_stay_in_memory(tmp_path):
    import argparse

    from PIL import Image

    from skyroute.cli.tiled import tiled_requested
    from skyroute.io.images import write_png

    write_png(tmp_path / "a.png", np.zeros((64, 64, 3), np.uint8))
    args = argparse.Namespace(image=str(tmp_path / "a.png"), tiled=False, workers=None,
                              scheduler=None, tile=None, overlap=None, coarse=None,
                              perception=None, inpaint=None)
    assert not tiled_requested(args)
    assert tiled_requested(argparse.Namespace(**{**vars(args), "workers": "2"}))
    Image.new("RGB", (2100, 2100)).save(tmp_path / "big.png")
    big = argparse.Namespace(**{**vars(args), "image": str(tmp_path / "big.png")})
    assert tiled_requested(big)
    # the paper's pipeline does not tile: it stays on the in-memory path
    assert not tiled_requested(argparse.Namespace(**{**vars(big), "inpaint": "telea"}))
    assert not tiled_requested(argparse.Namespace(**{**vars(big), "perception": "inpaint"}))


def test_tiled_perception_resamples_and_has_the_in_memory_fields():
    """With a resolution the network resamples each tile into its GSD range and maps it back
    to the tile's pixels, as the in-memory path does with the whole photo; entropy and
    mutual information come from the blended moments."""
    from distributed import Client, LocalCluster

    from skyroute.pipeline import load_models, perceive
    from skyroute.world import make_scene

    image = make_scene(200007, size=192).image
    models = load_models("none", amodal=True)
    fine = 0.125  # m/px: finer than the amodal network's range, shrunk by about 2/3

    def tiled(client, resolution):
        s = Scratch().__enter__()
        s.create("image", image.shape, np.uint8)
        m = s.rows("image", 0, image.shape[0], write=True)
        m[:] = image
        del m
        return perceive_tiled(s, image.shape[:2], client, mode="amodal", samples=2, seed=0,
                              tile=64, overlap=16, resolution=resolution)

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
        got = {r: tiled(client, r).prediction for r in (None, fine)}
    want = {r: perceive(image, samples=2, seed=0, models=models, resolution=r).prediction
            for r in (None, fine)}

    def agree(a, b):
        return float((np.asarray(a.labels) == b.labels).mean())

    assert got[fine].labels.shape == image.shape[:2]
    assert agree(got[fine], want[fine]) > agree(got[fine], want[None]) + 0.01
    assert agree(got[fine], want[fine]) > 0.95 and agree(got[None], want[None]) > 0.95
    for p in got.values():
        ent, mi = np.asarray(p.entropy), np.asarray(p.mutual_information)
        assert ent.shape == mi.shape == image.shape[:2]
        assert np.all(mi >= 0) and np.all(mi <= ent + 1e-6) and ent.max() > 0.1
    assert np.abs(np.asarray(got[fine].entropy) - want[fine].entropy).mean() < \
        np.abs(np.asarray(got[fine].entropy) - want[None].entropy).mean()


def test_tiled_auto_decides_once_for_the_whole_image(monkeypatch):
    """"auto" on the tiled path: the segmenter's out-of-domain score of a few tiles picks
    one mode for every tile (no seams between modes); the result is that mode's."""
    import cv2
    from distributed import Client, LocalCluster

    import skyroute.tiled.perceive as tp
    from skyroute.perception import load_segmenter
    from skyroute.tiled.perceive import choose_mode
    from skyroute.world import make_scene

    rng = np.random.default_rng(0)
    city = make_scene(200007, size=192).image
    photos = {"amodal": city,
              "raw": rng.integers(0, 256, (192, 192, 3), dtype=np.uint8)}  # no city at all

    def spooled(s, image):
        s.create("image", image.shape, np.uint8)
        m = s.rows("image", 0, image.shape[0], write=True)
        m[:] = image
        del m

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
        for want, image in photos.items():
            runs = {}
            for mode in ("auto", want):
                with Scratch() as s:
                    spooled(s, image)
                    p = perceive_tiled(s, image.shape[:2], client, mode=mode, samples=2,
                                       seed=0, tile=64, overlap=16)
                    runs[mode] = (p, np.array(p.prediction.labels))
            got, same = runs["auto"][0], runs[want][0]
            assert got.perception == want and got.chosen_by.startswith(f"auto: {want}")
            assert "choose_mode" in got.timings
            assert bool(got.notes) == (want == "raw")
            assert same.chosen_by is None
            assert np.array_equal(runs["auto"][1], runs[want][1])
        # a fine photo (4x the city's resolution) is scored in windows of network pixels:
        # in input pixels each 64 px window would shrink to 16 px, too little to tell
        fine = cv2.resize(city, (768, 768), interpolation=cv2.INTER_LINEAR)
        sides = []
        grid = tp.tile_grid
        monkeypatch.setattr(tp, "tile_grid",
                            lambda shape, side, ov: sides.append(side) or grid(shape, side, ov))
        with Scratch() as s:
            spooled(s, fine)
            # told it is four times finer than the finest the segmenter was trained at, it
            # is resampled back to the city it was drawn from
            fine_m = load_segmenter().card["gsd_range_m"][0] / 4
            mode, why, _ = choose_mode(s, fine.shape[:2], client, seed=0, tile=64, overlap=16,
                                       resolution=fine_m, nadir=None)
        factor = load_segmenter().resample_factor(fine_m)
        assert factor < 0.5 and sides == [tp.input_tiling(512, 16, 0, factor)[0]]
        assert mode == "amodal", why


def test_plan_gives_the_tiles_the_photos_resolution(tmp_path, monkeypatch):
    """`plan --tiled` hands the tiles what the in-memory `plan` hands `predict`: the
    resolution from --resolution or the GeoTIFF's pixel size; none when it is assumed."""
    import contextlib
    from types import SimpleNamespace

    from skyroute.io.geotiff import write_geotiff
    from skyroute.io.images import write_png

    class Stop(Exception):
        pass

    seen = {}

    @contextlib.contextmanager
    def no_cluster(workers, scheduler):
        yield SimpleNamespace(scheduler_info=lambda: {"workers": {}})

    def record(scratch, shape, client, **kw):
        seen.update(kw)
        raise Stop

    monkeypatch.setattr(tp, "dask_client", no_cluster)
    monkeypatch.setattr(tp, "perceive_tiled", record)
    image = np.zeros((64, 64, 3), np.uint8)
    write_png(tmp_path / "a.png", image)
    write_geotiff(tmp_path / "a.tif", image, UTM)
    for name, extra, want in (("a.png", [], None), ("a.png", ["--resolution", "0.1"], 0.1),
                              ("a.tif", [], 0.25)):
        with pytest.raises(Stop):
            main(["plan", str(tmp_path / name), "--start", "1,1", "--goal", "60,60",
                  "--tiled", "--quiet", "--out", str(tmp_path / "o"), *extra])
        assert seen["resolution"] == want
    # and the nadir: an orthomosaic (georeferenced, or --orthographic) has none, one big
    # photo leans away from its centre
    for name, extra, want in (("a.png", [], (31.5, 31.5)), ("a.tif", [], None),
                              ("a.png", ["--orthographic"], None)):
        with pytest.raises(Stop):
            main(["plan", str(tmp_path / name), "--start", "1,1", "--goal", "60,60",
                  "--tiled", "--quiet", "--out", str(tmp_path / "o"), *extra])
        assert seen["nadir"] == want


def test_a_tile_gets_the_photos_nadir_in_its_own_pixels():
    from skyroute.perception.network import NetConfig, network_input
    from skyroute.tiled.perceive import Window, tile_nadir

    cfg = NetConfig(lean_field=True)
    x = torch.rand(1, 3, 96, 128) * 255
    nadir = (47.5, 63.5)
    whole = network_input(x, cfg, nadir)
    win = Window(32, 96, 64, 128)
    tile = network_input(x[..., win.r0:win.r1, win.c0:win.c1], cfg, tile_nadir(nadir, win))
    torch.testing.assert_close(tile[:, 3:], whole[:, 3:, win.r0:win.r1, win.c0:win.c1])
    assert tile_nadir(None, win) is None


def test_image_size_reads_headers_of_every_kind(tmp_path, monkeypatch):
    """`plan` asks every photo its size: Pillow answers for PNG and JPEG, rasterio for a
    TIFF (and for what Pillow cannot open), and a file that is no image is a one-line
    error."""
    import warnings

    from PIL import Image

    from skyroute.io.frames import MapFrame
    from skyroute.io.geotiff import write_geotiff
    from skyroute.tiled import source
    from skyroute.tiled.source import image_size

    Image.new("RGB", (37, 21)).save(tmp_path / "a.png")
    Image.new("RGB", (40, 30)).save(tmp_path / "a.jpg")
    frame = MapFrame((0.5, 0, 1000, 0, -0.5, 2000), "EPSG:32633")
    write_geotiff(tmp_path / "a.tif", np.zeros((25, 33, 3), np.uint8), frame)
    opened = []
    real_open = source._open_rasterio
    monkeypatch.setattr(source, "_open_rasterio",
                        lambda p: opened.append(p.suffix) or real_open(p))
    assert image_size(tmp_path / "a.png") == (21, 37)
    assert image_size(tmp_path / "a.jpg") == (30, 40)
    assert opened == []  # no rasterio for a PNG or JPEG
    assert image_size(tmp_path / "a.tif") == (25, 33)
    assert opened == [".tif"]
    with monkeypatch.context() as m:  # without rasterio, Pillow reads the TIFF's header
        m.setattr("skyroute.io.geotiff.have_rasterio", lambda: False)
        assert image_size(tmp_path / "a.tif") == (25, 33)
    assert opened == [".tif"]
    (tmp_path / "bad.png").write_bytes(b"not an image")
    with pytest.raises(SkyrouteError) as e:
        image_size(tmp_path / "bad.png")
    assert "bad.png" in str(e.value) and "\n" not in str(e.value)
    # a survey-sized PNG is past Pillow's decompression-bomb limits: no warning for a
    # header, and past the hard limit rasterio answers
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)
    Image.new("RGB", (40, 30)).save(tmp_path / "warn.png")
    Image.new("RGB", (50, 50)).save(tmp_path / "bomb.png")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert image_size(tmp_path / "warn.png") == (30, 40)
        assert image_size(tmp_path / "bomb.png") == (50, 50)


def test_the_local_cluster_keeps_dasks_housekeeping_rare():
    """Issue 32, case 9: Dask's profiler, tick and monitors took about a tenth of a core
    on an idle 2-worker cluster; the local cluster's workers run with `QUIET_DASK`."""
    from skyroute.tiled.cluster import QUIET_DASK, dask_client

    def config():
        import dask

        return {k: dask.config.get(k) for k in QUIET_DASK}

    with dask_client(1) as client:
        seen = list(client.run(config).values())
    assert seen and all(c == QUIET_DASK for c in seen)
