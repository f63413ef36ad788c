import numpy as np
import pytest

from skyroute.errors import SkyrouteError
from skyroute.io.rosmap import (
    LETHAL,
    MAX_FINITE,
    costmap_values,
    costmap_yaml,
    costs_from_values,
    decode_pgm,
    encode_pgm,
    occupancy_of,
    parse_costmap_yaml,
)


def _cost(seed=0):
    rng = np.random.default_rng(seed)
    c = rng.uniform(1.0, 12.0, (30, 40))
    c[5:9, 10:20] = np.inf
    return c


def test_values_free_to_lethal():
    c = _cost()
    v, scale = costmap_values(c)
    assert v.dtype == np.uint8 and v.shape == c.shape
    assert (v[np.isinf(c)] == LETHAL).all() and (v[np.isfinite(c)] <= MAX_FINITE).all()
    assert v[np.unravel_index(np.argmin(c), c.shape)] == 0
    fin = np.isfinite(c)
    assert v[fin].max() == MAX_FINITE
    # monotone: a dearer cell never gets a smaller value
    order = np.argsort(c[fin])
    assert np.all(np.diff(v[fin][order].astype(int)) >= 0)
    back = costs_from_values(v, scale)
    assert np.allclose(back[fin], c[fin], atol=(scale.cost_max - scale.cost_min) / MAX_FINITE)
    assert np.isinf(back[~fin]).all()


def test_uniform_and_all_lethal():
    v, _ = costmap_values(np.full((4, 4), 3.0))
    assert (v == 0).all()
    v, _ = costmap_values(np.full((4, 4), np.inf))
    assert (v == LETHAL).all()


def test_refuses_nan_and_negative():
    for bad in (np.array([[np.nan, 1.0]]), np.array([[-1.0, 1.0]])):
        with pytest.raises(SkyrouteError, match="NaN or negative costs"):
            costmap_values(bad)


def test_pgm_roundtrip_and_header():
    v, _ = costmap_values(_cost(1))
    data = encode_pgm(v, "two\nlines")
    assert data.startswith(b"P5\n# two\n# lines\n40 30\n255\n")
    assert len(data) == len(b"P5\n# two\n# lines\n40 30\n255\n") + v.size
    assert np.array_equal(decode_pgm(data), v)
    with pytest.raises(SkyrouteError, match="truncated"):
        decode_pgm(data[:-5])


def test_map_server_reads_costs_back():
    # What nav2's map_server (scale mode, negate 1) and static layer (trinary off) do:
    # occupancy = f(pixel), cost = occupancy * 254 / 100, lethal at occupancy 100.
    values = np.arange(0, 255, dtype=np.uint8).reshape(1, -1)
    values = values[:, values[0] != 253]  # never written
    occ = occupancy_of(values)
    assert occ[0, 0] == 0 and occ[0, -1] == 100
    assert (occ[0, values[0] <= MAX_FINITE] < 100).all()  # finite costs stay drivable
    nav2_cost = np.where(occ >= 100, 254, (occ.astype(float) / 100 * 254).astype(int))
    assert np.abs(nav2_cost[0, :-1] - values[0, :-1].astype(int)).max() <= 3
    assert nav2_cost[0, -1] == 254


def test_yaml_has_map_server_keys():
    _, scale = costmap_values(_cost())
    text = costmap_yaml("costmap.pgm", 0.25, (10.0, -5.0), scale)
    d = parse_costmap_yaml(text)
    assert d["image"] == "costmap.pgm" and d["mode"] == "scale" and d["negate"] == 1
    assert d["resolution"] == 0.25 and d["origin"] == [10.0, -5.0, 0.0]
    assert 0 <= d["free_thresh"] < d["occupied_thresh"] < 1
    assert 254 / 255 > d["occupied_thresh"] > MAX_FINITE / 255
    with pytest.raises(SkyrouteError, match='resolution must be positive, got 0.0'):
        costmap_yaml("c.pgm", 0.0, (0, 0), scale)
