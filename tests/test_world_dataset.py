"""Dataset folders, seed ranges and the world's CLI commands."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from skyroute.classes import classes_json
from skyroute.cli import main
from skyroute.errors import SkyrouteError
from skyroute.world import make_scene, seeds
from skyroute.world.dataset import make_dataset, read_dataset, scene_name


def test_dataset_roundtrip(tmp_path):
    names = make_dataset(tmp_path / "ds", [7, 8], size=64, progress=False)
    assert names == [scene_name(7), scene_name(8)]
    ds = read_dataset(tmp_path / "ds")
    assert len(ds) == 2 and ds.names == names
    for i, seed in enumerate((7, 8)):
        s, x = make_scene(seed, 64), ds.load(i)
        for f in ("image", "labels", "ortho_image", "ortho_labels", "ground_labels",
                  "occluded"):
            assert np.array_equal(getattr(s, f), getattr(x, f)), f
        assert np.allclose(s.heights, x.heights, atol=0.006)
        assert x.camera == s.camera and x.seed == seed
        assert np.array_equal(x.hidden_ground, s.hidden_ground)
    assert json.loads((tmp_path / "ds" / "classes.json").read_text()) == json.loads(
        classes_json())
    manifest = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert manifest["count"] == 2 and manifest["size"] == 64


def test_dataset_resumes_without_rewriting(tmp_path):
    make_dataset(tmp_path, [3], size=48, progress=False)
    img = tmp_path / "images" / f"{scene_name(3)}.png"
    before = img.stat().st_mtime_ns
    make_dataset(tmp_path, [3, 4], size=48, progress=False)
    assert img.stat().st_mtime_ns == before
    assert len(read_dataset(tmp_path)) == 2


def test_dataset_rewrites_scenes_made_with_other_options(tmp_path):
    make_dataset(tmp_path, [3], size=48, progress=False)
    before = read_dataset(tmp_path).load(0)
    make_dataset(tmp_path, [3], size=48, progress=False, altitude_m=150.0)
    after = read_dataset(tmp_path).load(0)
    assert after.camera.altitude_m == 150.0 != before.camera.altitude_m
    assert not np.array_equal(after.image, before.image)


def test_incomplete_scene_is_not_listed(tmp_path):
    make_dataset(tmp_path, [3, 4], size=48, progress=False)
    (tmp_path / "scenes" / f"{scene_name(4)}.json").unlink()  # as if killed mid-scene
    assert read_dataset(tmp_path).names == [scene_name(3)]


def _user_dataset(root, label_value=2):
    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    (root / "classes.json").write_text(classes_json())
    rgb = np.random.default_rng(0).integers(0, 255, (20, 30, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(root / "images" / "a.png")
    Image.fromarray(np.full((20, 30), label_value, np.uint8)).save(root / "labels" / "a.png")
    return rgb


def test_users_own_data_has_only_images_and_labels(tmp_path):
    rgb = _user_dataset(tmp_path)
    x = read_dataset(tmp_path).load(0)
    assert np.array_equal(x.image, rgb) and (x.labels == 2).all()
    assert x.ground_labels is None and x.occluded is None and x.camera is None
    assert x.hidden_ground is None


def test_bad_datasets_are_refused(tmp_path):
    with pytest.raises(SkyrouteError, match="images"):
        read_dataset(tmp_path / "nothing")
    _user_dataset(tmp_path / "bad", label_value=9)
    with pytest.raises(SkyrouteError, match="ids must be"):
        read_dataset(tmp_path / "bad").load(0)
    _user_dataset(tmp_path / "wrong")
    table = json.loads(classes_json())
    table["classes"][0]["name"] = "asphalt"
    (tmp_path / "wrong" / "classes.json").write_text(json.dumps(table))
    with pytest.raises(SkyrouteError, match="asphalt"):
        read_dataset(tmp_path / "wrong")


def test_seed_ranges_are_disjoint():
    assert seeds.split_of(0) == "train" and seeds.split_of(99_999) == "train"
    assert seeds.split_of(100_000) == "val" and seeds.split_of(250_000) == "test"
    assert seeds.split_of(1_000_000) == "outside"
    assert seeds.split_of(500_000) == "unassigned"
    assert list(seeds.seeds("test", 3)) == [200_000, 200_001, 200_002]
    assert not set(seeds.TRAIN) & set(seeds.VAL)
    with pytest.raises(SkyrouteError, match="split 'test' has 100000 seeds"):
        seeds.seeds("test", 200_000)


def test_training_refuses_held_out_seeds_unless_allowed():
    ok = [0, 99_999, 100_000, 199_999, 300_000, 999_999]  # train, val, unassigned
    assert seeds.check_training_seeds(ok, "data") == 0
    assert seeds.check_training_seeds(None, "data") == 0  # a user's own photos: no seeds
    for bad in (200_000, 299_999, 1_000_000, 2**64 - 1):
        with pytest.raises(SkyrouteError, match=f"held-out seeds \\(e.g. {bad}"):
            seeds.check_training_seeds([*ok, bad], "data")
    assert seeds.check_training_seeds([5, 200_000, 1_000_001], "data", allow=True) == 2


def test_dataset_seeds_are_read_without_the_images(tmp_path):
    make_dataset(tmp_path / "d", [7, 3], size=32, progress=False)
    assert read_dataset(tmp_path / "d").seeds() == [3, 7]  # in the order of the names


def test_cli_dataset_make(tmp_path, capsys):
    out = tmp_path / "cli_ds"
    code = main(["dataset", "make", "--out", str(out), "--count", "2", "--seed", "5",
                 "--size", "48", "--quiet"])
    assert code == 0
    ds = read_dataset(out)
    assert ds.names == [scene_name(5), scene_name(6)]
    assert ds.load(1).seed == 6


def test_cli_render(tmp_path):
    out = tmp_path / "fig.png"
    assert main(["render", "--seed", "3", "--out", str(out), "--size", "64"]) == 0
    with Image.open(out) as im:
        w, h = im.size
    assert w > 4 * h > 0  # five panels side by side


@pytest.mark.parametrize("argv", [
    ["dataset", "make", "--out", "x", "--count", "0", "--seed", "1"],
    ["dataset", "make", "--out", "x", "--count", "1", "--seed", "1", "--size", "0"],
    ["render", "--seed", "1", "--out", "fig.txt"],
    ["render", "--seed", "1", "--out", "fig.png", "--altitude", "10"],
])
def test_cli_bad_arguments_exit_2(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert "skyroute: error:" in capsys.readouterr().err
