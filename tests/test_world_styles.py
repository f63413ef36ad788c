"""Regional styles and domain randomisation: classic unchanged, styles reproducible and
different, labels still the truth of the picture, water and bare ground flat ground."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from skyroute.classes import NUM_CLASSES, id_of
from skyroute.cli import main
from skyroute.datasets import read_dataset, scene_name
from skyroute.errors import SkyrouteError
from skyroute.machine import vector_extension
from skyroute.world import make_scene
from skyroute.world.camera import Camera
from skyroute.world.dataset import make_dataset
from skyroute.world.layout import generate_world
from skyroute.world.render import render_world
from skyroute.world.style import REGIONS, STYLE_NAMES, Look, draw_style

FIELDS = ("image", "labels", "ortho_image", "ortho_labels", "ground_labels", "occluded",
          "heights")
ROAD, VEG, TREE, BUILDING = (id_of(n) for n in ("road", "vegetation", "tree", "building"))
WATER, BARE = id_of("water"), id_of("bare_ground")
RECORDED = Path(__file__).parent / "data" / "classic_scenes.json"


def digest(scene) -> str:
    """The checksum recorded in tests/data/classic_scenes.json (see its "about")."""
    h = hashlib.sha256()
    for f in FIELDS:
        a = np.ascontiguousarray(getattr(scene, f))
        h.update(f.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def styled():
    """One scene per region (and random) for two seeds, 128²."""
    return {(style, seed): make_scene(seed, 128, style=style)
            for style in (*REGIONS, "random") for seed in (4, 9)}


def world_of(style, seed=5, size=128):
    """A world and its camera for a (possibly edited) drawn style."""
    cam = Camera.from_gsd(100.0, 0.25, size)
    w = generate_world(np.random.default_rng(seed), size, cam.metres_per_pixel, style=style)
    return w, cam


# ----------------------------------------------------------------------------- classic


@pytest.mark.parametrize("row", json.loads(RECORDED.read_text())["scenes"],
                         ids=lambda r: f"{r['seed']}-{r['size']}")
def test_classic_scenes_are_bit_identical_to_before_styles(row):
    # numpy's and OpenCV's sin, exp and friends give other last bits on AVX-512 than on
    # AVX2 (commit 16d882e's own code gives both): each kind has its recorded digest
    key = {"avx512": "sha256", "avx2": "sha256_avx2"}.get(vector_extension())
    if key is None:
        pytest.skip("classic scenes were recorded on x86-64 with AVX-512 and with AVX2 only")
    want = row[key]
    assert digest(make_scene(row["seed"], row["size"], **row["options"])) == want
    if not row["options"] and row["size"] <= 128:
        s = make_scene(row["seed"], row["size"], style="classic")
        assert digest(s) == want and s.style == "classic"



# ----------------------------------------------------------------------------- drawing


def test_same_seed_and_style_give_the_same_scene(styled):
    for (style, seed), a in styled.items():
        if seed != 4:
            continue
        b = make_scene(seed, 128, style=style)
        assert a.style == b.style
        for f in FIELDS:
            assert np.array_equal(getattr(a, f), getattr(b, f)), (style, f)


def test_seeds_and_styles_differ(styled):
    for style in REGIONS:
        a, b = styled[(style, 4)], styled[(style, 9)]
        assert np.abs(a.image.astype(int) - b.image.astype(int)).mean() > 15, style
        assert (a.ground_labels != b.ground_labels).mean() > 0.2, style
    classic = make_scene(4, 128)
    for style in REGIONS:
        s = styled[(style, 4)]
        assert s.style == style
        assert np.abs(s.image.astype(int) - classic.image.astype(int)).mean() > 10, style
    for x, y in (("temperate", "arid"), ("arid", "dense"), ("temperate", "dense")):
        assert not np.array_equal(styled[(x, 4)].ground_labels, styled[(y, 4)].ground_labels)


def test_random_draws_every_region_and_records_which():
    drawn = [draw_style("random", seed).name for seed in range(40)]
    assert set(drawn) == set(REGIONS)
    for seed in (0, 1, 2):
        assert make_scene(seed, 64, style="random").style == drawn[seed]


def test_materials_and_look_are_drawn_per_seed():
    a, b = draw_style("arid", 1), draw_style("arid", 2)
    assert a.road_base != b.road_base and a.look != b.look
    assert draw_style("arid", 1) == a


def test_unknown_style_is_a_clear_error(tmp_path):
    with pytest.raises(SkyrouteError, match="unknown style 'desert'.*arid"):
        make_scene(1, 64, style="desert")
    with pytest.raises(SkyrouteError, match="unknown style"):
        make_dataset(tmp_path, [1], size=32, progress=False, style="desert")


# ----------------------------------------------------------------------------- labels


def test_labels_are_the_truth_of_every_styled_picture(styled):
    for key, s in styled.items():
        for f in ("labels", "ortho_labels", "ground_labels"):
            assert int(getattr(s, f).max()) < NUM_CLASSES, (key, f)
        visible = ~s.occluded
        assert np.array_equal(s.labels[visible], s.ground_labels[visible]), key
        flat = s.heights == 0
        assert np.array_equal(s.ortho_labels[flat], s.ground_labels[flat]), key
        # water and bare ground are seen only where the ground itself is seen
        for cls in (WATER, BARE):
            assert not (s.occluded & (s.labels == cls)).any(), key
        # ground labels show the ground under canopies, not the canopy (trunks only)
        canopy = s.ortho_labels == TREE
        if canopy.sum() > 50:
            assert (s.ground_labels[canopy] == TREE).mean() < 0.05, key


def test_water_and_bare_ground_are_flat_ground_in_the_world():
    style = replace(draw_style("arid", 3), pool_p=1.0, canal_p=1.0, pond_p=1.0)
    w, _ = world_of(style)
    gl = w.ground_labels
    for cls in (WATER, BARE):
        assert (gl == cls).any()
        assert (w.low_h[gl == cls] == 0).all()


def rendered(style, seeds, size=256):
    """Images and labels of several worlds of one style, stacked (small worlds are often
    one block, so content is measured over a few)."""
    out = [render_world(*world_of(style, seed, size)) for seed in seeds]
    return np.concatenate([o["image"] for o in out]), np.concatenate([o["labels"] for o in out])


def test_water_looks_like_water():
    """Pools are bright and blue; a canal is darker than the road beside it."""
    style = replace(draw_style("arid", 3), pool_p=1.0, canal_p=0.0, look=Look())
    image, labels = rendered(style, (1, 2, 3))
    pool = labels == WATER
    assert pool.sum() > 20
    rgb = image[pool].mean(axis=0)
    assert rgb[2] > rgb[0] + 40
    style = replace(draw_style("temperate", 3), canal_p=1.0, pond_p=0.0, pool_p=0.0,
                    look=Look())
    image, labels = rendered(style, (1, 2, 3))
    canal = ndimage.binary_erosion(labels == WATER, iterations=2)
    road = ndimage.binary_erosion(labels == ROAD, iterations=2)
    assert canal.sum() > 100 and road.sum() > 100
    assert image[canal].mean() < image[road].mean()


def test_regions_have_their_ground_and_buildings():
    seeds = (1, 2, 3)
    classic = [world_of(None, s, 256)[0] for s in seeds]
    arid = [world_of(draw_style("arid", s), s, 256)[0] for s in seeds]
    dense = [world_of(draw_style("dense", s), s, 256)[0] for s in seeds]

    def share(worlds, cls):
        return np.mean([(w.ground_labels == cls).mean() for w in worlds])

    def count(worlds):
        return sum(w.info["n_buildings"] for w in worlds)

    def heights(worlds):
        return np.concatenate([w.low_h[w.ground_labels == BUILDING] for w in worlds])

    assert share(classic, BARE) == 0
    assert share(arid, BARE) > share(arid, VEG)
    # informal housing: many more, lower buildings on the same streets' worth of land
    assert count(dense) > 3 * count(classic)
    assert np.median(heights(dense)) < np.median(heights(classic))


def test_look_changes_the_photo_not_the_labels():
    w, cam = world_of(None)
    plain = render_world(w, cam, np.random.default_rng(1))
    hazy = render_world(w, cam, np.random.default_rng(1),
                        Look(haze=0.3, gains=(1.05, 1.0, 0.95), blur_px=1.2, noise_sd=4.0,
                             jpeg_quality=40, ambient=0.7))
    for f in ("labels", "ortho_labels", "ground_labels", "occluded", "heights"):
        assert np.array_equal(plain[f], hazy[f]), f
    assert plain["image"].std() > hazy["image"].std()  # haze and blur take contrast away
    assert np.abs(plain["image"].astype(int) - hazy["image"].astype(int)).mean() > 5


# ----------------------------------------------------------------------------- datasets


def test_dataset_records_the_style_and_rewrites_on_a_new_one(tmp_path):
    make_dataset(tmp_path, [3, 4], size=48, progress=False, style="random")
    ds = read_dataset(tmp_path)
    assert json.loads((tmp_path / "dataset.json").read_text())["style"] == "random"
    for i, seed in enumerate((3, 4)):
        s, x = make_scene(seed, 48, style="random"), ds.load(i)
        meta = json.loads((tmp_path / "scenes" / f"{scene_name(seed)}.json").read_text())
        assert meta["style"] == s.style == x.style and meta["style_asked"] == "random"
        assert np.array_equal(s.image, x.image) and np.array_equal(s.labels, x.labels)
    make_dataset(tmp_path, [3], size=48, progress=False, style="classic")
    x = read_dataset(tmp_path).load(0)
    assert x.style == "classic" and np.array_equal(x.image, make_scene(3, 48).image)


def test_cli_dataset_make_style(tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["dataset", "make", "--out", str(out), "--count", "1", "--seed", "2",
                 "--size", "48", "--style", "dense", "--quiet"]) == 0
    assert read_dataset(out).load(0).style == "dense"
    assert main(["dataset", "make", "--out", str(out), "--count", "1", "--seed", "2",
                 "--style", "desert"]) == 2
    err = capsys.readouterr().err
    assert "--style" in err and "desert" in err and len(err.strip().splitlines()) == 1


def test_style_names_are_the_cli_choices():
    assert STYLE_NAMES[:2] == ("classic", "random") and set(STYLE_NAMES[2:]) == set(REGIONS)


def test_styles_figure_and_render_style(tmp_path):
    import io

    from PIL import Image

    from skyroute.viz.scene import styles_figure
    from skyroute.world import make_scene

    png = styles_figure({s: make_scene(3, 48, style=s) for s in ("classic", "arid")})
    with Image.open(io.BytesIO(png)) as im:
        assert im.size[0] > 100 and im.size[1] > 100
    out = tmp_path / "fig.png"
    assert main(["render", "--seed", "3", "--out", str(out), "--size", "48",
                 "--style", "arid"]) == 0
    assert out.stat().st_size > 0
