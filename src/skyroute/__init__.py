"""skyroute: risk-aware routes for a ground robot from one occluded drone photo."""

from skyroute.errors import SkyrouteError

__version__ = "0.1.0"
__all__ = ["SkyrouteError", "__version__"]
