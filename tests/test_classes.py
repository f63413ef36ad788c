import json

import numpy as np
import pytest

from skyroute import classes
from skyroute.errors import SkyrouteError


def test_required_classes_and_costs():
    for name in ["road", "lane_marking", "sidewalk", "vegetation", "tree", "building", "vehicle"]:
        assert classes.NAMES[classes.id_of(name)] == name
    costs = classes.default_costs()
    assert costs.shape == (classes.NUM_CLASSES,)
    assert costs[classes.id_of("road")] == 1 and costs[classes.id_of("lane_marking")] == 1
    assert costs[classes.id_of("building")] == 10
    assert np.array_equal(classes.navigable(), costs == 1)


def test_ids_are_positions():
    assert [c.id for c in classes.CLASSES] == list(range(classes.NUM_CLASSES))


def test_unknown_class_is_clear_error():
    with pytest.raises(SkyrouteError, match="unknown class 'lava'"):
        classes.id_of("lava")


def test_costs_from_mapping_overrides_and_validates():
    c = classes.costs_from_mapping({"sidewalk": 2.5, "building": float("inf")})
    assert c[classes.id_of("sidewalk")] == 2.5 and np.isinf(c[classes.id_of("building")])
    with pytest.raises(SkyrouteError, match=">= 0"):
        classes.costs_from_mapping({"road": -1})
    with pytest.raises(SkyrouteError, match="unknown class"):
        classes.costs_from_mapping({"lava": 1})


def test_colorize_and_json():
    lab = np.array([[0, 5], [6, 200]], np.uint8)
    rgb = classes.colorize(lab)
    assert rgb.shape == (2, 2, 3) and tuple(rgb[0, 1]) == classes.CLASSES[5].colour
    assert tuple(rgb[1, 1]) == (0, 0, 0)
    table = json.loads(classes.classes_json())["classes"]
    assert [r["name"] for r in table] == list(classes.NAMES)
