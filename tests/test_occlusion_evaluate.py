"""Scoring of masks and inpainters against known ground truth (tiny hand-made scenes)."""

from types import SimpleNamespace

import numpy as np
import pytest

from skyroute.camera import Camera
from skyroute.classes import NUM_CLASSES, id_of
from skyroute.experiments.occlusion import (
    evaluate_inpainters,
    evaluate_masks,
    format_table,
    segment_fills,
)
from skyroute.ground import hidden_ground

ROAD, LANE, BUILDING, GRASS = (id_of(n) for n in ("road", "lane_marking", "building",
                                                   "vegetation"))
ROAD_RGB, GRASS_RGB, ROOF_RGB = (90, 90, 95), (60, 140, 50), (200, 60, 60)


def toy_scene():
    """32x32: a road on rows 10-19 with its marking on row 15; a building (footprint rows
    0-5) leans over rows 6-12 of the road at cols 0-15."""
    ground = np.full((32, 32), GRASS, np.uint8)
    ground[10:20] = ROAD
    ground[15] = LANE
    ground[0:6, 0:16] = BUILDING
    ortho = np.zeros((32, 32, 3), np.uint8)
    ortho[:] = GRASS_RGB
    ortho[10:20] = ROAD_RGB
    ortho[0:6, 0:16] = ROOF_RGB
    occluded = np.zeros((32, 32), bool)
    occluded[0:13, 0:16] = True
    labels = ground.copy()
    labels[0:13, 0:16] = BUILDING
    image = ortho.copy()
    image[occluded] = ROOF_RGB
    return SimpleNamespace(image=image, labels=labels, ortho_image=ortho, ground_labels=ground,
                           occluded=occluded, camera=Camera.from_gsd(100.0, 0.25, 32))


class ColourSegmenter:
    """Labels by colour: asphalt grey is road, red is building, everything else grass; the
    uncertainty is 1 on red pixels, else 0."""

    def predict(self, image, samples=1, seed=None, keep_samples=False):
        grey = (np.abs(image.astype(int) - ROAD_RGB).max(-1) < 20)
        red = image[..., 0] > 150
        labels = np.where(grey, ROAD, np.where(red, BUILDING, GRASS)).astype(np.uint8)
        probs = np.eye(NUM_CLASSES, dtype=np.float32)[labels].transpose(2, 0, 1)
        sp = np.repeat(probs[None], samples, 0) if keep_samples else None
        return SimpleNamespace(labels=labels, uncertainty=red.astype(np.float32),
                               sample_probs=sp)


def test_mask_scores():
    s = toy_scene()
    rows = evaluate_masks([s], [3, 31], lean_height_m=0)  # whole buildings, as in the paper
    # Hidden navigable = road rows 10-12 under the lean. Kernel 3 reaches rows 14-16 only.
    assert rows[0]["recall"] == 0 and rows[0]["mask"] == "3"
    big = rows[1]
    assert big["recall"] == 1.0
    # Mask = every building pixel (rows 0-12, cols 0-15); hidden ground is rows 6-12.
    assert big["precision"] == pytest.approx(7 / 13)
    assert big["masked_frac"] == pytest.approx(13 * 16 / 32**2)
    cam = evaluate_masks([s], [None])[0]
    assert cam["mask"] == "camera"


def test_inpainter_scores_on_the_hidden_ground():
    s = toy_scene()
    rows = {r["method"]: r for r in evaluate_inpainters(
        [s], ["none", "mean"], segmenter=ColourSegmenter(), seg_samples=2)}
    none, mean = rows["none"], rows["mean"]
    # Unfilled: the roof stays where grass (rows 6-9) and road (10-12) should be.
    assert none["road_iou"] == 0.0
    # Outside the hole only the roof over the footprint (rows 0-5) is red.
    assert none["u_in"] == 1.0 and none["u_out"] == pytest.approx(6 * 16 / (32 * 32 - 7 * 16))
    # Mean road colour everywhere in the hole: road rows right, grass rows wrong.
    assert mean["road_iou"] == pytest.approx(3 / 7)
    assert mean["u_in"] == 0.0
    assert mean["l1"] < none["l1"] and mean["psnr"] > none["psnr"]
    assert 0 < mean["road_iou_image"] <= 1
    text = format_table(list(rows.values()), ["method", "l1", "road_iou"])
    assert text.splitlines()[2].startswith("none")


def test_segment_fills_pools_the_samples_of_several_fills():
    seg = ColourSegmenter()
    a = np.zeros((4, 4, 3), np.uint8)
    a[:] = ROAD_RGB
    b = a.copy()
    b[:2] = GRASS_RGB  # the second fill disagrees on the top half
    labels, unc = segment_fills(seg, np.stack([a, b]), samples=4, seed=0)
    assert unc[2:].max() == 0  # both fills agree: no doubt
    assert unc[:2].min() > 0  # they disagree: variance across fills shows up
    labels1, unc1 = segment_fills(seg, a[None], samples=4, seed=0)
    assert (labels1 == ROAD).all() and unc1.max() == 0


def test_mask_figure_colours_hits_false_alarms_and_misses():
    from skyroute.viz.occlusion import FALSE, HIT, MISSED, mask_figure, mask_tile

    s = toy_scene()
    mask = np.zeros((32, 32), bool)
    mask[0:11, 0:16] = True  # rows 6-10 are hidden ground; rows 0-5 the building's footprint
    tile = mask_tile(s.image, mask, s)
    # Each tint pulls the pixel towards its colour's strongest channel.
    assert np.argmax(tile[8, 4].astype(int) - s.image[8, 4]) == np.argmax(HIT)
    assert np.argmax(tile[2, 4].astype(int) - s.image[2, 4]) == np.argmax(FALSE)
    assert tile[12, 4, 1] > s.image[12, 4, 1]  # hidden road on row 12, missed: yellow
    assert MISSED[1] > MISSED[2]
    np.testing.assert_array_equal(tile[25], s.image[25])  # visible ground, unmasked: as is
    picture = mask_figure(s, {"mask": mask})
    assert picture.dtype == np.uint8 and picture.shape[1] > 2 * 32


def test_inpaint_panels_run_the_models_and_the_figure_only_draws_them():
    from skyroute.experiments.occlusion import inpaint_panels
    from skyroute.viz.occlusion import inpaint_figure

    s = toy_scene()
    seg = ColourSegmenter()
    panels, labels = inpaint_panels(s, ["mean", "telea", "none"], segmenter=seg, seed=1)
    assert [t for t, _ in panels] == ["input + hole", "mean", "telea", "orthographic truth"]
    hole = hidden_ground(s.occluded, s.ground_labels)
    np.testing.assert_array_equal(panels[1][1][~hole], s.image[~hole])  # filled in the hole
    assert len(labels) == len(panels)
    np.testing.assert_array_equal(labels[-1], s.ground_labels)
    np.testing.assert_array_equal(labels[1], seg.predict(panels[1][1], samples=4).labels)
    assert inpaint_panels(s, ["mean"])[1] is None  # no segmenter: no second row
    one_row, two_rows = inpaint_figure(panels), inpaint_figure(panels, labels)
    assert one_row[:4] == two_rows[:4] == b"\x89PNG" and len(two_rows) > len(one_row)
