"""The edges of every command (issue 14): each case is one line `skyroute: error: …` on
stderr, exit 2, no traceback, nothing left behind. The networks of `plan` are the
contract-keeping fake (fixtures `fake` and `city` in conftest.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from PIL import Image

from fakes import FILES
from skyroute import limits
from skyroute.cli import main
from skyroute.errors import SkyrouteError
from skyroute.io import weights
from skyroute.io.outdir import PREFIX, StagedDir
from skyroute.world import Camera

TESTS = Path(__file__).resolve().parent


def run(capsys, *args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line_error(rc, err, match):
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("skyroute: error: "), err
    assert match in lines[0], lines[0]
    assert "Traceback" not in err


def plan_args(image, *extra, out):
    return ["plan", image, "--start", "12,30", "--goal", "52,52", "--inpaint", "none",
            "--samples", "2", "--out", out, *extra]


# --------------------------------------------------------------------------- plan options

BAD_OPTIONS = [
    (["--samples", "1000000000"], "--samples must be <= 1000"),
    (["--kernel", "100000000"], "--kernel must be <= 8193"),
    (["--seed", "999999999999999999999999"], "--seed must be <= 18446744073709551615"),
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--resolution", "1e308"], "--resolution must be <= 10000"),
    (["--resolution", "1e-320"], "--resolution must be >= 0.0001"),
    (["--resolution", "nan"], "--resolution must be a finite number"),
    (["--lam", "1e300"], "lambda must be a finite number in 0..1e+09"),
    (["--lam", "-1e3"], "lambda must be"),  # argparse would take -1e3 for an option
    (["--start", "-5,-5"], "start (-5, -5) is outside the image"),
    (["--start=-5,-5"], "start (-5, -5) is outside the image"),
    (["--goal", "-1,3"], "goal (-1, 3) is outside the image"),
    (["--out", ""], "output folder name is empty"),
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["--samples"], "argument --samples: expected one argument"),
    # issue 32: a device read without end is refused at the size cap
    (["--costs", "/dev/zero"], "costs file is too large (over 1048576 bytes): /dev/zero"),
    (["--camera", "/dev/zero"], "camera file is too large (over 1048576 bytes): /dev/zero"),
    (["--mask", "/dev/zero", "--inpaint", "telea"],
     "mask file is too large (over 268435456 bytes): /dev/zero"),
]


@pytest.mark.parametrize("extra, match", BAD_OPTIONS, ids=[" ".join(b[0]) for b in BAD_OPTIONS])
def test_bad_plan_options(tmp_path, capsys, fake, city, monkeypatch, extra, match):
    monkeypatch.chdir(tmp_path)  # so that --out "" would show up here
    rc, out, err = run(capsys, *plan_args(city[0], out=tmp_path / "o"), *extra)
    one_line_error(rc, err, match)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["city.png"]
    assert fake.calls == []  # refused before any network ran


def test_missing_required_option_is_one_line(tmp_path, capsys, city):
    rc, out, err = run(capsys, "plan", city[0], "--goal", "1,1")
    one_line_error(rc, err, "give the start as --start ROW,COL or as --start-xy X,Y")


def test_largest_seed_and_extreme_resolutions_are_accepted(tmp_path, capsys, fake, city):
    for i, extra in enumerate((["--seed", str(limits.MAX_SEED)], ["--resolution", "1e4"],
                               ["--resolution", "1e-4"])):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no overflow warning from numpy
            rc, out, err = run(capsys, *plan_args(city[0], *extra, out=tmp_path / f"o{i}"))
        assert rc == 0, err
        summary = json.loads((tmp_path / f"o{i}" / "summary.json").read_text())
        assert np.isfinite(summary["route"]["length_m"]) and summary["route"]["length_m"] > 0


def test_the_largest_seed_seeds_the_real_networks():
    from skyroute.occlusion.inpainter import dropout_stream
    from skyroute.perception import load_segmenter

    # the inpainter's dropout: the words torch's generator draws from the same seed
    words = dropout_stream(limits.MAX_SEED).random_raw(3)
    torch_draws = torch.rand(3, generator=torch.Generator().manual_seed(limits.MAX_SEED))
    np.testing.assert_array_equal(torch_draws.numpy(), (words & 0xFFFFFF) * 2.0 ** -24)
    img = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    seg = load_segmenter("default")
    a = seg.predict(img, samples=2, seed=limits.MAX_SEED)
    b = seg.predict(img, samples=2, seed=limits.MAX_SEED)
    np.testing.assert_array_equal(a.mean_probs, b.mean_probs)


def test_camera_too_low_is_one_line(tmp_path, capsys, fake, city):
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"altitude_m": 0.001, "fov_deg": 60, "size": 64}))
    rc, out, err = run(capsys, *plan_args(city[0], "--camera", cam, out=tmp_path / "o"))
    one_line_error(rc, err, "the --camera's metres per pixel must be >= 0.0001")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("camera, match", [
    ({"altitude_m": 100, "fov_deg": 60, "size": True}, "size must be a whole number of pixels"),
    ({"altitude_m": 100, "fov_deg": 60, "size": "64"}, "size must be a whole number of pixels"),
    ({"altitude_m": 100, "fov_deg": 60, "size": 64.7}, "size must be a whole number of pixels"),
    ({"altitude_m": 100, "fov_deg": 60, "size": 512},
     "the --camera is for 512x512 photos, this photo is 64x64"),
], ids=["true", "string", "fraction", "another-photo"])
def test_a_camera_that_is_not_this_photos_is_refused(tmp_path, capsys, fake, city, camera,
                                                       match):
    """A camera's size is the photo's side in pixels; another photo's camera would give
    another photo's metres per pixel (lengths 8x off here), so it is refused, not used."""
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(camera))
    rc, out, err = run(capsys, *plan_args(city[0], "--camera", cam, out=tmp_path / "o"))
    one_line_error(rc, err, match)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("camera, extra", [
    ({"altitude_m": 100, "fov_deg": 60, "size": 64.0}, []),  # a whole number, written so
    ({"altitude_m": 100, "fov_deg": 60, "size": 512}, ["--resolution", "0.25"]),
], ids=["size-64.0", "lengths-from-resolution"])
def test_a_camera_is_taken_where_its_size_is_this_photos_or_unused(tmp_path, capsys, fake,
                                                                    city, camera, extra):
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(camera))
    rc, out, err = run(capsys, *plan_args(city[0], "--camera", cam, *extra,
                                          out=tmp_path / "o"))
    assert rc == 0, err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["inputs"]["metres_per_pixel_source"] == ("--resolution" if extra
                                                            else "camera")


