"""skyroute.datasets: dataset folders, the one layout that every reader and writer shares.

`read_dataset(dir) -> Dataset` (`load(i) -> Sample`, `pair(i, target)`, `seeds()`);
`write_scene(dir, scene)` writes one synthetic scene in the layout. Training reads the same
folders through `skyroute.datasets.segmentation.open_folder`, a thin view over `Dataset`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyroute.lazy import lazy_exports

__all__ = ["Dataset", "Sample", "read_dataset", "scene_name", "write_scene"]
__getattr__ = lazy_exports(__name__, dict.fromkeys(__all__, "folder"))

if TYPE_CHECKING:
    from skyroute.datasets.folder import Dataset, Sample, read_dataset, scene_name, write_scene
