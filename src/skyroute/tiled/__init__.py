"""Survey-sized orthomosaics: windowed input, tiled perception on Dask with disk-backed
blending, planning on the full-resolution cost map, a Cloud-Optimized GeoTIFF cost map.

    source.py    spool any image into a disk-backed array, a band of rows at a time
    store.py     raw arrays in a temporary folder, mapped a band at a time
    perceive.py  tiles as Dask tasks (networks loaded once per worker), blended on disk
    plan.py      the cost map band by band; exact and coarse-to-fine planning
    outputs.py   the route files from mapped arrays, plus costmap.tif (COG)
    task.py      one tile's task: the tile through `perceive`, weighted for the blend
    cluster.py   the Dask client and the plugin its workers load the networks with

The tiled path of `skyroute plan` is `skyroute.cli.tiled`.
"""

__all__ = [
    "cluster",
    "outputs",
    "perceive",
    "plan",
    "source",
    "store",
    "task",
]
