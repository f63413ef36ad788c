"""Pictures of routes and of the pipeline's stages, drawn with PIL (fast to import).

`route_picture` is route.png; `panels_picture` is panels.png, the paper's Fig. 2 as one
picture: input, mask, inpainted, segmentation, uncertainty, cost map with the route. All
functions are pure: arrays in, `uint8` RGB arrays out.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from skyroute.classes import CLASSES, colorize

# Viridis at nine evenly spaced points; interpolated to a 256-entry table.
_VIRIDIS = np.array([
    (68, 1, 84), (71, 44, 122), (59, 82, 139), (44, 114, 142), (33, 145, 140),
    (40, 174, 128), (94, 201, 98), (173, 220, 48), (253, 231, 37)], dtype=np.float64)
ROUTE_COLOURS = ((230, 25, 75), (0, 130, 200), (255, 225, 25), (245, 130, 48),
                 (145, 30, 180), (70, 240, 240), (240, 50, 230), (60, 180, 75))


def viridis_lut() -> np.ndarray:
    """`(256,3)` uint8 viridis colour table."""
    x = np.linspace(0, 1, 256)
    anchors = np.linspace(0, 1, len(_VIRIDIS))
    return np.stack([np.interp(x, anchors, _VIRIDIS[:, i]) for i in range(3)], axis=1) \
        .round().astype(np.uint8)


def colour_scalar(values: np.ndarray, vmin: float | None = None, vmax: float | None = None,
                  *, log: bool = False, bad: tuple[int, int, int] = (0, 0, 0)) -> np.ndarray:
    """RGB picture of a scalar field (viridis); non-finite cells are drawn in `bad`."""
    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v) & ((v > 0) if log else True)
    if log:
        v = np.where(finite, np.log10(np.where(finite, v, 1.0)), 0.0)
    if not finite.any():
        out = np.zeros(v.shape + (3,), np.uint8)
        out[:] = bad
        return out
    lo = float(v[finite].min()) if vmin is None else (np.log10(vmin) if log else vmin)
    hi = float(v[finite].max()) if vmax is None else (np.log10(vmax) if log else vmax)
    t = np.zeros_like(v) if hi <= lo else (np.where(finite, v, lo) - lo) / (hi - lo)
    idx = np.clip(np.rint(t * 255), 0, 255).astype(np.uint8)
    out = viridis_lut()[idx]
    out[~finite] = bad
    return out


def overlay_mask(image: np.ndarray, mask: np.ndarray, colour=(255, 0, 0), alpha=0.55
                 ) -> np.ndarray:
    """The image with the mask's cells tinted."""
    out = np.asarray(image, dtype=np.float64).copy()
    m = np.asarray(mask, dtype=bool)
    out[m] = (1 - alpha) * out[m] + alpha * np.asarray(colour, dtype=np.float64)
    return out.round().astype(np.uint8)


def draw_routes(image: np.ndarray, routes: Sequence[np.ndarray],
                colours: Sequence[tuple[int, int, int]] | None = None, *,
                width: int | None = None, markers: bool = True) -> np.ndarray:
    """The image with each route (cells `(N,2)` row, col) drawn as a line, start marked with
    a green dot and goal with a red one; lines get a thin dark outline to stand out."""
    img = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).convert("RGB")
    h, w = image.shape[:2]
    lw = width or max(2, round(max(h, w) / 170))
    draw = ImageDraw.Draw(img)
    colours = colours or ROUTE_COLOURS
    for i, cells in enumerate(routes):
        cells = np.asarray(cells).reshape(-1, 2)
        if len(cells) == 0:
            continue
        pts = [(float(c) + 0.5, float(r) + 0.5) for r, c in cells]
        if len(pts) == 1:
            pts = pts * 2
        draw.line(pts, fill=(20, 20, 20), width=lw + 2, joint="curve")
        draw.line(pts, fill=tuple(colours[i % len(colours)]), width=lw, joint="curve")
    if markers:
        rad = lw + 3
        for cells in routes:
            cells = np.asarray(cells).reshape(-1, 2)
            if len(cells) == 0:
                continue
            for (r, c), fill in ((cells[0], (0, 200, 0)), (cells[-1], (220, 0, 0))):
                x, y = float(c) + 0.5, float(r) + 0.5
                draw.ellipse((x - rad, y - rad, x + rad, y + rad), fill=fill,
                             outline=(255, 255, 255), width=2)
    return np.asarray(img, dtype=np.uint8)


