"""The synthetic city and its camera: determinism, alignment, lean geometry, bad arguments."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from skyroute.classes import id_of
from skyroute.errors import SkyrouteError
from skyroute.world import Camera, World, make_scene, scene_from_world
from skyroute.world.render import trace

ROAD, BUILDING, TREE, VEHICLE = (id_of(n) for n in ("road", "building", "tree", "vehicle"))
FIELDS = ("image", "labels", "ortho_image", "ortho_labels", "ground_labels", "occluded",
          "heights")


@pytest.fixture(scope="module")
def scenes():
    return [make_scene(s, 160) for s in (11, 200_018)]


def box_scene(n=96, r0=0, c0=0, side=8, height=20.0, altitude=60.0, fov=60.0, cls=BUILDING):
    """One box on a flat road world, with a controlled camera."""
    w = World.empty(n, ROAD).add_box(r0, c0, r0 + side, c0 + side, height, cls=cls)
    return scene_from_world(w, Camera(altitude, fov, n))


def hidden_outside(scene) -> int:
    return int(scene.hidden_ground.sum())


# ----------------------------------------------------------------------------- determinism


def test_same_seed_same_scene_bit_for_bit():
    a, b = make_scene(5, 128), make_scene(5, 128)
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape
        assert np.array_equal(x, y), f
    assert a.camera == b.camera and a.seed == b.seed == 5


def test_different_seeds_differ_visibly():
    a, b = make_scene(1, 128), make_scene(2, 128)
    diff = np.abs(a.image.astype(int) - b.image.astype(int)).mean()
    assert diff > 15
    assert (a.ground_labels != b.ground_labels).mean() > 0.2


def test_scene_types_and_shapes(scenes):
    s = scenes[0]
    assert s.image.shape == (160, 160, 3) and s.image.dtype == np.uint8
    assert s.ortho_image.shape == (160, 160, 3) and s.ortho_image.dtype == np.uint8
    for f in ("labels", "ortho_labels", "ground_labels"):
        arr = getattr(s, f)
        assert arr.shape == (160, 160) and arr.dtype == np.uint8
        assert arr.max() < 7
    assert s.occluded.dtype == bool and s.heights.dtype == np.float32
    assert s.camera.size == 160


# ----------------------------------------------------------------------------- alignment


def test_visible_ground_matches_ground_labels(scenes):
    for s in scenes:
        visible = ~s.occluded
        assert visible.mean() > 0.05
        assert np.array_equal(s.labels[visible], s.ground_labels[visible])


def test_ortho_matches_ground_where_nothing_stands(scenes):
    for s in scenes:
        flat = s.heights == 0
        assert np.array_equal(s.ortho_labels[flat], s.ground_labels[flat])
        # something standing is never drawn as ground in the ortho view
        standing = s.heights > 0
        assert np.isin(s.ortho_labels[standing], [TREE, BUILDING, VEHICLE]).all()


def test_ground_points_land_on_same_pixel():
    cam = Camera(80.0, 70.0, 101)
    r, c = np.array([0, 50, 100, 7]), np.array([100, 50, 0, 93])
    pr, pc = cam.project(r, c, 0.0)
    assert np.allclose(pr, r) and np.allclose(pc, c)


def test_building_footprints_keep_building_label(scenes):
    for s in scenes:
        fp = (s.ground_labels == BUILDING)
        assert fp.any()
        assert s.occluded[fp].all()
        assert not s.hidden_ground[fp].any()


# ----------------------------------------------------------------------------- lean geometry


def test_building_at_centre_hides_almost_nothing():
    centre = box_scene(r0=46, c0=46, side=4, height=12.0)
    corner = box_scene(r0=6, c0=6, side=4, height=12.0)
    s = 60.0 / (60.0 - 12.0)  # the roof is magnified about the centre, nothing more
    assert hidden_outside(centre) <= (4 * s + 1) ** 2 - 16
    assert hidden_outside(corner) > 5 * max(1, hidden_outside(centre))


def test_lean_grows_with_height():
    hidden = [hidden_outside(box_scene(r0=20, c0=60, height=h)) for h in (3.0, 8.0, 16.0, 30.0)]
    assert all(a < b for a, b in zip(hidden, hidden[1:], strict=False)), hidden


def test_lean_grows_with_distance_from_centre():
    hidden = [hidden_outside(box_scene(r0=44, c0=c, height=15.0)) for c in (48, 56, 64, 72)]
    assert all(a < b for a, b in zip(hidden, hidden[1:], strict=False)), hidden


def test_lean_shrinks_with_altitude():
    hidden = [hidden_outside(box_scene(r0=10, c0=70, height=15.0, altitude=a))
              for a in (30.0, 50.0, 90.0, 200.0)]
    assert all(a > b for a, b in zip(hidden, hidden[1:], strict=False)), hidden


def test_lean_matches_camera_formula():
    n, h, alt = 128, 12.0, 60.0
    cam = Camera(alt, 60.0, n)
    # box right of centre, spanning the centre row: its roof's far edge lands where the camera
    # says the top of the far wall goes
    w = World.empty(n, ROAD).add_box(60, 90, 68, 100, h)
    s = scene_from_world(w, cam)
    row = 64
    occ_cols = np.flatnonzero(s.occluded[row])
    far_edge = 99.5  # continuous coordinate of the box's right side, as a pixel-centre offset
    expected = cam.centre + (far_edge + 0.5 - cam.centre) * alt / (alt - h)
    assert abs((occ_cols.max() + 1) - expected) <= 1.0
    # the near (centre-facing) wall is seen: image columns from the footprint's near edge up to
    # where its top lands show building
    near_top = cam.centre + (90 - cam.centre) * alt / (alt - h)
    assert (s.labels[row, 90:int(near_top)] == BUILDING).all()
    lean_r, lean_c = cam.lean_px(h, 64, 99)
    assert lean_c > 0 and abs(lean_r) < abs(lean_c) * 0.1


def test_wall_pixels_are_seen_off_centre():
    w = World.empty(96, ROAD).add_box(10, 10, 20, 20, 25.0)
    t = trace(w, Camera(60.0, 60.0, 96))
    assert (t["kind"] == 2).sum() > 10
    w2 = World.empty(96, ROAD).add_box(44, 44, 52, 52, 25.0)
    t2 = trace(w2, Camera(60.0, 60.0, 96))
    assert (t2["kind"] == 2).sum() < (t["kind"] == 2).sum() / 4


def test_skipping_march_equals_dense_march(scenes):
    from skyroute.world.layout import generate_world

    worlds = [generate_world(np.random.default_rng(s), 160, 0.25) for s in (11, 4)]
    worlds.append(World.empty(96, ROAD).add_box(10, 60, 18, 68, 20.0).add_tree(50, 30, 6, 9.0))
    for w in worlds:
        cam = Camera.from_gsd(100.0, 0.25, w.size) if w.size == 160 else Camera(40.0, 70.0, 96)
        fast, dense = trace(w, cam), trace(w, cam, dense=True)
        assert (dense["kind"] != 0).any()
        for k in fast:
            assert np.array_equal(fast[k], dense[k]), k


def test_camera_helpers():
    cam = Camera(100.0, 90.0, 200)
    assert math.isclose(cam.metres_per_pixel, 1.0)
    dr, dc = cam.lean_px(30.0, 99.5, 99.5)
    assert abs(dr) < 1e-9 and abs(dc) < 1e-9
    assert cam.max_lean_px(30.0) > cam.max_lean_px(10.0) > 0
    assert Camera.from_dict(cam.to_dict()) == cam
    g = Camera.from_gsd(100.0, 0.25, 512)
    assert math.isclose(g.metres_per_pixel, 0.25)


# ----------------------------------------------------------------------------- occlusion


def test_flat_world_is_never_occluded():
    s = scene_from_world(World.empty(64, ROAD), Camera(50.0, 60.0, 64))
    assert not s.occluded.any()
    assert np.array_equal(s.labels, s.ground_labels)


def test_occlusion_only_beside_tall_things(scenes):
    for s in scenes:
        standing = s.heights > 0
        dist = ndimage.distance_transform_edt(~standing)
        reach = s.camera.max_lean_px(float(s.heights.max())) + 1.5
        assert (dist[s.occluded] <= reach).all()
        # and each hidden pixel has something standing on its ray towards the image centre
        rr, cc = np.nonzero(s.hidden_ground)
        pick = np.random.default_rng(0).choice(len(rr), size=min(200, len(rr)), replace=False)
        k = s.camera.centre - 0.5
        alt, top = s.camera.altitude_m, float(s.heights.max())
        for r, c in zip(rr[pick], cc[pick], strict=True):
            ts = np.linspace(0.0, top / alt, 200)
            pr = np.floor(k + (r - k) * (1 - ts) + 0.5).astype(int)
            pc = np.floor(k + (c - k) * (1 - ts) + 0.5).astype(int)
            assert standing[pr, pc].any()


def test_tree_canopy_over_road():
    w = World.empty(64, ROAD).add_tree(20.0, 20.0, 6.0, 9.0, 3.5)
    s = scene_from_world(w, Camera(50.0, 60.0, 64))
    under = w.high_top > 0
    assert under.sum() > 50
    assert (s.ground_labels[under] == ROAD).sum() >= under.sum() - 1  # trunk is the exception
    assert (s.ortho_labels[under] == TREE).all()
    assert s.occluded[under].mean() > 0.9
    assert (s.labels == TREE).sum() > 0.8 * under.sum()


def test_vehicle_is_a_low_obstacle():
    s = box_scene(r0=10, c0=10, side=6, height=1.5, cls=VEHICLE)
    assert (s.ground_labels == VEHICLE).sum() == 36
    assert (s.labels == VEHICLE).sum() >= 36
    tall = box_scene(r0=10, c0=10, side=6, height=15.0, cls=BUILDING)
    assert hidden_outside(s) < hidden_outside(tall)


def test_default_scenes_hide_some_road():
    fracs = []
    for seed in (200_001, 200_002, 200_003):
        s = make_scene(seed, 256)
        road = np.isin(s.ground_labels, [ROAD, id_of("lane_marking")])
        fracs.append((s.occluded & road).sum() / road.sum())
    assert 0.02 < float(np.mean(fracs)) < 0.4, fracs


def test_scenes_show_every_class():
    seen = set()
    for seed in (3, 4, 5):
        s = make_scene(seed, 192)
        seen |= set(np.unique(s.ground_labels)) | set(np.unique(s.labels))
    assert seen == set(range(7))


def test_options_change_the_city():
    dense = make_scene(9, 128, density=1.0, tree_density=2.0)
    sparse = make_scene(9, 128, density=0.0, tree_density=0.0, vehicle_density=0.0)
    assert (sparse.ground_labels == BUILDING).sum() < (dense.ground_labels == BUILDING).sum()
    assert (sparse.labels == TREE).sum() == 0
    assert (sparse.ground_labels == VEHICLE).sum() == 0
    low = make_scene(9, 128, altitude_m=300.0)
    assert low.camera.altitude_m == 300.0
    assert math.isclose(make_scene(9, 64, fov_deg=80.0).camera.fov_deg, 80.0)


# ----------------------------------------------------------------------------- bad arguments


@pytest.mark.parametrize("kwargs, match", [
    ({"size": 0}, "size"),
    ({"size": -3}, "size"),
    ({"size": 2.5}, "size"),
    ({"altitude_m": 30.0}, "altitude"),
    ({"altitude_m": 40.0}, "altitude"),
    ({"colour": "red"}, "unknown"),
    ({"height_range_m": (10.0, 5.0)}, "height_range"),
    ({"fov_deg": 60.0, "gsd_m": 0.3}, "not both"),
    ({"density": -1.0}, "density"),
])
def test_bad_arguments_raise_clear_errors(kwargs, match):
    size = kwargs.pop("size", 64)
    with pytest.raises(SkyrouteError, match=match):
        make_scene(1, size, **kwargs)


def test_bad_seed_and_camera():
    with pytest.raises(SkyrouteError, match="seed"):
        make_scene(-1, 64)
    with pytest.raises(SkyrouteError, match="fov"):
        Camera(50.0, 0.0, 64)
    with pytest.raises(SkyrouteError, match="altitude"):
        Camera(-5.0, 60.0, 64)
    w = World.empty(32, ROAD).add_box(2, 2, 6, 6, 40.0)
    with pytest.raises(SkyrouteError, match="above the tallest"):
        scene_from_world(w, Camera(30.0, 60.0, 32))
    with pytest.raises(SkyrouteError, match="size"):
        scene_from_world(w, Camera(80.0, 60.0, 64))