def _deep_json(depth: int = 100_000) -> str:
    return "[" * depth


@pytest.mark.parametrize("option, name, text, match", [
    ("--camera", "cam.json", _deep_json(), "is not valid JSON"),
    ("--costs", "c.toml", "road = " + "[" * 5000 + "]" * 5000 + "\n", "is not valid TOML"),
], ids=["camera", "costs"])
def test_deeply_nested_input_files_are_one_line(tmp_path, capsys, fake, city, option, name,
                                                text, match):
    """Python's parsers recurse: a file nested deep enough to exhaust the stack is a bad
    file like any other (one line naming it), not a RecursionError traceback."""
    (tmp_path / name).write_text(text)
    rc, out, err = run(capsys, *plan_args(city[0], option, tmp_path / name,
                                          out=tmp_path / "o"))
    one_line_error(rc, err, match)
    assert str(tmp_path / name) in err
    assert not (tmp_path / "o").exists()


def test_deeply_nested_card_mapping_and_dataset_files_are_one_line(tmp_path, capsys):
    from skyroute.datasets.colourmasks import read_mapping
    from skyroute.datasets.folder import check_classes_file

    (tmp_path / "m.toml").write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(SkyrouteError, match="is not valid TOML"):
        read_mapping(tmp_path / "m.toml")
    (tmp_path / "classes.json").write_text(_deep_json())
    with pytest.raises(SkyrouteError, match="is not valid JSON"):
        check_classes_file(tmp_path / "classes.json")
    w = weights.save_weights({"w": torch.ones(3)}, tmp_path / "m.safetensors", {})
    w.with_suffix(".json").write_text(_deep_json())
    with pytest.raises(SkyrouteError, match="is not valid JSON"):
        weights.load_weights(w)


def test_a_card_of_the_wrong_kind_is_refused_when_loaded(tmp_path):
    from fakes import tiny_segmenter_file
    from skyroute.perception.load import load_segmenter

    for field, value, match in (("classes", 5, "classes must be a list of class names"),
                                ("gsd_range_m", [1.0, -2.0], "gsd_range_m must be two numbers"),
                                ("gsd_range_m", "abc", "gsd_range_m must be two numbers")):
        w = tiny_segmenter_file(tmp_path / f"w-{field}.safetensors")
        card = json.loads(w.with_suffix(".json").read_text())
        card[field] = value
        w.with_suffix(".json").write_text(json.dumps(card))
        with pytest.raises(SkyrouteError, match=match):
            load_segmenter(w)


def test_dataset_make_remakes_a_scene_whose_record_is_malformed(tmp_path, capsys):
    """Resuming into a folder: a scene record that is not what `dataset make` writes is
    made again, not a traceback."""
    args = ["dataset", "make", "--out", tmp_path / "d", "--count", "1", "--seed", "0",
            "--size", "32", "--quiet"]
    assert run(capsys, *args)[0] == 0
    record = tmp_path / "d" / "scenes" / "0000000.json"
    good = record.read_text()
    for bad in ("[1]", '{"seed": 0, "camera": null}', _deep_json()):
        record.write_text(bad)
        rc, out, err = run(capsys, *args)
        assert rc == 0, err
        assert record.read_text() == good


