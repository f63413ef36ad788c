"""skyroute.datasets: dataset folders and seed splits, the layouts every reader shares.

`read_dataset(dir) -> Dataset` (`load(i) -> Sample`, `pair(i, target)`, `seeds()`);
`write_scene(dir, scene)` writes one synthetic scene in the layout (`folder`). Training
reads the same folders through `open_folder(dir, target)` / `open_folders` (`segmentation`,
a thin view over `Dataset`), real photos with colour masks through `open_colour_dataset`
(`colourmasks`) and several real sets at once through `open_real_sets` (`realsets`). The
seed ranges of the train, validation and test splits and their checks are in `seeds`.
Names load on first use; none of these imports torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyroute.lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(["Dataset", "Sample", "read_dataset", "scene_name", "write_scene"],
                    "folder"),
    **dict.fromkeys(["open_folder", "open_folders"], "segmentation"),
    **dict.fromkeys(["open_colour_dataset", "read_mapping"], "colourmasks"),
    "open_real_sets": "realsets",
    **dict.fromkeys(["check_training_seeds", "check_validation_seeds", "held_out",
                     "split_of"], "seeds"),
}
__all__ = [
    "Dataset",
    "Sample",
    "check_training_seeds",
    "check_validation_seeds",
    "held_out",
    "open_colour_dataset",
    "open_folder",
    "open_folders",
    "open_real_sets",
    "read_dataset",
    "read_mapping",
    "scene_name",
    "split_of",
    "write_scene",
]
__getattr__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skyroute.datasets.colourmasks import open_colour_dataset, read_mapping
    from skyroute.datasets.folder import Dataset, Sample, read_dataset, scene_name, write_scene
    from skyroute.datasets.realsets import open_real_sets
    from skyroute.datasets.seeds import (
        check_training_seeds,
        check_validation_seeds,
        held_out,
        split_of,
    )
    from skyroute.datasets.segmentation import open_folder, open_folders
