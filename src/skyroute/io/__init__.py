"""Reading and writing files: the edges of skyroute (the core works on arrays).

Each submodule is a public part (`skyroute.io.images`, `skyroute.io.routes`, ...).
"""

__all__ = [
    "atomic",
    "costs",
    "files",
    "frames",
    "geotiff",
    "images",
    "interrupts",
    "outdir",
    "outputs",
    "rosmap",
    "routes",
    "tables",
    "weights",
]