@pytest.mark.parametrize("make_bad, match", [
    (lambda d: d / "afile" / "w.safetensors", "afile is a file, not a folder"),
    (lambda d: d, "is a folder, not a file"),
], ids=["under-a-file", "a-folder"])
def test_training_refuses_an_unwritable_out_before_it_trains(tmp_path, capsys, make_bad,
                                                             match):
    """Training writes --out at its end: a path it could not write is refused first, in
    words that name it (not a temporary file's name, not after the run)."""
    (tmp_path / "afile").write_text("x")
    out = make_bad(tmp_path)
    rc, _, err = run(capsys, "train", "segment", "--data", tmp_path / "no-such-data",
                     "--out", out, "--epochs", "1")
    one_line_error(rc, err, match)


def test_an_unwritable_json_is_refused_before_the_evaluation(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    rc, _, err = run(capsys, "evaluate", "segment", "--data", tmp_path / "no-such-data",
                     "--json", tmp_path / "afile" / "r.json")
    one_line_error(rc, err, "afile is a file, not a folder")


@pytest.mark.parametrize("text, match", [
    ("road = 1e308\n", "must be >= 0 and <= 1e+06 (or inf: lethal), got 1e+308"),
    ("vegetation = 1000001\n", "<= 1e+06"),
    ("[costs]\nroad = 2\n[colours]\nroad = 3\n", "unknown entry 'colours' beside [costs]"),
    ("[cost]\nroad = 2\n", "unknown table [cost]"),
    # issue 32: strings are refused, not converted; the refused number is printed exactly
    ('road = "5"\n', "the cost of 'road' must be a number or inf, got '5'"),
    ('road = "inf"\n', "the cost of 'road' must be a number or inf, got 'inf'"),
    ("vegetation = 1000000.0000001\n", "got 1000000.0000001"),
    ("vegetation = nan\n", "got nan"),
])
def test_bad_costs_files(tmp_path, capsys, fake, city, text, match):
    (tmp_path / "c.toml").write_text(text)
    fake.predict = _never  # refused before any network runs
    rc, out, err = run(capsys, *plan_args(city[0], "--costs", tmp_path / "c.toml",
                                          out=tmp_path / "o"))
    one_line_error(rc, err, match)
    assert not (tmp_path / "o").exists()


def _never(*a, **k):
    raise AssertionError("a network ran")


def test_largest_cost_is_accepted(tmp_path, capsys, fake, city):
    (tmp_path / "c.toml").write_text("vegetation = 1e6\nbuilding = inf\n")
    rc, out, err = run(capsys, *plan_args(city[0], "--costs", tmp_path / "c.toml",
                                          out=tmp_path / "o"))
    assert rc == 0, err
    cost = json.loads((tmp_path / "o" / "summary.json").read_text())["route"]["cost"]
    assert np.isfinite(cost)


def test_oversize_mask_is_one_line_without_pillow_warning(tmp_path, capsys, fake, city):
    Image.new("1", (10000, 10000)).save(tmp_path / "m.png")  # 10⁸ pixels, 12 kB
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # Pillow's DecompressionBombWarning must not leak
        rc, out, err = run(capsys, *plan_args(city[0], "--mask", tmp_path / "m.png",
                                              "--inpaint", "telea", out=tmp_path / "o"))
    one_line_error(rc, err, "mask is too large")
    assert "DecompressionBomb" not in err and not (tmp_path / "o").exists()


def test_job_too_large_for_the_memory_is_refused(tmp_path, capsys, fake, monkeypatch):
    big = tmp_path / "big.png"
    Image.new("RGB", (4096, 4096), (128, 64, 128)).save(big, compress_level=1)
    # 1000 samples of 4096² need about 15 GB: refused on a machine with 4 GB left
    monkeypatch.setattr(limits, "available_bytes", lambda: 4 << 30)
    rc, out, err = run(capsys, "plan", big, "--start", "10,10", "--goal", "20,20",
                       "--inpaint", "none", "--samples", "1000",
                       "--out", tmp_path / "o")
    one_line_error(rc, err, "not enough memory: segmenting 4096x4096 pixels with 1000 MC")
    assert fake.calls == [] and not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- memory


def test_memory_estimates_refuse_what_does_not_fit(monkeypatch):
    from skyroute.occlusion.inpainter import Inpainter
    from skyroute.occlusion.pconv import build
    from skyroute.perception.memory import predict_bytes
    from skyroute.perception.network import NetConfig, SegNet
    from skyroute.perception.predict import Segmenter
    from skyroute.planning import plan_path

    small = predict_bytes((512, 512), 20)
    assert predict_bytes((512, 512), 40) > small > predict_bytes((256, 256), 20)
    assert predict_bytes((512, 512), 20, keep_samples=True) > small
    monkeypatch.setattr(limits, "SMALL_JOB_BYTES", 0)
    monkeypatch.setattr(limits, "available_bytes", lambda: 1000)
    img = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    seg = Segmenter(SegNet(NetConfig(widths=(4, 4, 8, 8, 8), branch_width=4)))
    with pytest.raises(SkyrouteError, match="not enough memory: segmenting 32x32 pixels"):
        seg.predict(img, samples=3, seed=0)
    hole = np.zeros((32, 32), bool)
    hole[8:16, 8:16] = True
    with pytest.raises(SkyrouteError, match="not enough memory: inpainting 32x32"):
        Inpainter.from_module(build()).inpaint(img, hole, seed=0)
    with pytest.raises(SkyrouteError, match="not enough memory: planning on a 32x40"):
        plan_path(np.ones((32, 40)), (0, 0), (5, 5))
    monkeypatch.setattr(limits, "available_bytes", lambda: None)  # unknown: not refused
    assert seg.predict(img, samples=2, seed=0).labels.shape == (32, 32)


def test_available_memory_is_read():
    have = limits.available_bytes()
    assert have is None or have > 0


# --------------------------------------------------------------------------- kernels


def test_square_dilation_is_opencvs_for_every_side():
    import cv2

    from skyroute.occlusion.masks import _dilate_square

    rng = np.random.default_rng(0)
    for h, w in ((5, 7), (16, 16), (9, 4)):
        for side in range(1, 2 * max(h, w) + 6):
            img = (rng.random((h, w)) < 0.08).astype(np.uint8)
            want = cv2.dilate(img, np.ones((side, side), np.uint8)) > 0
            np.testing.assert_array_equal(_dilate_square(img, side), want)


def test_huge_kernels_need_no_memory():
    from fakes import loop_city
    from skyroute.occlusion.masks import auto_mask, kernel_from_camera

    lab, _ = loop_city()
    whole = auto_mask(lab, kernel=2 * 64 + 1)
    assert whole.any()
    t = time.perf_counter()
    np.testing.assert_array_equal(auto_mask(lab, kernel=10**8), whole)
    low = Camera(0.001, 60.0, 64)  # 1 mm up: the geometry asks for a kernel of millions
    assert kernel_from_camera(low) > 10**6
    np.testing.assert_array_equal(auto_mask(lab, camera=low, lean_height_m=None), whole)
    assert time.perf_counter() - t < 5.0  # not an allocation of 10¹⁶ bytes


# --------------------------------------------------------------------------- SIGTERM, staging


def test_sigterm_during_plan_cleans_up(tmp_path, capsys, fake, city, monkeypatch):
    real = fake.predict

    def term_then_predict(*a, **k):
        os.kill(os.getpid(), signal.SIGTERM)  # delivered while the run is in progress
        return real(*a, **k)

    monkeypatch.setattr(fake, "predict", term_then_predict)
    before = signal.getsignal(signal.SIGTERM)
    rc, out, err = run(capsys, *plan_args(city[0], out=tmp_path / "o"))
    assert rc == 143 and err.strip() == "skyroute: terminated"
    assert not (tmp_path / "o").exists()  # neither the staging folder nor the new folder
    assert signal.getsignal(signal.SIGTERM) == before  # the handler is put back


def test_sigterm_to_the_program_leaves_nothing(tmp_path, city):
    ready = tmp_path / "ready"
    program = f"""
import sys, time
sys.path.insert(0, {str(TESTS)!r})
import skyroute.pipeline.models as models
from skyroute.cli import main
from fakes import FakeSegmenter

class Slow(FakeSegmenter):
    def predict(self, *a, **k):
        open({str(ready)!r}, "w").close()
        time.sleep(60)

models.load_models = lambda inpainter="pconv", **k: models.Models(segmenter=Slow())
sys.exit(main(sys.argv[1:]))
"""
    out = tmp_path / "o"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-c", program,
                             *[str(a) for a in plan_args(city[0], out=out)]],
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 60
        while not ready.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ready.exists(), proc.stderr.read() if proc.poll() is not None else "no start"
        assert [p.name[:len(PREFIX)] for p in out.iterdir()] == [PREFIX]  # staging exists
        proc.send_signal(signal.SIGTERM)
        err = proc.communicate(timeout=30)[1]
    finally:
        proc.kill()
    assert proc.returncode == 143 and err.strip() == "skyroute: terminated"
    assert not out.exists()


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_later_run_removes_stale_staging_folders(tmp_path, capsys, fake, city):
    out = tmp_path / "o"
    out.mkdir()
    stale = out / f"{PREFIX}{_dead_pid()}-abc"  # left by a run that was killed (SIGKILL)
    (stale / "sub").mkdir(parents=True)
    (stale / "route.csv").write_text("half")
    alive = out / f"{PREFIX}{os.getppid()}-xyz"  # a running process's: not ours to take
    alive.mkdir()
    other = out / ".skyroute-staging-notapid"
    other.mkdir()
    rc, o, err = run(capsys, *plan_args(city[0], out=out))
    assert rc == 0, err
    names = {p.name for p in out.iterdir()}
    assert names == FILES | {alive.name, other.name}


