"""Perspective and orthographic rendering of a `skyroute.world.grid.World`, with
exact occlusion ground truth.

Perspective: for each pixel the ray from the camera is marched down from the tallest
surface to the ground; a point at height `h` above ground position `p` (relative to the
image centre) lies on the ray through image position `q` when `p = q (A - h) / A`. The
first cell whose solid column or canopy slab contains the ray is what the pixel sees. The
march steps at most half a pixel sideways and a quarter metre down, so walls, roofs, canopy
edges and vehicles are all resolved. Cast shadows are traced the same way towards the sun.
The inner loops are numba-compiled (`cache=True`), everything else is plain numpy.
"""

from __future__ import annotations

import math

import cv2
import numba
import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.world.camera import Camera
from skyroute.world.grid import BUILDING, NONE, TREE, World
from skyroute.world.style import Look

GROUND, ROOF, WALL, HIGH = 0, 1, 2, 3


@numba.njit(cache=True, nogil=True, inline="always")
def _ray_steps(qn, hmax, altitude):
    """Samples of a ray `qn` pixels from the centre, from `hmax` down to the ground: at most
    a quarter metre down and half a pixel sideways per sample. Returns (steps, dh)."""
    dh = 0.25
    if qn > 0:
        dh = min(dh, 0.5 * altitude / qn)
    steps = int(math.ceil(hmax / dh))
    return steps, hmax / steps


@numba.njit(cache=True, nogil=True, inline="always")
def _probe(low_h, high_bot, high_top, altitude, qr, qc, h, first, dh, pr_prev, pc_prev):
    """One sample of a ray: what it meets at height `h` (GROUND = nothing) and where.

    A solid column is a ROOF when the ray enters it from above (first sample, same cell as
    the sample before, or within one step of its top), else a WALL."""
    n = low_h.shape[0]
    half = n / 2.0
    s = (altitude - h) / altitude
    ir = min(max(int(math.floor(qr * s + half)), 0), n - 1)
    ic = min(max(int(math.floor(qc * s + half)), 0), n - 1)
    lh = low_h[ir, ic]
    if lh > 0.0 and lh >= h:
        if first or (ir == pr_prev and ic == pc_prev) or lh - h <= dh:
            return ROOF, ir, ic, lh
        return WALL, ir, ic, h
    ht = high_top[ir, ic]
    if ht > 0.0 and high_bot[ir, ic] <= h and h <= ht:
        return HIGH, ir, ic, h
    return GROUND, ir, ic, 0.0


@numba.njit(cache=True, nogil=True)
def _trace_dense(low_h, high_bot, high_top, altitude, hmax, kind, hit_r, hit_c, hit_h):
    n = low_h.shape[0]
    half = n / 2.0
    for r in range(n):
        qr = r + 0.5 - half
        for c in range(n):
            qc = c + 0.5 - half
            qn = math.sqrt(qr * qr + qc * qc)
            kind[r, c] = GROUND
            hit_r[r, c] = r
            hit_c[r, c] = c
            hit_h[r, c] = 0.0
            if hmax <= 0.0:
                continue
            steps, dh = _ray_steps(qn, hmax, altitude)
            pr_prev = -1
            pc_prev = -1
            for k in range(steps + 1):
                h = hmax - k * dh
                if k == steps:
                    h = 0.0
                what, ir, ic, hh = _probe(low_h, high_bot, high_top, altitude, qr, qc, h,
                                          k == 0, dh, pr_prev, pc_prev)
                if what != GROUND:
                    kind[r, c] = what
                    hit_r[r, c] = ir
                    hit_c[r, c] = ic
                    hit_h[r, c] = hh
                    break
                pr_prev = ir
                pc_prev = ic



TILE = 8  # empty-space skipping: tile side in pixels