def draw_points(image: np.ndarray, points: Sequence[tuple[int, int]]) -> np.ndarray:
    """The image with numbered markers (1, 2, …) at `(row, col)` points."""
    img = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).convert("RGB")
    draw = ImageDraw.Draw(img)
    rad = max(6, round(max(image.shape[:2]) / 60))
    font = _font(int(rad * 1.5))
    for i, (r, c) in enumerate(points):
        x, y = float(c) + 0.5, float(r) + 0.5
        draw.ellipse((x - rad, y - rad, x + rad, y + rad), fill=(255, 225, 25),
                     outline=(20, 20, 20), width=2)
        draw.text((x, y), str(i + 1), fill=(0, 0, 0), font=font, anchor="mm")
    return np.asarray(img, dtype=np.uint8)


def route_picture(image: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """route.png: the route drawn on the input image."""
    return draw_routes(image, [cells])


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # Pillow without FreeType
        return ImageFont.load_default()


def _resize(tile: np.ndarray, side: int) -> np.ndarray:
    h, w = tile.shape[:2]
    s = side / max(h, w)
    if s >= 1:
        return tile
    size = (max(1, round(w * s)), max(1, round(h * s)))
    return np.asarray(Image.fromarray(tile).resize(size, Image.Resampling.BILINEAR))


def grid_picture(tiles: Sequence[tuple[str, np.ndarray]], columns: int = 3,
                 tile_side: int = 384) -> np.ndarray:
    """Titled tiles (RGB arrays) on a white grid; tiles larger than `tile_side` are shrunk."""
    small = [(title, _resize(np.asarray(t, dtype=np.uint8), tile_side)) for title, t in tiles]
    font = _font(15)
    th = max(t.shape[0] for _, t in small)
    tw = max(max(t.shape[1] for _, t in small),
             max(int(font.getlength(title)) + 4 for title, _ in small))
    pad, head = 8, 24
    rows = -(-len(small) // columns)
    canvas = Image.new("RGB", (columns * (tw + pad) + pad, rows * (th + head + pad) + pad),
                       (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    for i, (title, tile) in enumerate(small):
        x = pad + (i % columns) * (tw + pad)
        y = pad + (i // columns) * (th + head + pad)
        draw.text((x, y + 3), title, fill=(0, 0, 0), font=font)
        canvas.paste(Image.fromarray(tile), (x, y + head))
    return np.asarray(canvas, dtype=np.uint8)


def class_legend(width: int) -> np.ndarray:
    """A white strip, `width` pixels wide, with one colour swatch and name per class."""
    font = _font(15)
    items = [(c.colour, c.name.replace("_", " ")) for c in CLASSES]
    sizes = [22 + int(font.getlength(name)) + 16 for _, name in items]
    rows, x, row = [], 0, []
    for item, size in zip(items, sizes, strict=True):
        if row and x + size > width - 16:
            rows.append(row)
            row, x = [], 0
        row.append((item, x))
        x += size
    rows.append(row)
    canvas = Image.new("RGB", (width, 8 + 24 * len(rows)), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    for i, row in enumerate(rows):
        y = 4 + 24 * i
        for ((colour, name), x0) in row:
            draw.rectangle((8 + x0, y + 2, 8 + x0 + 16, y + 18), fill=tuple(colour),
                           outline=(0, 0, 0))
            draw.text((8 + x0 + 22, y + 2), name, fill=(0, 0, 0), font=font)
    return np.asarray(canvas, dtype=np.uint8)


def titled(picture: np.ndarray, title: str, *, colour=(0, 0, 0)) -> np.ndarray:
    """The picture below a line of title text (wrapped to the picture's width)."""
    font = _font(17)
    width = picture.shape[1]
    lines, line = [], ""
    for word in title.split(" "):
        trial = f"{line} {word}".strip()
        if line and font.getlength(trial) > width - 16:
            lines.append(line)
            line = word
        else:
            line = trial
    lines.append(line)
    head = 10 + 22 * len(lines)
    canvas = Image.new("RGB", (width, head + picture.shape[0]), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    for i, text in enumerate(lines):
        draw.text((8, 6 + 22 * i), text, fill=tuple(colour), font=font)
    canvas.paste(Image.fromarray(np.ascontiguousarray(picture, dtype=np.uint8)), (0, head))
    return np.asarray(canvas, dtype=np.uint8)


def coordinate_grid(image: np.ndarray, step: int | None = None) -> np.ndarray:
    """The image inside a white frame with a labelled coordinate grid, for picking points.

    Lines every `step` pixels (default: about eight across the longer side, rounded to 10,
    25, 50, 100, …). The top and bottom edges are labelled with x (= column), the left and
    right edges with y (= row), origin top-left; `skyroute plan` takes either convention
    (`--start R,C` or `--start-xy X,Y`).
    """
    img = np.ascontiguousarray(image, dtype=np.uint8)
    h, w = img.shape[:2]
    if step is None:
        raw = max(h, w) / 8
        step = next((s for s in (10, 25, 50, 100, 250, 500, 1000, 2500) if s >= raw), 5000)
    font = _font(14)
    label = max(int(font.getlength(str(max(h, w)))), 20)
    pad_x, pad_top, pad_bottom = label + 12, 24, 26
    canvas = Image.new("RGB", (w + 2 * pad_x, h + pad_top + pad_bottom), (255, 255, 255))
    canvas.paste(Image.fromarray(img), (pad_x, pad_top))
    draw = ImageDraw.Draw(canvas, "RGBA")
    for x in range(0, w, step):
        px = pad_x + x
        draw.line((px, pad_top, px, pad_top + h - 1), fill=(255, 255, 0, 150), width=1)
        draw.text((px, pad_top - 4), str(x), fill=(0, 0, 0), font=font, anchor="mb")
        draw.text((px, pad_top + h + 4), str(x), fill=(0, 0, 0), font=font, anchor="mt")
    for y in range(0, h, step):
        py = pad_top + y
        draw.line((pad_x, py, pad_x + w - 1, py), fill=(255, 255, 0, 150), width=1)
        draw.text((pad_x - 4, py), str(y), fill=(0, 0, 0), font=font, anchor="rm")
        draw.text((pad_x + w + 4, py), str(y), fill=(0, 0, 0), font=font, anchor="lm")
    return titled(np.asarray(canvas.convert("RGB"), dtype=np.uint8),
                  f"x = column (top, bottom), y = row (left, right), origin top-left, lines "
                  f"every {step} px. skyroute plan takes --start ROW,COL (= y,x) or "
                  "--start-xy X,Y")


def panels_picture(image: np.ndarray, mask: np.ndarray | None, inpainted: np.ndarray,
                   labels: np.ndarray, uncertainty: np.ndarray, cost: np.ndarray,
                   cells: np.ndarray, *, title_suffix: str = "", mode: str = "inpaint",
                   visible_labels: np.ndarray | None = None, title: str | None = None,
                   warning: str | None = None) -> np.ndarray:
    """panels.png: the stages of the pipeline side by side (the paper's Fig. 2), a class
    legend below them and, when given, a `title` line above (and a `warning` in red).

    Only the stages of the perception `mode` are drawn: inpaint shows the mask and the fill,
    amodal the visible labels and the hidden-ground estimate (`mask`), raw neither.
    """
    mask = np.zeros(image.shape[:2], bool) if mask is None else mask
    u_max = float(np.nanmax(uncertainty)) if np.isfinite(uncertainty).any() else 0.0
    finite = np.isfinite(cost)
    cmin = float(cost[finite].min()) if finite.any() else 1.0
    cmax = float(cost[finite].max()) if finite.any() else 1.0
    cost_tile = draw_routes(colour_scalar(cost, log=cmin > 0), [cells])
    tiles = [("input", image)]
    if mode == "inpaint":
        tiles += [(f"mask ({100 * mask.mean():.1f}% of pixels)", overlay_mask(image, mask)),
                  ("inpainted" + title_suffix, inpainted),
                  ("segmentation (MC mean)", colorize(labels))]
    elif mode == "amodal":
        if visible_labels is not None:
            tiles.append(("what the camera sees", colorize(visible_labels)))
        tiles += [(f"hidden ground ({100 * mask.mean():.1f}% of pixels)",
                   overlay_mask(image, mask)),
                  ("ground under everything" + title_suffix, colorize(labels))]
    else:
        tiles.append(("segmentation" + title_suffix, colorize(labels)))
    tiles += [
        (f"uncertainty U (0 to {u_max:.3g})", colour_scalar(uncertainty, 0.0, u_max or None)),
        (f"cost {cmin:.3g} to {cmax:.3g} (log), route", cost_tile),
    ]
    grid = grid_picture(tiles)
    out = np.concatenate([grid, class_legend(grid.shape[1])], axis=0)
    if warning:
        out = titled(out, "WARNING: " + warning, colour=(200, 0, 0))
    if title:
        out = titled(out, title)
    return out