def test_stale_staging_is_removed_even_when_the_run_then_fails(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    stale = out / f"{PREFIX}{_dead_pid()}-abc"
    stale.mkdir()
    sd = StagedDir(out).open()
    assert not stale.exists() and sd.staging.name.startswith(f"{PREFIX}{os.getpid()}-")
    sd.abort()
    assert list(out.iterdir()) == []


# --------------------------------------------------------------------------- other commands


def _tiny_movingai(tmp_path, *, map_text=None, scen_name="tiny.map"):
    m = tmp_path / "tiny.map"
    m.write_text(map_text or "type octile\nheight 3\nwidth 4\nmap\n....\n.@@.\n....\n")
    s = tmp_path / "tiny.map.scen"
    # (0,0) to (2,3) around the wall: 5 straight steps (every diagonal would cut the wall)
    s.write_text(f"version 1\n0\t{scen_name}\t4\t3\t0\t0\t3\t2\t5.00000000\n")
    return m, s


def test_movingai_tiny_map_runs(tmp_path, capsys):
    m, s = _tiny_movingai(tmp_path)
    rc, out, err = run(capsys, "movingai", m, s)
    assert rc == 0, err
    assert out.splitlines()[-1].startswith("tiny.map: 1 instances, 0 mismatches")


@pytest.mark.parametrize("extra, map_text, scen_name, match", [
    (["--rtol", "nan"], None, "tiny.map", "argument --rtol: must be a finite number"),
    (["--rtol", "-1"], None, "tiny.map", "argument --rtol: must be >= 0"),
    (["--limit", "0"], None, "tiny.map", "argument --limit: must be >= 1"),
    ([], None, "maps/other.map", "is a scenario for maps/other.map, not for tiny.map"),
    ([], "type octile\nheight 3\nwidth 4\nmap\n....\n.@@..\n....\n", "tiny.map",
     "map row 1 has 5 characters, the header says width 4"),
    ([], "type octile\nheight -3\nwidth 4\nmap\n....\n", "tiny.map",
     "height and width must be >= 1"),
    ([], "type octile\nheight 3\nwidth 4\nmap\n....\n.@X.\n....\n", "tiny.map",
     "map row 1 holds 'X' at column 2, not a Moving AI terrain"),
    ([], "type octile\nheight 3\nwidth 4\nmap\n....\n.@@.\n....\n....\n", "tiny.map",
     "follows the 3 rows the header gives"),
])
def test_movingai_bad_input(tmp_path, capsys, extra, map_text, scen_name, match):
    m, s = _tiny_movingai(tmp_path, map_text=map_text, scen_name=scen_name)
    rc, out, err = run(capsys, "movingai", m, s, *extra)
    one_line_error(rc, err, match)


@pytest.mark.parametrize("line, match", [
    ("0\ttiny.map\t4\t3\t0\t0\t4\t2\t5.0", "outside the 4x3 map"),
    ("0\ttiny.map\t4\t3\t0\t0\t3\t2\tnan", "optimal length must be a finite number"),
    ("0\tother.map\t4\t3\t0\t0\t3\t2\t5.0", "the first for tiny.map"),
    ("0\ttiny.map\t4\t3\t0\t0\t3\t2.5\t5.0", "non-numeric field"),
])
def test_movingai_bad_scenario_lines(tmp_path, line, match):
    from skyroute.planning.movingai import read_scen

    s = tmp_path / "s.scen"
    s.write_text(f"version 1\n0\ttiny.map\t4\t3\t0\t0\t3\t2\t5.0\n{line}\n")
    with pytest.raises(SkyrouteError, match=match):
        read_scen(s)


def test_render_into_an_impossible_folder(tmp_path, capsys):
    rc, out, err = run(capsys, "render", "--seed", "1", "--size", "32", "--out",
                       "/proc/x/fig.png")
    one_line_error(rc, err, "cannot create folder of --out /proc/x")


def test_dataset_onto_an_existing_file(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("mine")
    rc, out, err = run(capsys, "dataset", "make", "--out", f, "--count", "1", "--seed", "0",
                       "--size", "32", "--quiet")
    one_line_error(rc, err, f"cannot use {f} as the dataset folder: it exists and is not a")
    assert f.read_text() == "mine"


EVERY_COMMAND = [
    (["train"], "skyroute train needs one of: segment, calibrate, visible-head, ood, inpaint"),
    (["dataset"], "skyroute dataset needs an ACTION: make"),
    (["train", "segment", "--data", "d", "--out", "x.safetensors", "--epochs", "0"],
     "argument --epochs: must be >= 1"),
    (["train", "segment", "--data", "d", "--out", "x.safetensors", "--lr", "nan"],
     "argument --lr: must be a finite number"),
    (["train", "calibrate", "--weights", "w", "--val", "d", "--out", "x.safetensors",
      "--images", "0"], "argument --images: must be >= 1"),
    (["train", "calibrate", "--weights", "w", "--val", "d", "--out", "x.safetensors",
      "--pixels", "some"], "argument --pixels: invalid choice"),
    (["train", "visible-head", "--weights", "w", "--data", "d", "--val", "d", "--out",
      "x.safetensors", "--crop", "8"], "argument --crop: must be >= 16"),
    (["train", "visible-head", "--weights", "w", "--data", "d", "--val", "d", "--out",
      "x.safetensors"], "weights"),
    (["train", "inpaint", "--data", "d", "--out", "x.safetensors", "--seed", "-3"],
     "argument --seed: must be >= 0"),
    (["train", "inpaint", "--data", "d", "--out", "x.safetensors", "--w-seg", "inf"],
     "argument --w-seg: must be a finite number"),
    (["dataset", "make", "--out", "d", "--count", "1", "--seed", "0", "--size", "100000"],
     "argument --size: must be <= 4096"),
    (["dataset", "make", "--out", "d", "--count", "2", "--seed", str(limits.MAX_SEED)],
     "--seed + --count - 1 must be <="),
    (["dataset", "make", "--out", "", "--count", "1", "--seed", "0"],
     "dataset folder name is empty"),
    (["render", "--seed", "1", "--out", "x.png", "--altitude", "nan"],
     "argument --altitude: must be a finite number"),
    (["render", "--seed", "1", "--out", "x.png", "--altitude", "0"],
     "argument --altitude: must be > 0"),
    (["evaluate", "--out", "r", "--samples", "0"], "argument --samples: must be >= 1"),
    (["evaluate", "--out", "r", "--seed", "999999"], "held-out seeds only"),
    (["evaluate", "--out", "", "--scenes", "1"], "output folder name is empty"),
    (["evaluate"], "give --out DIR"),
    (["evaluate", "segment", "--data", "d", "--samples", "5000"],
     "argument --samples: must be <= 1000"),
    (["evaluate", "inpaint", "--data", "d", "--seed", "1e3"],
     "argument --seed: must be a whole number"),
    (["evaluate", "mask", "--data", "d", "--kernels", "0"], "kernel 0 must be in 1..8193"),
    (["movingai", "a.map", "b.scen", "--limit", "-2"], "argument --limit: must be >= 1"),
    (["demo", "--samples", "100000"], "--samples must be <= 1000"),
    (["demo", "--seed", str(2**64)], "--seed must be <= 18446744073709551615"),
    (["demo", "--out", ""], "output folder name is empty"),
    (["plan", "x.png"], "give the start as --start ROW,COL or as --start-xy X,Y"),
]


@pytest.mark.parametrize("args, match", EVERY_COMMAND, ids=[" ".join(a[0][:3]) + f" {i}"
                                                            for i, a in enumerate(EVERY_COMMAND)])
def test_every_command_keeps_the_error_policy(tmp_path, capsys, monkeypatch, args, match):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run(capsys, *args)
    one_line_error(rc, err, match)
    assert list(tmp_path.iterdir()) == []  # nothing written, not even a folder


def test_system_errors_and_exhausted_memory_are_one_line(tmp_path, capsys, monkeypatch):
    import skyroute.cli.world as wc

    def fail(error):
        def handler(args):
            raise error
        return handler

    for error, match in ((OSError(28, "No space left on device", "fig.png"),
                          "No space left on device: fig.png"),
                         (MemoryError(), "out of memory"),
                         (RuntimeError("DefaultCPUAllocator: can't allocate memory: you tried "
                                       "to allocate 10 bytes"), "out of memory")):
        monkeypatch.setattr(wc, "_render", fail(error))
        rc, out, err = run(capsys, "render", "--seed", "1", "--out", tmp_path / "f.png")
        one_line_error(rc, err, match)
    monkeypatch.setattr(wc, "_render", fail(RuntimeError("a bug")))
    with pytest.raises(RuntimeError, match="a bug"):  # a bug still shows its traceback
        main(["render", "--seed", "1", "--out", str(tmp_path / "f.png")])


# --------------------------------------------------------------------------- weights


def _saved(tmp_path, state, config, name="w"):
    path = weights.save_weights(state, tmp_path / f"{name}.safetensors", {"config": config})
    return path


def test_card_without_a_valid_checksum(tmp_path):
    path = weights.save_weights({"w": torch.ones(3)}, tmp_path / "m.safetensors", {})
    card = json.loads(path.with_suffix(".json").read_text())
    for bad in (None, 5, "abc", "g" * 64):
        card["sha256"] = bad
        path.with_suffix(".json").write_text(json.dumps(card))
        with pytest.raises(SkyrouteError, match="has no valid sha256"):
            weights.load_weights(path)


def test_cards_with_absurd_sizes_allocate_nothing(tmp_path):
    from skyroute.occlusion import load_inpainter
    from skyroute.occlusion.pconv import build
    from skyroute.perception import load_segmenter
    from skyroute.perception.network import NetConfig, SegNet

    seg_state = SegNet().state_dict()
    for i, cfg in enumerate(({**NetConfig().to_dict(), "widths": [10**9] * 5},
                             {**NetConfig().to_dict(), "branch_width": 10**12})):
        path = _saved(tmp_path, seg_state, cfg, f"s{i}")
        with pytest.raises(SkyrouteError, match="segmenter weights: the"):
            load_segmenter(path)
    path = _saved(tmp_path, build().state_dict(), {"channels": [10**9] * 5}, "inpainter-x")
    with pytest.raises(SkyrouteError, match="the weights do not fit|describes no valid"):
        load_inpainter(path)


def test_every_shipped_weight_file_is_pinned():
    shipped = {p.stem: weights.sha256_of(p) for p in weights.WEIGHTS_DIR.glob("*.safetensors")}
    assert shipped and shipped == weights.SHIPPED_SHA256


def test_a_changed_shipped_file_with_a_changed_card_is_refused(tmp_path, monkeypatch):
    import shutil

    for suffix in (".safetensors", ".json"):
        shutil.copy(weights.WEIGHTS_DIR / f"segmenter-default{suffix}", tmp_path)
    monkeypatch.setattr(weights, "WEIGHTS_DIR", tmp_path)
    tensors, card = weights.load_weights("segmenter-default")  # the copy is the shipped file
    path = tmp_path / "segmenter-default.safetensors"
    data = bytearray(path.read_bytes())
    data[-8] ^= 0xFF  # one weight changed
    path.write_bytes(bytes(data))
    card["sha256"] = weights.sha256_of(path)  # and a card that matches it
    path.with_suffix(".json").write_text(json.dumps(card))
    with pytest.raises(SkyrouteError, match="is not the shipped file"):
        weights.load_weights("segmenter-default")


# --------------------------------------------------------------------------- fuzz


def _png(rng_seed: int, h: int, w: int, mode: str = "RGB") -> bytes:
    import io

    rng = np.random.default_rng(rng_seed)
    shape = (h, w, 3) if mode == "RGB" else (h, w)
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 256, shape, dtype=np.uint8), mode=mode).save(buf, "PNG")
    return buf.getvalue()