@numba.njit(cache=True, nogil=True)
def _trace(low_h, high_bot, high_top, tmax3, altitude, hmax, kind, hit_r, hit_c, hit_h):
    """The march of `_trace_dense`, skipping samples that provably hit nothing: while
    the ray is higher than everything within one tile of it (`tmax3`: tile maxima dilated
    by one tile), it can drop until it has moved one tile sideways or reached that height.
    It evaluates the same samples where anything could be hit, so the result is identical."""
    n = low_h.shape[0]
    half = n / 2.0
    for r in range(n):
        qr = r + 0.5 - half
        for c in range(n):
            qc = c + 0.5 - half
            qn = math.sqrt(qr * qr + qc * qc)
            kind[r, c] = GROUND
            hit_r[r, c] = r
            hit_c[r, c] = c
            hit_h[r, c] = 0.0
            if hmax <= 0.0:
                continue
            steps, dh = _ray_steps(qn, hmax, altitude)
            per_step = qn * dh / altitude  # pixels moved sideways per sample
            n_dist = steps
            if per_step > 0:
                n_dist = int(math.floor(TILE / per_step))
            pr_prev = -1
            pc_prev = -1
            k = 0
            while k <= steps:
                h = hmax - k * dh
                if k == steps:
                    h = 0.0
                what, ir, ic, hh = _probe(low_h, high_bot, high_top, altitude, qr, qc, h,
                                          k == 0, dh, pr_prev, pc_prev)
                if what != GROUND:
                    kind[r, c] = what
                    hit_r[r, c] = ir
                    hit_c[r, c] = ic
                    hit_h[r, c] = hh
                    break
                pr_prev = ir
                pc_prev = ic
                t3 = tmax3[ir // TILE, ic // TILE]
                last = k
                if h > t3 + 1e-4:
                    # samples j with hmax - j*dh > t3 (margin), within n_dist of k, not ground
                    kh = int(math.floor((hmax - t3 - 1e-4) / dh))
                    last = min(k + n_dist, kh, steps - 1)
                if last > k + 1:
                    hl = hmax - last * dh
                    sl = (altitude - hl) / altitude
                    pr_prev = int(math.floor(qr * sl + half))
                    pc_prev = int(math.floor(qc * sl + half))
                    pr_prev = min(max(pr_prev, 0), n - 1)
                    pc_prev = min(max(pc_prev, 0), n - 1)
                    k = last + 1
                else:
                    k += 1


def _tile_max3(world: World) -> np.ndarray:
    """Tallest thing in each TILE² tile and its 8 neighbours (for empty-space skipping)."""
    n = world.size
    t = -(-n // TILE)
    top = np.zeros((t * TILE, t * TILE), np.float32)
    top[:n, :n] = np.maximum(world.low_h, world.high_top)
    tiles = top.reshape(t, TILE, t, TILE).max(axis=(1, 3))
    pad = np.pad(tiles, 1)
    out = np.zeros_like(tiles)
    for dr in range(3):
        for dc in range(3):
            out = np.maximum(out, pad[dr:dr + t, dc:dc + t])
    return np.ascontiguousarray(out)


@numba.njit(cache=True, nogil=True)
def _shadows(low_h, high_bot, high_top, tmax3, sun_r, sun_c, rise, hmax,
             sh_ground, sh_low, sh_high):
    """For each cell and each of its surfaces (ground, top of the low column, top of the
    canopy): 1 if the way to the sun is blocked by a solid, 0.7 if only by foliage.
    Steps of one pixel; TILE steps at once while nothing within a tile can reach the ray
    (same result as stepping every pixel)."""
    n = low_h.shape[0]
    for r in range(n):
        for c in range(n):
            for which in range(3):
                if which == 0:
                    h0 = 0.0
                elif which == 1:
                    h0 = low_h[r, c]
                    if h0 <= 0.0:
                        continue
                else:
                    h0 = high_top[r, c]
                    if h0 <= 0.0:
                        continue
                shade = 0.0
                t = 1.0
                while True:
                    hr = h0 + t * rise
                    if hr > hmax:
                        break
                    ir = int(math.floor(r + 0.5 + t * sun_r))
                    ic = int(math.floor(c + 0.5 + t * sun_c))
                    if ir < 0 or ir >= n or ic < 0 or ic >= n:
                        break
                    if tmax3[ir // TILE, ic // TILE] <= hr + 0.05:
                        t += TILE  # nothing near can reach the ray for the next TILE px
                        continue
                    if low_h[ir, ic] > hr + 0.05:
                        shade = 1.0
                        break
                    if high_top[ir, ic] > hr + 0.05 and high_bot[ir, ic] <= hr:
                        shade = 0.7
                        if which == 2 and t < 3.0:
                            shade = 0.35  # self-shading inside the same crown: soft
                        break
                    t += 1.0
                if which == 0:
                    sh_ground[r, c] = shade
                elif which == 1:
                    sh_low[r, c] = shade
                else:
                    sh_high[r, c] = shade


def check_camera(world: World, camera: Camera) -> None:
    """The camera must see the whole world from above: same size, above everything."""
    if camera.size != world.size:
        raise SkyrouteError(f"camera size {camera.size} differs from world size {world.size}")
    top = world.max_height
    if not camera.altitude_m > top:
        raise SkyrouteError(
            f"altitude_m ({camera.altitude_m} m) must be above the tallest object in the "
            f"world ({top:.1f} m)")


def trace(world: World, camera: Camera, dense: bool = False) -> dict[str, np.ndarray]:
    """What each perspective pixel sees: `kind` (0 ground, 1 roof, 2 wall, 3 canopy),
    the ground cell `hit_r, hit_c` of the surface met and the height `hit_h` there.
    `dense=True` evaluates every sample of the march (the reference; same result,
    slower)."""
    check_camera(world, camera)
    n = world.size
    kind = np.empty((n, n), np.uint8)
    hit_r = np.empty((n, n), np.int32)
    hit_c = np.empty((n, n), np.int32)
    hit_h = np.empty((n, n), np.float32)
    args = (float(camera.altitude_m), float(world.max_height), kind, hit_r, hit_c, hit_h)
    if dense:
        _trace_dense(world.low_h, world.high_bot, world.high_top, *args)
    else:
        _trace(world.low_h, world.high_bot, world.high_top, _tile_max3(world), *args)
    return {"kind": kind, "hit_r": hit_r, "hit_c": hit_c, "hit_h": hit_h}


def shadow_maps(world: World, camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cast-shadow amount (0 lit … 1 fully shadowed) on ground, low tops and canopy tops."""
    n = world.size
    el = math.radians(world.sun_elevation_deg)
    az = math.radians(world.sun_azimuth_deg)
    sun_r, sun_c = -math.cos(az), math.sin(az)
    rise = camera.metres_per_pixel * math.tan(el)  # metres climbed per pixel towards the sun
    out = [np.zeros((n, n), np.float32) for _ in range(3)]
    _shadows(world.low_h, world.high_bot, world.high_top, _tile_max3(world), sun_r, sun_c,
             rise, float(world.max_height), *out)
    # soft penumbra
    return tuple(cv2.GaussianBlur(s, (0, 0), 0.8) for s in out)


def _lit(world: World, shadows, ambient: float = 0.5
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Lit colours of ground, low tops, canopy tops (per ground cell) and the wall factor;
    `ambient` is the light left in full shadow."""
    sg, sl, sh = shadows
    el = math.radians(world.sun_elevation_deg)
    amb = ambient
    sun = 0.9 + 0.1 * math.sin(el)
    ground = world.ground_rgb * (sun * (1 - (1 - amb) * sg))[..., None]
    low = world.low_rgb * (sun * (1 - (1 - amb) * sl))[..., None]
    high = world.high_rgb * (sun * (1 - (1 - amb) * sh))[..., None]
    az = math.radians(world.sun_azimuth_deg)
    s = np.array([-math.cos(az), math.sin(az)], np.float32) * math.cos(el)
    facing = np.clip(world.normal @ s, 0, 1)
    wall = 0.42 + 0.6 * facing
    return ground, low, high, wall


def _atmosphere(img: np.ndarray, look: Look) -> np.ndarray:
    """Haze (airlight mixed in), white-balance error and the tone curve, before the
    sensor adds its noise."""
    img = img * (1.0 - look.haze) + look.haze * np.asarray(look.haze_rgb, np.float32)
    img = img * np.asarray(look.gains, np.float32)
    img = 255.0 * np.power(np.clip(img, 0, 255) / 255.0, look.gamma)
    return img.astype(np.float32)


def _jpeg(img: np.ndarray, quality: int) -> np.ndarray:
    """The photo as it comes back from JPEG compression at `quality`."""
    ok, buf = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV always encodes a uint8 RGB array
        raise SkyrouteError("JPEG encoding failed")
    return np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])


PLAIN = Look()  # the classic camera


def _finish(rgb: np.ndarray, rng: np.random.Generator, tint: np.ndarray,
            look: Look = PLAIN) -> np.ndarray:
    """Camera: optical blur, atmosphere and colour balance, sensor noise, 8-bit, JPEG."""
    img = cv2.GaussianBlur(rgb.astype(np.float32), (0, 0), look.blur_px)
    if not look.clear_air:
        img = _atmosphere(img, look)
    img = img * tint[None, None, :] + rng.normal(0, look.noise_sd, img.shape).astype(np.float32)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return _jpeg(out, look.jpeg_quality) if look.jpeg_quality else out


def render_world(world: World, camera: Camera, rng: np.random.Generator | None = None,
                 look: Look | None = None) -> dict:
    """Render a world: perspective and orthographic images and labels, the occlusion mask.

    Returns a dict with the `skyroute.world.Scene` array fields (`image`,
    `labels`, `ortho_image`, `ortho_labels`, `ground_labels`, `occluded`,
    `heights`). `rng` draws the sensor noise and colour balance (default: a fixed seed,
    so that the output is deterministic); `look` (default: the classic camera) sets
    shadow strength, haze, white balance, blur, noise and JPEG, the same for both views.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    look = PLAIN if look is None else look
    t = trace(world, camera)
    kind, hr, hc, hh = t["kind"], t["hit_r"], t["hit_c"], t["hit_h"]
    ground, low, high, wall = _lit(world, shadow_maps(world, camera), look.ambient)

    # perspective colour and labels
    img = ground.copy()
    labels = world.ground_labels.copy()
    m = kind == ROOF
    img[m] = low[hr[m], hc[m]]
    labels[m] = world.low_cls[hr[m], hc[m]]
    m = kind == WALL
    wr, wc = hr[m], hc[m]
    wcol = world.wall_rgb[wr, wc] * wall[wr, wc][:, None]
    cls = world.low_cls[wr, wc]
    floor = np.mod(hh[m], 3.2) / 3.2
    nr, nc = world.normal[wr, wc, 0], world.normal[wr, wc, 1]
    along = np.mod((wr * -nc + wc * nr) * camera.metres_per_pixel, 2.8) / 2.8
    window = (cls == BUILDING) & (floor > 0.3) & (floor < 0.72) & (along > 0.15) & (along < 0.8)
    wcol = np.where(window[:, None], wcol * np.array([0.45, 0.5, 0.6], np.float32), wcol)
    img[m] = wcol
    labels[m] = cls
    m = kind == HIGH
    img[m] = high[hr[m], hc[m]]
    labels[m] = world.high_cls[hr[m], hc[m]]
    occluded = kind != GROUND

    # orthographic: top-most surface of each cell, seen from straight above
    ortho = ground.copy()
    olab = world.ground_labels.copy()
    m = world.low_h > 0
    ortho[m] = low[m]
    olab[m] = world.low_cls[m]
    m = world.high_top > 0
    ortho[m] = high[m]
    olab[m] = world.high_cls[m]
    olab[olab == NONE] = TREE  # defensive: never leak the "none" marker

    tint = (1.0 + rng.uniform(-0.04, 0.04, 3)).astype(np.float32) * rng.uniform(0.92, 1.08)
    return {
        "image": _finish(img, rng, tint, look),
        "labels": labels,
        "ortho_image": _finish(ortho, rng, tint, look),
        "ortho_labels": olab,
        "ground_labels": world.ground_labels.copy(),
        "occluded": occluded,
        "heights": world.heights,
    }


def render_ortho_only(world: World, camera: Camera,
                      rng: np.random.Generator | None = None) -> np.ndarray:
    """Top-down image without ray tracing: the baseline the benchmark compares against."""
    rng = np.random.default_rng(0) if rng is None else rng
    ground, low, high, _ = _lit(world, shadow_maps(world, camera))
    ortho = np.where((world.low_h > 0)[..., None], low, ground)
    ortho = np.where((world.high_top > 0)[..., None], high, ortho)
    return _finish(ortho, rng, np.ones(3, np.float32))
