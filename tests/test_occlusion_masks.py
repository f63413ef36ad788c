"""Masks: the paper's automated mask, its camera-derived kernel, manual and random masks."""

import numpy as np
import pytest
from PIL import Image

from skyroute.camera import Camera
from skyroute.classes import NUM_CLASSES, id_of
from skyroute.errors import SkyrouteError
from skyroute.occlusion import auto_mask, kernel_from_camera, lean_band, random_mask, read_mask
from skyroute.occlusion.masks import LANE_P, MARKING_REACH_M, PAPER_KERNEL

ROAD, LANE, BUILDING, TREE, VEHICLE, GRASS = (id_of(n) for n in (
    "road", "lane_marking", "building", "tree", "vehicle", "vegetation"))


def street() -> np.ndarray:
    """A 100x100 map: a road on rows 40-59 with its marking on row 50; a building leaning
    over the road at cols 10-29 (rows 30-45); a building far from it (rows 0-10)."""
    lab = np.full((100, 100), GRASS, np.uint8)
    lab[40:60] = ROAD
    lab[50, ::2] = LANE  # dashed
    lab[30:46, 10:30] = BUILDING
    lab[0:10, 60:90] = BUILDING
    lab[55:60, 70:75] = TREE
    lab[44:48, 80:86] = VEHICLE
    return lab


def test_auto_mask_keeps_only_occluders_near_the_marking():
    lab = street()
    m = auto_mask(lab, kernel=21)  # reaches 10 px from the marking: rows 40-60
    assert m.dtype == bool and m.shape == lab.shape
    assert m[40:46, 10:30].all()  # the lean over the road
    assert not m[30:40].any()  # the same building beyond the kernel's reach
    assert not m[0:10].any()  # the far building
    assert not m[lab != BUILDING].any()  # only occluder pixels, by default buildings only


def test_kernel_size_controls_reach():
    lab = street()
    small, large = auto_mask(lab, kernel=5), auto_mask(lab, kernel=41)
    assert not small.any()  # building starts 5 rows from the marking
    assert large[30:46, 10:30].all()
    assert (small <= large).all()
    assert auto_mask(lab, kernel=121).sum() > auto_mask(lab, kernel=41).sum()  # reaches rows 0-9


def test_trees_and_vehicles_options_add_occluders():
    lab = street()
    base = auto_mask(lab, kernel=41)
    trees = auto_mask(lab, kernel=41, trees=True)
    both = auto_mask(lab, kernel=41, trees=True, vehicles=True)
    assert not base[55:60, 70:75].any() and trees[55:60, 70:75].all()
    assert not trees[44:48, 80:86].any() and both[44:48, 80:86].all()


def test_default_kernel_without_camera_is_the_papers_large_one():
    lab = street()
    np.testing.assert_array_equal(auto_mask(lab), auto_mask(lab, kernel=PAPER_KERNEL))


def test_kernel_from_camera_follows_ground_resolution():
    cam = Camera.from_gsd(100.0, 0.25, 512)
    k = kernel_from_camera(cam)
    assert k % 2 == 1
    assert k == 2 * int(np.ceil(MARKING_REACH_M / 0.25)) + 1  # the reach, in pixels
    # Twice as high: half the pixels per metre, about half the kernel.
    k_high = kernel_from_camera(Camera.from_gsd(200.0, 0.5, 512))
    assert abs((k_high - 1) / 2 - (k - 1) / 4) <= 1
    assert kernel_from_camera(cam.to_dict()) == k
    assert kernel_from_camera(cam, reach_m=7.5) == 2 * 30 + 1
    # The optional lean term: a 40 m building at the corner leans cam.max_lean_px(40) px.
    lean = kernel_from_camera(cam, lean_height_m=40.0)
    assert lean == 2 * int(np.ceil(MARKING_REACH_M / 0.25 + cam.max_lean_px(40.0))) + 1
    assert kernel_from_camera(cam.to_dict(), lean_height_m=40.0) == lean
    small = Camera.from_gsd(100.0, 0.25, 100)  # the street map's size
    np.testing.assert_array_equal(auto_mask(street(), camera=small, lean_height_m=None),
                                  auto_mask(street(), kernel=kernel_from_camera(small)))


def test_kernel_from_camera_refuses_bad_geometry():
    cam = Camera.from_gsd(100.0, 0.25, 512)
    with pytest.raises(SkyrouteError, match='not below the camera altitude'):
        kernel_from_camera(cam, lean_height_m=120.0)
    with pytest.raises(SkyrouteError, match='reach must be > 0'):
        kernel_from_camera(cam, reach_m=0.0)
    with pytest.raises(SkyrouteError, match='camera needs altitude_m'):
        kernel_from_camera({"altitude_m": 100})


def test_lean_band_keeps_the_outer_side_of_a_building():
    cam = Camera.from_gsd(100.0, 0.25, 100)  # 20 m leans 0.25 px per pixel from the centre
    box = np.zeros((100, 100), bool)
    box[45:55, 70:90] = True  # right of the centre: it leans to the right
    band = lean_band(box, cam, 20.0)
    assert not band[~box].any()
    # A 20 m point at column c leans 0.25 * (c - 49.5) px: it leaves the box (ends at
    # column 89) from column 82 on, so only the outer 8 columns can hide ground.
    assert band[50, 82:90].all() and not band[50, 70:81].any()
    taller = lean_band(box, cam, 40.0)
    assert (band <= taller).all() and taller.sum() > band.sum()
    # A building cut by the image edge: its lean leaves the picture, so all of it counts.
    edge = np.zeros((100, 100), bool)
    edge[45:55, 95:] = True
    np.testing.assert_array_equal(lean_band(edge, cam, 20.0), edge)
    with pytest.raises(SkyrouteError, match="100x100 images"):
        lean_band(np.zeros((50, 50), bool), cam)