def mostly(good, bad):
    """Mostly a good value (so that runs get far), one time in six anything."""
    return st.integers(0, 5).flatmap(lambda i: bad if i == 0 else good)


numbers = st.one_of(st.integers(-3, 70).map(str), st.floats(allow_nan=True).map(str),
                    st.sampled_from(["", "x", "1e3", "-0", "inf", "1e400", "2" * 30]))
pairs = mostly(st.tuples(st.integers(0, 63), st.integers(0, 63)).map(lambda p: f"{p[0]},{p[1]}"),
               st.one_of(st.tuples(st.integers(-6, 70), st.integers(-6, 70)).map(
                   lambda p: f"{p[0]},{p[1]}"), st.text("0123456789,;.-e x", max_size=8)))
files = st.one_of(
    st.builds(lambda s, h, w: ("png", _png(s, h, w)), st.integers(0, 9), st.integers(8, 70),
              st.integers(8, 70)),
    st.builds(lambda s: ("png", _png(s, 64, 64, "L")), st.integers(0, 9)),
    st.binary(max_size=40).map(lambda b: ("bytes", b)))
option_values = {
    "--lam": mostly(st.floats(0, 1e5).map(str), numbers),
    "--samples": mostly(st.integers(1, 4).map(str), numbers),
    "--seed": mostly(st.integers(0, 2**64 - 1).map(str), st.integers(-1, 2**66).map(str)),
    "--kernel": mostly(st.integers(1, 200).map(str), st.integers(-1, 10**5).map(str)),
    "--resolution": mostly(st.floats(1e-4, 1e4).map(str), numbers),
    "--alpha": mostly(st.floats(0.01, 1).map(str), numbers),
    "--risk": mostly(st.sampled_from(["mean-var", "cvar"]), st.just("max")),
    "--inpaint": mostly(st.sampled_from(["none", "telea", "mean", "patch", "navier-stokes"]),
                        st.just("x")),
    "--coords": mostly(st.just("pixel"), st.sampled_from(["map", "geo"])),
}
flags = st.lists(st.sampled_from(["--snap", "--trees", "--vehicles", "--quiet"]),
                 unique=True, max_size=4)
