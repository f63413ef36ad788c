"""Regenerate the example photos in this folder and check their start and goal points.

    .venv/bin/python examples/make_examples.py                 # synthetic.jpg
    .venv/bin/python examples/make_examples.py --dubai ../shared/realdata/dubai
                                                               # also dubai.jpg

synthetic.jpg is test-split scene 200007 at 512² (never used to train or tune anything).
dubai.jpg is a full-resolution crop of a public-domain (CC0) photo of Dubai (tile 8, part 4;
see README.md here). Both are checked: the start and goal written in README.md must lie on
road in the ground truth (and, for the synthetic scene, on road the camera sees).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SYNTHETIC_SEED = 200_007
SYNTHETIC_SIZE = 512
#: (row, col) of the start and goal used in README.md, in each example.
SYNTHETIC_POINTS = ((40, 495), (495, 16))
DUBAI_PART = "tile8/images/image_part_004.jpg"
DUBAI_CROP = (300, 0, 576, 768)  # top, left, height, width in the original photo
DUBAI_POINTS = ((451, 131), (510, 392))
DUBAI_ROAD = (110, 193, 228)


def synthetic() -> None:
    from PIL import Image

    from skyroute.classes import navigable
    from skyroute.world import make_scene

    scene = make_scene(SYNTHETIC_SEED, SYNTHETIC_SIZE)
    nav = navigable()
    on_road = nav[scene.ground_labels] & nav[scene.labels] & ~scene.occluded
    for name, (r, c) in zip(("start", "goal"), SYNTHETIC_POINTS, strict=True):
        if not on_road[r, c]:
            raise SystemExit(f"synthetic {name} ({r}, {c}) is not on visible road")
    Image.fromarray(scene.image).save(HERE / "synthetic.jpg", format="JPEG", quality=90)
    print(f"wrote {HERE / 'synthetic.jpg'}: seed {SYNTHETIC_SEED}, start/goal (row, col) "
          f"{SYNTHETIC_POINTS[0]} / {SYNTHETIC_POINTS[1]} on visible road")


def dubai(root: Path) -> None:
    from PIL import Image

    top, left, h, w = DUBAI_CROP
    box = (left, top, left + w, top + h)
    photo = Image.open(root / DUBAI_PART).convert("RGB").crop(box)
    mask_path = (root / DUBAI_PART).parent.parent / "masks" / "image_part_004.png"
    mask = np.asarray(Image.open(mask_path).convert("RGB").crop(box))
    road = (mask == np.array(DUBAI_ROAD, np.uint8)).all(axis=2)
    for name, (r, c) in zip(("start", "goal"), DUBAI_POINTS, strict=True):
        if not road[r, c]:
            raise SystemExit(f"dubai {name} ({r}, {c}) is not on road in the mask")
    photo.save(HERE / "dubai.jpg", format="JPEG", quality=90)
    print(f"wrote {HERE / 'dubai.jpg'}: {w}x{h} crop of {DUBAI_PART}, start/goal (row, col) "
          f"{DUBAI_POINTS[0]} / {DUBAI_POINTS[1]} on road in the mask")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dubai", default=None, metavar="DIR",
                   help="the Dubai set's folder (tileN/images, tileN/masks); also writes "
                        "dubai.jpg")
    args = p.parse_args()
    synthetic()
    if args.dubai:
        dubai(Path(args.dubai))


if __name__ == "__main__":
    main()
