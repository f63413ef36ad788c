import numpy as np

from skyroute.viz.pictures import (
    colour_scalar,
    draw_points,
    draw_routes,
    grid_picture,
    overlay_mask,
    panels_picture,
    viridis_lut,
)


def test_route_is_drawn_where_the_cells_are():
    img = np.full((60, 80, 3), 128, np.uint8)
    cells = np.array([[30, c] for c in range(10, 70)])
    out = draw_routes(img, [cells], colours=[(255, 0, 0)], width=3, markers=False)
    assert out.shape == img.shape and out.dtype == np.uint8
    red = (out[..., 0] > 200) & (out[..., 1] < 60)
    rows, cols = np.nonzero(red)
    assert rows.min() >= 27 and rows.max() <= 33  # along row 30, about 3 px wide
    assert cols.min() <= 12 and cols.max() >= 67
    assert not red[:20].any() and not red[40:].any()
    out = draw_routes(img, [cells])  # markers: green start, red goal
    g = out[30, 10]
    assert g[1] > 150 and g[0] < 100


def test_colour_scalar_is_monotone_and_marks_bad():
    v = np.linspace(0, 1, 256).reshape(16, 16)
    v[0, 0] = np.inf
    out = colour_scalar(v)
    assert tuple(out[0, 0]) == (0, 0, 0)
    lut = viridis_lut()
    assert lut.shape == (256, 3)
    assert tuple(lut[0]) == (68, 1, 84) and tuple(lut[-1]) == (253, 231, 37)
    # viridis brightens monotonically: the green channel rises with the value
    g = out.reshape(-1, 3)[1:, 1].astype(int)
    assert np.all(np.diff(g) >= 0)
    assert colour_scalar(np.array([[1.0, 10.0, 100.0]]), log=True)[0, 1, 1] > 100  # mid value


def test_overlay_and_grid():
    img = np.zeros((20, 30, 3), np.uint8)
    m = np.zeros((20, 30), bool)
    m[5:10] = True
    o = overlay_mask(img, m, (255, 0, 0), 0.5)
    assert (o[m, 0] > 100).all() and (o[~m] == 0).all()
    g = grid_picture([("a", img), ("b", img), ("c", img), ("d", img)], columns=2)
    assert g.shape[0] > 2 * 20 and g.shape[1] >= 2 * 30


def test_panels_has_six_tiles():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (40, 40, 3), dtype=np.uint8)
    lab = rng.integers(0, 7, (40, 40)).astype(np.uint8)
    cost = rng.uniform(1, 10, (40, 40))
    out = panels_picture(img, lab == 5, img, lab, rng.random((40, 40)).astype(np.float32),
                         cost, np.array([[0, 0], [1, 1]]))
    assert out.shape[1] >= 3 * 40 and out.shape[0] >= 2 * 40
    # the input image appears unchanged in the first tile (below its title)
    h = out.shape[0]
    found = any(np.array_equal(out[y:y + 40, 8:48], img) for y in range(0, h - 40))
    assert found


def test_points_are_marked():
    img = np.zeros((100, 100, 3), np.uint8)
    out = draw_points(img, [(20, 30), (70, 80)])
    for r, c in ((20, 30), (70, 80)):
        patch = out[r - 5:r + 6, c - 5:c + 6]
        assert (patch.max(axis=-1) > 0).mean() > 0.5
    assert (out[45:55, 45:55] == 0).all()