def test_auto_mask_with_a_camera_masks_only_the_lean():
    cam = Camera.from_gsd(100.0, 0.25, 100)
    lab = np.full((100, 100), GRASS, np.uint8)
    lab[:, 90:] = ROAD
    lab[::2, 95] = LANE
    lab[20:80, 70:92] = BUILDING  # right of the centre, leaning over the road's edge
    whole = auto_mask(lab, kernel=81, camera=cam, lean_height_m=None)
    leaned = auto_mask(lab, kernel=81, camera=cam)
    assert whole[20:80, 70:92].all()
    assert (leaned <= whole).all() and leaned[50, 88:92].all() and not leaned[50, 70:75].any()


def probs_of(labels: np.ndarray) -> np.ndarray:
    return np.eye(NUM_CLASSES, dtype=np.float32)[labels].transpose(2, 0, 1).copy()


def test_auto_mask_from_probabilities_masks_unsure_occluder_edges():
    lab = street()
    probs = probs_of(lab)
    np.testing.assert_array_equal(auto_mask(probs, kernel=21), auto_mask(lab, kernel=21))
    # Row 46, just below the building: mostly road, but the network is not sure.
    probs[:, 46, 10:30] = 0.0
    probs[ROAD, 46, 10:30], probs[BUILDING, 46, 10:30] = 0.9, 0.1
    assert auto_mask(probs, kernel=21)[46, 10:30].all()
    assert not auto_mask(probs.argmax(0).astype(np.uint8), kernel=21)[46, 10:30].any()
    # A marking the network barely sees still seeds the dilation.
    faint = probs_of(np.where(lab == LANE, ROAD, lab).astype(np.uint8))
    faint[ROAD, 50, ::2], faint[LANE, 50, ::2] = 1 - LANE_P - 0.05, LANE_P + 0.05
    assert auto_mask(faint, kernel=21)[40:46, 10:30].all()
    faint[ROAD, 50, ::2], faint[LANE, 50, ::2] = 1 - LANE_P + 0.05, LANE_P - 0.05
    assert not auto_mask(faint, kernel=21).any()


@pytest.mark.parametrize("bad", [
    np.zeros((5, 8, 8), np.float32), np.zeros((7, 8, 8), np.uint8),
    np.full((7, 8, 8), np.nan, np.float32)])
def test_auto_mask_rejects_bad_probabilities(bad):
    with pytest.raises(SkyrouteError, match="probabilities"):
        auto_mask(bad, kernel=3)


@pytest.mark.parametrize("bad, match", [
    (np.zeros((4, 4), np.float32), "integer class ids, got dtype float32"),
    (np.zeros((4, 4, 3), np.uint8), r"probabilities must be float \(9,H,W\)"),
    (np.full((4, 4), 9, np.uint8), "ids outside 0..8")])
def test_auto_mask_rejects_bad_labels(bad, match):
    with pytest.raises(SkyrouteError, match=match):
        auto_mask(bad, kernel=3)


@pytest.mark.parametrize("kernel", [0, -3, 2.5, True, "151"])
def test_auto_mask_rejects_bad_kernel(kernel):
    with pytest.raises(SkyrouteError, match="kernel must be a positive integer"):
        auto_mask(street(), kernel=kernel)


def test_read_mask_formats(tmp_path):
    want = np.zeros((20, 30), bool)
    want[5:10, 3:25] = True
    grey = tmp_path / "grey.png"
    Image.fromarray(want.astype(np.uint8) * 255).save(grey)
    np.testing.assert_array_equal(read_mask(grey, (20, 30)), want)
    rgb = np.zeros((20, 30, 3), np.uint8)
    rgb[want] = (255, 0, 0)  # drawn in red
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    np.testing.assert_array_equal(read_mask(tmp_path / "rgb.png", (20, 30, 3)), want)
    rgba = np.dstack([rgb, np.full((20, 30), 255, np.uint8)])  # alpha is ignored
    Image.fromarray(rgba).save(tmp_path / "rgba.png")
    np.testing.assert_array_equal(read_mask(tmp_path / "rgba.png", (20, 30)), want)
    Image.fromarray(want.astype(np.uint16) * 1000).save(tmp_path / "deep.png")
    np.testing.assert_array_equal(read_mask(tmp_path / "deep.png", (20, 30)), want)


def test_read_mask_errors(tmp_path):
    Image.fromarray(np.zeros((20, 30), np.uint8)).save(tmp_path / "m.png")
    with pytest.raises(SkyrouteError, match="30x20 pixels, the image is 40x20"):
        read_mask(tmp_path / "m.png", (20, 40))
    with pytest.raises(SkyrouteError, match="not found"):
        read_mask(tmp_path / "missing.png", (20, 30))
    (tmp_path / "junk.png").write_bytes(b"not a png at all")
    with pytest.raises(SkyrouteError, match="cannot read mask"):
        read_mask(tmp_path / "junk.png", (20, 30))


def test_random_masks_cover_the_requested_range_and_repeat_by_seed():
    for kind in ("strokes", "blobs", "buildings"):
        fracs = []
        for seed in range(6):
            m = random_mask((64, 64), np.random.default_rng(seed), kinds=(kind,),
                            coverage=(0.1, 0.6))
            assert m.dtype == bool and m.shape == (64, 64)
            fracs.append(m.mean())
        assert 0.1 <= min(fracs) and max(fracs) <= 0.6
        assert len(set(fracs)) > 1  # not the same hole every time
    a = random_mask((64, 64), np.random.default_rng(3))
    b = random_mask((64, 64), np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(SkyrouteError, match="unknown mask kind 'circles'"):
        random_mask((64, 64), np.random.default_rng(0), kinds=("circles",))
