"""The scene: every aligned view of one city photo, and the one call that makes it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skyroute.errors import SkyrouteError
from skyroute.ground import hidden_ground
from skyroute.world.camera import Camera
from skyroute.world.grid import World
from skyroute.world.layout import WORLD_DEFAULTS, generate_world
from skyroute.world.render import render_world
from skyroute.world.style import Look, check_style, draw_style

#: Default camera: 100 m up, field of view chosen for 0.25 m/pixel on the ground.
CAMERA_DEFAULTS: dict = {"altitude_m": 100.0, "fov_deg": None, "gsd_m": 0.25}


@dataclass(frozen=True, eq=False)
class Scene:
    """One drone photo with exact ground truth; all arrays `(H, W)` aligned on the ground.

    `image`/`labels`: the perspective view (input); `ortho_image`/`ortho_labels`:
    straight top-down, no lean; `ground_labels`: what lies on the ground under everything;
    `occluded`: the ground at this pixel is hidden from the camera; `heights`: metres.
    """

    image: np.ndarray
    labels: np.ndarray
    ortho_image: np.ndarray
    ortho_labels: np.ndarray
    ground_labels: np.ndarray
    occluded: np.ndarray
    heights: np.ndarray
    camera: Camera
    seed: int
    style: str = "classic"

    @property
    def hidden_ground(self) -> np.ndarray:
        """Occluded ground that is not a building footprint: what masks and inpainters must
        recover."""
        return hidden_ground(self.occluded, self.ground_labels)


def _camera_from(size: int, opts: dict) -> Camera:
    alt = float(opts["altitude_m"])
    if opts["fov_deg"] is not None:
        return Camera(alt, float(opts["fov_deg"]), size)
    return Camera.from_gsd(alt, float(opts["gsd_m"]), size)


def split_options(options: dict) -> tuple[dict, dict]:
    """Separate camera options from world options; unknown names are an error."""
    known = set(CAMERA_DEFAULTS) | set(WORLD_DEFAULTS)
    unknown = sorted(set(options) - known)
    if unknown:
        raise SkyrouteError(
            f"unknown scene option(s): {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    cam = dict(CAMERA_DEFAULTS)
    cam.update({k: v for k, v in options.items() if k in CAMERA_DEFAULTS})
    if "fov_deg" in options and "gsd_m" in options and options["fov_deg"] is not None:
        raise SkyrouteError("give fov_deg or gsd_m, not both")
    world = {k: v for k, v in options.items() if k in WORLD_DEFAULTS}
    return cam, world


def scene_from_world(world: World, camera: Camera, seed: int = -1,
                     rng: np.random.Generator | None = None, look: Look | None = None,
                     style: str = "classic") -> Scene:
    """Render a given (e.g. hand-built) world into a `Scene`."""
    return Scene(camera=camera, seed=seed, style=style,
                 **render_world(world, camera, rng, look))


def make_scene(seed: int, size: int = 512, style: str = "classic", **options) -> Scene:
    """A random city seen by the drone camera; the same seed and style give the same scene
    bit for bit.

    `style`: `classic` (the original city), a region (`temperate`, `arid`,
    `dense`) with materials and camera drawn from the seed, or `random` (the seed also
    draws the region); see `skyroute.world.style`. `Scene.style` names the region.
    Options: camera `altitude_m` (100), `fov_deg` (None: derived from `gsd_m`, 0.25
    m/pixel), world `height_range_m` ((5, 40)), `density`, `tree_density`,
    `vehicle_density`, `rotation_deg`, `sun_elevation_deg`, `sun_azimuth_deg`.
    """
    check_style(style)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SkyrouteError(f"seed must be an integer >= 0, got {seed!r}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size <= 0:
        raise SkyrouteError(f"size must be a positive integer, got {size!r}")
    cam_opts, world_opts = split_options(options)
    camera = _camera_from(int(size), cam_opts)
    hr = world_opts.get("height_range_m", WORLD_DEFAULTS["height_range_m"])
    try:
        top = float(max(hr))
    except (TypeError, ValueError):
        raise SkyrouteError(f"height_range_m must be (low, high), got {hr!r}") from None
    if not camera.altitude_m > top + 1.0:
        raise SkyrouteError(
            f"altitude_m ({camera.altitude_m} m) must be above the tallest building "
            f"({top} m, height_range_m)")
    if not math.isfinite(camera.metres_per_pixel):
        raise SkyrouteError("camera has no finite ground sampling distance")
    drawn = draw_style(style, int(seed))
    rng = np.random.default_rng(int(seed))
    world = generate_world(rng, int(size), camera.metres_per_pixel, style=drawn, **world_opts)
    return scene_from_world(world, camera, int(seed), rng, drawn.look, drawn.name)
