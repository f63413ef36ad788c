"""skyroute: risk-aware routes for a ground robot from one occluded drone photo.

The one-call face of the library (the pipeline, loaded on first use so that importing
skyroute stays cheap)::

    import skyroute
    result = skyroute.plan_route(image, (40, 495), (495, 16))
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyroute.errors import SkyrouteError
from skyroute.lazy import lazy_exports

__version__ = "0.1.0"
__all__ = ["SkyrouteError", "__version__", "load_models", "perceive", "plan_route",
           "plan_routes", "route_on"]
__getattr__ = lazy_exports(__name__, dict.fromkeys(__all__[2:], "pipeline"))

if TYPE_CHECKING:
    from skyroute.pipeline import load_models, perceive, plan_route, plan_routes, route_on
