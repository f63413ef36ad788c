"""The drone camera, re-exported: it lives in `skyroute.camera` (the world and the occlusion
masks both use its geometry)."""

from skyroute.camera import Camera

__all__ = ["Camera"]