costs_text = st.lists(st.one_of(
    st.builds("{} = {}".format, st.sampled_from(["road", "building", "vegetation", "lava"]),
              st.sampled_from(["1", "0", "inf", "1e308", "-2", "nan", "'x'", "[1]", "1e6"])),
    st.sampled_from(["[costs]", "[other]", "= =", "road = 1\nroad = 2"])), max_size=4)
cameras = st.sampled_from([
    '{"altitude_m": 100, "fov_deg": 60, "size": 64}', '{"altitude_m": 30, "fov_deg": 90, '
    '"size": 64}', '{"altitude_m": 0.001, "fov_deg": 60, "size": 64}', '{"altitude_m": -1}',
    "[]", "{", '{"camera": {}}'])


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(image=mostly(st.just(("city", b"")), files), start=pairs, goal=pairs,
       options=st.dictionaries(st.sampled_from(sorted(option_values)), st.none(), max_size=5),
       data=st.data(), flag_list=flags,
       costs=mostly(st.none(), costs_text),
       mask=mostly(st.none(), st.one_of(files, st.just(("device", "/dev/zero")))),
       camera=mostly(st.none(), cameras),
       out_kind=mostly(st.just("new"), st.sampled_from(["existing", "file", "empty"])))
def test_fuzz_plan_keeps_the_promise(tmp_path, capsys, fake, city, image, start, goal,
                                     options, data, flag_list, costs, mask, camera, out_kind):
    """Exit 0 with every file, or exit 2 with one line; never a traceback, never a
    half-written output folder."""
    work = Path(tempfile.mkdtemp(dir=tmp_path))
    if image[0] == "city":
        img = city[0]
    else:
        img = work / "in.png"
        img.write_bytes(image[1])
    args = ["plan", str(img), "--start", start, "--goal", goal]
    for name in options:
        args += [name, data.draw(option_values[name], label=name)]
    args += flag_list
    for flag, content in (("--costs", None if costs is None else "\n".join(costs)),
                          ("--mask", None if mask is None else mask[1]), ("--camera", camera)):
        if flag == "--mask" and mask is not None and mask[0] == "device":
            args += [flag, mask[1]]  # a stream without end: refused at the size cap
        elif content is not None:
            p = work / flag.strip("-")
            p.write_bytes(content.encode() if isinstance(content, str) else content)
            args += [flag, str(p)]
    out = work / "out"
    if out_kind == "existing":
        out.mkdir()
        (out / "mine.txt").write_text("keep")
    elif out_kind == "file":
        out.write_text("a file")
    if out_kind != "empty":
        args += ["--out", str(out)]
    else:
        args += ["--out", ""]
    capsys.readouterr()
    rc = main(args)
    stdout, err = capsys.readouterr()
    event(f"exit {rc}" + (f": {err.strip()[17:60]}" if rc == 2 else ""))
    assert "Traceback" not in err + stdout
    assert rc in (0, 2), (args, err)
    if rc == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("skyroute: error: "), (args, err)
    if out_kind == "file":
        assert out.read_text() == "a file"
        return
    if out_kind == "empty":
        assert rc == 2
        return
    hidden = [p.name for p in out.iterdir() if p.name.startswith(".")] if out.exists() else []
    assert hidden == []  # no staging folder left
    if rc == 0:
        names = {p.name for p in out.iterdir()}
        assert names == FILES | ({"mine.txt"} if out_kind == "existing" else set())
    elif out_kind == "new":
        assert not out.exists()
    else:
        assert [p.name for p in out.iterdir()] == ["mine.txt"]


