"""skyroute.world: the synthetic city, its drone camera, and datasets with exact ground truth."""

from skyroute.world.camera import Camera
from skyroute.world.layout import World, generate_world
from skyroute.world.scene import Scene, make_scene, scene_from_world

__all__ = ["Camera", "Scene", "World", "generate_world", "make_scene", "scene_from_world"]
