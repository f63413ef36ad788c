"""Dataset folders: the one reader (`datasets.read_dataset`), through both of its faces,
`Dataset.load` (samples with the Scene field names) and the training view
(`datasets.segmentation.open_folder`: `(image, labels)` pairs of one target)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from fakes import make_folder
from skyroute.classes import NUM_CLASSES, classes_json
from skyroute.datasets import read_dataset, scene_name
from skyroute.datasets.segmentation import open_folder, open_folders
from skyroute.errors import SkyrouteError
from skyroute.world import make_scene
from skyroute.world.dataset import make_dataset

#: Open a folder, through each face.
OPENERS = {"dataset": read_dataset, "training": open_folder}


def _sample_pair(root, i):
    x = read_dataset(root).load(i)
    return x.image, x.labels


#: Read sample i's image and labels, through each face.
PAIRS = {"dataset": _sample_pair, "training": lambda root, i: open_folder(root).load(i)}


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    root = tmp_path_factory.mktemp("syn") / "ds"
    assert make_dataset(root, [7, 8], size=48, progress=False) == [scene_name(7),
                                                                  scene_name(8)]
    return root


def test_synthetic_scenes_read_back_through_both_faces(synthetic):
    ds, seen, ground = (read_dataset(synthetic), open_folder(synthetic),
                        open_folder(synthetic, "ground_labels"))
    assert ds.names == seen.names == ground.names == (scene_name(7), scene_name(8))
    assert ds.seeds() == seen.seeds() == ground.seeds() == [7, 8]
    for i, seed in enumerate((7, 8)):
        s, x = make_scene(seed, 48), ds.load(i)
        for f in ("image", "labels", "ortho_image", "ortho_labels", "ground_labels",
                  "occluded"):
            assert np.array_equal(getattr(s, f), getattr(x, f)), f
        assert np.allclose(s.heights, x.heights, atol=0.006)
        assert x.camera == s.camera and x.seed == seed and x.style == "classic"
        assert np.array_equal(x.hidden_ground, s.hidden_ground)
        for folder, want in ((seen, s.labels), (ground, s.ground_labels)):
            image, labels = folder.load(i)
            assert np.array_equal(image, s.image) and np.array_equal(labels, want)
        assert np.array_equal(ground.load_occluded(i), s.occluded)
    assert [x.seed for x in ds] == [7, 8]


def test_users_own_data_reads_through_both_faces(tmp_path):
    root = make_folder(tmp_path / "d", n=3, gray=True)
    for name, face in OPENERS.items():
        folder = face(root)
        assert len(folder) == 3 and folder.names == ("s000", "s001", "s002"), name
        assert folder.seeds() is None, name
    for name, pair in PAIRS.items():
        image, labels = pair(root, 1)
        assert image.shape == (40, 48, 3) and image.dtype == np.uint8, name  # gray to RGB
        assert np.array_equal(image[..., 0], image[..., 2]), name
        assert labels.shape == (40, 48) and set(np.unique(labels)) == {0, 5}, name
    x = read_dataset(root).load(1)
    assert x.ground_labels is None and x.occluded is None and x.heights is None
    assert x.camera is None and x.seed is None and x.hidden_ground is None
    with pytest.raises(SkyrouteError, match="occluded/s001.png is missing"):
        open_folder(root).load_occluded(1)
    ds, seen = read_dataset(root), open_folder(root)
    (root / "labels" / "s002.png").unlink()  # gone after the folder was opened
    for load in (ds.load, seen.load):
        with pytest.raises(SkyrouteError, match="labels/s002.png is missing"):
            load(2)


def test_listing_takes_image_suffixes_and_skips_temp_files(tmp_path):
    root = make_folder(tmp_path / "d", n=2)
    rows, cols = np.mgrid[0:40, 0:48]
    rgb = np.stack([rows * 6, cols * 5, rows + cols], axis=2).astype(np.uint8)  # smooth
    Image.fromarray(rgb).save(root / "images" / "photo.JPG", quality=95)
    Image.fromarray(np.zeros((40, 48), np.uint8)).save(root / "labels" / "photo.png")
    Image.fromarray(rgb).save(root / "images" / ".s002.png.x1.tmp.png")  # an atomic write
    (root / "images" / "notes.txt").write_text("not an image")
    for name, face in OPENERS.items():
        assert face(root).names == ("photo", "s000", "s001"), name
    for name, pair in PAIRS.items():
        image, _ = pair(root, 0)
        assert image.shape == (40, 48, 3) and np.abs(image.astype(int) - rgb).mean() < 3, name
    Image.fromarray(rgb).save(root / "images" / "s000.jpg")
    for face in OPENERS.values():
        with pytest.raises(SkyrouteError, match="two images named s000"):
            face(root)


def test_only_complete_synthetic_scenes_are_listed(tmp_path):
    make_dataset(tmp_path, [3, 4], size=32, progress=False)
    (tmp_path / "scenes" / f"{scene_name(4)}.json").unlink()  # as if killed mid-scene
    for name, face in OPENERS.items():
        folder = face(tmp_path)
        assert folder.names == (scene_name(3),) and folder.seeds() == [3], name
    (tmp_path / "scenes" / f"{scene_name(3)}.json").unlink()
    for face in OPENERS.values():
        with pytest.raises(SkyrouteError, match="holds no complete scene"):
            face(tmp_path)


def test_seeds_are_read_without_the_images(tmp_path):
    make_dataset(tmp_path / "d", [7, 3], size=32, progress=False)
    ds = read_dataset(tmp_path / "d")
    for p in (tmp_path / "d" / "images").iterdir():
        p.unlink()
    assert ds.seeds() == [3, 7]  # in the order of the names


def test_scene_records_with_a_seed_only_and_unreadable_ones(tmp_path):
    root = make_folder(tmp_path / "d", n=2)
    (root / "scenes").mkdir()
    for i, name in enumerate(("s000", "s001")):
        (root / "scenes" / f"{name}.json").write_text(json.dumps({"seed": 200000 + i}))
    for name, face in OPENERS.items():
        assert face(root).seeds() == [200000, 200001], name
    x = read_dataset(root).load(1)
    assert x.seed == 200001 and x.camera is None and x.style == "classic"
    (root / "scenes" / "s001.json").write_text('{"camera": {}}')
    for face in OPENERS.values():  # never taken for "no seeds": seeds guard the test split
        with pytest.raises(SkyrouteError, match="s001.json: not a readable scene record"):
            face(root).seeds()
    (root / "scenes" / "s001.json").write_text('{"seed": 1, "camera": {"size": 1}}')
    with pytest.raises(SkyrouteError, match="s001.json: not a readable scene record"):
        read_dataset(root).load(1)


@pytest.mark.parametrize("face", OPENERS)
def test_missing_parts_are_clear_errors(tmp_path, face):
    open_ = OPENERS[face]
    with pytest.raises(SkyrouteError, match="dataset folder not found"):
        open_(tmp_path / "nothing")
    root = make_folder(tmp_path / "a", n=2)
    (root / "labels" / "s001.png").unlink()
    with pytest.raises(SkyrouteError, match="have no labels/NAME.png: s001"):
        open_(root)
    for part in ("images", "labels"):
        root = make_folder(tmp_path / f"no-{part}", n=1)
        for p in (root / part).iterdir():
            p.unlink()
        (root / part).rmdir()
        with pytest.raises(SkyrouteError, match=f"has no {part}/ folder"):
            open_(root)
    root = make_folder(tmp_path / "b", n=2)
    (root / "classes.json").unlink()
    with pytest.raises(SkyrouteError, match="classes.json"):
        open_(root)
    root = make_folder(tmp_path / "c", n=2)
    table = json.loads(classes_json())
    table["classes"][0]["name"] = "asphalt"
    (root / "classes.json").write_text(json.dumps(table))
    with pytest.raises(SkyrouteError, match="'asphalt' does not match"):
        open_(root)
    root = make_folder(tmp_path / "e", n=1)
    for p in (root / "images").iterdir():
        p.unlink()
    with pytest.raises(SkyrouteError, match="no images in"):
        open_(root)


@pytest.mark.parametrize("face", PAIRS)
def test_bad_files_are_clear_errors(tmp_path, face):
    pair = PAIRS[face]
    root = make_folder(tmp_path / "a", n=2)
    Image.fromarray(np.full((40, 48), NUM_CLASSES, np.uint8)).save(root / "labels" / "s000.png")
    with pytest.raises(SkyrouteError, match=f"class id {NUM_CLASSES} in labels; ids must be "
                                            f"< {NUM_CLASSES}"):
        pair(root, 0)
    Image.fromarray(np.zeros((40, 40), np.uint8)).save(root / "labels" / "s001.png")
    with pytest.raises(SkyrouteError, match="s001.png is 40x40 but its image is 48x40"):
        pair(root, 1)
    Image.fromarray(np.zeros((40, 48, 3), np.uint8)).save(root / "labels" / "s001.png")
    with pytest.raises(SkyrouteError, match="labels must be a single-channel PNG, got mode RGB"):
        pair(root, 1)
    Image.fromarray(np.zeros((40, 48), np.uint8)).save(root / "labels" / "s001.png")
    (root / "images" / "s001.png").write_bytes(b"not a png")
    with pytest.raises(SkyrouteError, match="cannot read image"):
        pair(root, 1)


def test_every_view_is_checked_as_its_labels_are(synthetic, tmp_path):
    """The synthetic views get the checks of `labels/`: class ids in range, the image's
    size, one channel; through `load` and through the training view alike."""
    root = tmp_path / "ds"
    shutil.copytree(synthetic, root)
    name = scene_name(8)
    Image.fromarray(np.full((48, 48), NUM_CLASSES, np.uint8)).save(
        root / "ground_labels" / f"{name}.png")
    with pytest.raises(SkyrouteError, match="in ground_labels; ids must be"):
        read_dataset(root).load(1)
    with pytest.raises(SkyrouteError, match="in ground_labels; ids must be"):
        open_folder(root, "ground_labels").load(1)
    shutil.copy(synthetic / "ground_labels" / f"{name}.png", root / "ground_labels")
    Image.fromarray(np.zeros((40, 48), np.uint8)).save(root / "occluded" / f"{name}.png")
    with pytest.raises(SkyrouteError, match=f"occluded/{name}.png is 48x40 but its image is"):
        open_folder(root, "ground_labels").load_occluded(1)
    Image.fromarray(np.zeros((48, 48, 3), np.uint8)).save(root / "occluded" / f"{name}.png")
    with pytest.raises(SkyrouteError, match="occluded must be a single-channel PNG"):
        read_dataset(root).load(1)
    assert read_dataset(root).load(0).seed == 7  # the other scene still reads


def test_training_targets(tmp_path, synthetic):
    with pytest.raises(SkyrouteError, match="no ground_labels/ folder"):
        open_folder(make_folder(tmp_path / "plain", n=1), "ground_labels")
    with pytest.raises(SkyrouteError, match="unknown label target 'heights'"):
        open_folder(synthetic, "heights")
    root = tmp_path / "partial"
    shutil.copytree(synthetic, root)
    (root / "ground_labels" / f"{scene_name(7)}.png").unlink()
    with pytest.raises(SkyrouteError, match=f"have no ground_labels/NAME.png: {scene_name(7)}"):
        open_folder(root, "ground_labels")
    assert open_folder(root).names == (scene_name(7), scene_name(8))  # labels/ are complete


def test_several_folders_read_as_one(tmp_path, synthetic):
    a, b = make_folder(tmp_path / "a", n=2), make_folder(tmp_path / "b", n=3, seed=1)
    both = open_folders([a, b])
    assert len(both) == 5 and both.names == ("a/s000", "a/s001", "b/s000", "b/s001", "b/s002")
    assert np.array_equal(both.load(2)[1], open_folders(b).load(0)[1])
    assert open_folders(a).names == ("s000", "s001")  # one folder: its own names
    assert both.seeds() is None
    syn = open_folders([synthetic, synthetic], "ground_labels")
    assert syn.seeds() == [7, 8, 7, 8]
    assert np.array_equal(syn.load_occluded(3), open_folder(synthetic).load_occluded(1))
    assert open_folders([a, synthetic]).seeds() is None  # a user's folder has none
    with pytest.raises(SkyrouteError, match="no dataset folder given"):
        open_folders([])