def test_sigterm_between_two_renames_leaves_nothing(tmp_path, monkeypatch):
    import skyroute.io.outdir as outdir
    from skyroute.cli import Terminated

    real, calls = os.replace, []

    def replace_then_term(src, dst):
        calls.append(dst)
        if len(calls) == 3:
            raise Terminated
        real(src, dst)

    sd = StagedDir(tmp_path / "o").open()
    for name in ("a", "b", "c", "d"):
        sd.write_text(name, name)
    monkeypatch.setattr(outdir.os, "replace", replace_then_term)
    with pytest.raises(Terminated):
        sd.commit()
    assert len(calls) == 3 and not (tmp_path / "o").exists()


@pytest.mark.parametrize("risk", ["expected", "mean-var", "cvar"])
def test_the_memory_estimate_is_what_the_run_keeps(tmp_path, capsys, fake, city, monkeypatch,
                                                   risk):
    """Issue 32, case 8: cvar keeps no MC sample (its estimate is not the kept samples'),
    and a plan whose estimate exceeds what is available is refused before it starts."""
    from skyroute.cli.options import plan_bytes
    from skyroute.perception.memory import predict_bytes

    shape = (4096, 4096)
    need = plan_bytes(shape, 1000, risk)
    assert need < predict_bytes(shape, 1000, keep_samples=True) / 10  # no sample kept
    assert need >= predict_bytes(shape, 1000)
    assert plan_bytes(shape, 1, "cvar") > plan_bytes(shape, 1, "mean-var")  # its cost map
    small = (64, 64)
    monkeypatch.setattr(limits, "SMALL_JOB_BYTES", 0)
    monkeypatch.setattr(limits, "available_bytes", lambda: plan_bytes(small, 2, risk) - 1)
    rc, _, err = run(capsys, *plan_args(city[0], "--risk", risk, out=tmp_path / "o"))
    one_line_error(rc, err, f"not enough memory: segmenting 64x64 pixels with 2 MC samples "
                            f"and its {risk} cost map")
    assert fake.calls == [] and not (tmp_path / "o").exists()
    monkeypatch.setattr(limits, "available_bytes", lambda: 2 * plan_bytes(small, 2, risk))
    rc, _, err = run(capsys, *plan_args(city[0], "--risk", risk, out=tmp_path / "o"))
    assert rc == 0, err


def test_the_cost_maps_peak_is_within_its_estimate():
    """`RISK_BYTES_PER_PX` bounds what building each cost map allocates (tracemalloc)."""
    import tracemalloc
    from types import SimpleNamespace

    import skyroute.pipeline as pipeline
    from skyroute import planning
    from skyroute.classes import NUM_CLASSES
    from skyroute.cli.options import RISK_BYTES_PER_PX

    rng = np.random.default_rng(0)
    h = w = 256
    p = rng.random((NUM_CLASSES, h, w)).astype(np.float32)
    p /= p.sum(axis=0)
    band = SimpleNamespace(prediction=SimpleNamespace(
        mean_probs=p, uncertainty=rng.random((h, w)).astype(np.float32) * 1e-3,
        labels=p.argmax(axis=0).astype(np.uint8)))
    for risk in planning.RISKS:
        tracemalloc.start()
        pipeline.risk_cost(band, 1000.0, risk)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak <= 1.1 * RISK_BYTES_PER_PX[risk] * h * w, risk
