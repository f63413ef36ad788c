"""skyroute.world: the synthetic city, its drone camera, and datasets with exact ground truth."""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyroute.lazy import lazy_exports

_EXPORTS = {
    "Camera": "camera",
    "Look": "style",
    "Style": "style",
    "draw_style": "style",
    "World": "grid",
    "generate_world": "layout",
    "Scene": "scene",
    "make_scene": "scene",
    "scene_from_world": "scene",
}
__all__ = [
    "Camera",
    "Look",
    "Scene",
    "Style",
    "World",
    "draw_style",
    "generate_world",
    "make_scene",
    "scene_from_world",
]
__getattr__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skyroute.world.camera import Camera
    from skyroute.world.grid import World
    from skyroute.world.layout import generate_world
    from skyroute.world.scene import Scene, make_scene, scene_from_world
    from skyroute.world.style import Look, Style, draw_style
