"""Synthetic datasets: render scenes of the city and write them as a dataset folder.

The folder layout, its writer (`write_scene`) and its one reader (`read_dataset`) live in
`skyroute.datasets.folder`; this adds the rendering, the resuming and the manifest.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable

from tqdm import tqdm

from skyroute.classes import classes_json
from skyroute.datasets.folder import record_options, scene_name, write_scene
from skyroute.errors import SkyrouteError
from skyroute.io.atomic import write_text
from skyroute.io.files import make_folder
from skyroute.world.style import check_style


def make_dataset(out: str | os.PathLike, seeds: Iterable[int], size: int = 512,
                 progress: bool = True, style: str = "classic", **options) -> list[str]:
    """Render and write the scenes of `seeds` in `style` (see `make_scene`); scenes
    already complete with the same size, options and style are kept (resumable).

    Writes `classes.json` first and `dataset.json` (seeds, size, style, options) when
    done.
    """

    from skyroute.world.scene import make_scene  # lazy: cv2, numba

    check_style(style)
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise SkyrouteError("count must be >= 1")
    out = make_folder(out, "dataset folder")
    write_text(out / "classes.json", classes_json())
    names = []
    for s in tqdm(seeds, desc=f"scenes → {out}", unit="scene", disable=not progress):
        name = scene_name(s)
        meta_path = out / "scenes" / f"{name}.json"
        if meta_path.exists():
            try:
                meta = json.loads(meta_path.read_text())
                if (meta.get("seed") == s and meta["camera"]["size"] == size
                        and meta.get("options", {}) == record_options(options)
                        and meta.get("style_asked", "classic") == style):
                    names.append(name)
                    continue
            except (ValueError, KeyError, TypeError, AttributeError, RecursionError):
                pass
        write_scene(out, make_scene(s, size, style=style, **options), name, options, style)
        names.append(name)
    manifest = {"seeds": [seeds[0], seeds[-1]], "count": len(seeds), "size": size,
                "style": style, "options": record_options(options)}
    write_text(out / "dataset.json", json.dumps(manifest, indent=2))
    return names
