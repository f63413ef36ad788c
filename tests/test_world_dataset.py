"""Synthetic datasets (`make_dataset`), seed ranges and the world's CLI commands (the
reader's tests are in test_datasets.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from skyroute.classes import classes_json
from skyroute.cli import main
from skyroute.datasets import read_dataset, scene_name, seeds
from skyroute.errors import SkyrouteError
from skyroute.world.dataset import make_dataset


def test_dataset_writes_the_class_table_and_a_manifest(tmp_path):
    assert make_dataset(tmp_path, [7, 8], size=32, progress=False) == [scene_name(7),
                                                                      scene_name(8)]
    assert json.loads((tmp_path / "classes.json").read_text()) == json.loads(classes_json())
    manifest = json.loads((tmp_path / "dataset.json").read_text())
    assert manifest["count"] == 2 and manifest["size"] == 32 and manifest["seeds"] == [7, 8]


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


def test_cli_dataset_make(tmp_path, capsys):
    out = tmp_path / "cli_ds"
    code = main(["dataset", "make", "--out", str(out), "--count", "2", "--seed", "5",
                 "--size", "48", "--quiet"])
    assert code == 0
    ds = read_dataset(out)
    assert ds.names == (scene_name(5), scene_name(6))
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
