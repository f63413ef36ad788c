"""Seed ranges: which scenes are for training, validation and held-out testing.

Keeping them disjoint is what makes validation and test numbers honest. Seeds at or above
`OUTSIDE_START` are reserved for outside evaluation: never train or tune on them.

Layout of the seed line (a scene's seed is in its `scenes/NAME.json`)::

    0 - 99,999            train        what networks learn from
    100,000 - 199,999     val          what chooses checkpoints, temperatures, thresholds
    200,000 - 299,999     test         what measures, never chooses
    300,000 - 999,999     unassigned
    1,000,000 and above   outside      reserved for evaluation outside skyroute
"""

from __future__ import annotations

from skyroute.errors import SkyrouteError

TRAIN = range(0, 100_000)
VAL = range(100_000, 200_000)
TEST = range(200_000, 300_000)
OUTSIDE_START = 1_000_000

SPLITS: dict[str, range] = {"train": TRAIN, "val": VAL, "test": TEST}


def split_of(seed: int) -> str:
    """Name of the split a seed belongs to: train, val, test, outside or unassigned.

    Examples
    --------
    >>> split_of(7), split_of(150_000), split_of(250_000), split_of(2_000_000)
    ('train', 'val', 'test', 'outside')
    """
    if seed < 0:
        raise SkyrouteError(f"seeds are >= 0, got {seed}")
    for name, rng in SPLITS.items():
        if seed in rng:
            return name
    return "outside" if seed >= OUTSIDE_START else "unassigned"


def seeds(split: str, count: int, start: int = 0) -> range:
    """`count` consecutive seeds of a split, from its `start`-th seed on.

    Examples
    --------
    >>> seeds("val", 3, start=2)
    range(100002, 100005)
    """
    if split not in SPLITS:
        raise SkyrouteError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")
    rng = SPLITS[split]
    if count < 0 or start < 0 or start + count > len(rng):
        raise SkyrouteError(f"split {split!r} has {len(rng)} seeds; asked {start}+{count}")
    return range(rng.start + start, rng.start + start + count)


def held_out(seed: int) -> bool:
    """Whether a seed is for measuring only: the test split or reserved for outside use.

    Examples
    --------
    >>> held_out(100_000), held_out(200_000), held_out(1_000_000)
    (False, True, True)
    """
    return seed in TEST or seed >= OUTSIDE_START


def check_validation_seeds(seeds, what: str) -> None:
    """Refuse (`SkyrouteError`) a choice made on held-out seeds: weights, checkpoints and
    temperatures are chosen on validation scenes, the test split only measures.

    Examples
    --------
    >>> check_validation_seeds([100000, 100001], "data/val")
    >>> check_validation_seeds([200000], "data/test")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: data/test holds held-out (test) seeds, e.g. 200000: ...
    """
    held = [int(s) for s in (seeds or ()) if held_out(int(s))]
    if held:
        raise SkyrouteError(f"{what} holds held-out (test) seeds, e.g. {held[0]}: choose on "
                            "validation scenes; the test split only measures")


def check_training_seeds(seeds, what: str, *, allow: bool = False) -> int:
    """How many of `seeds` are held out; a `SkyrouteError` when any is, unless `allow`.

    Training or tuning on test scenes would flatter every number measured on them, so it
    takes an explicit `--allow-test-seeds`, which the model card then records.

    Examples
    --------
    >>> check_training_seeds([1, 200_000], "data/mixed", allow=True)
    1
    """
    held = [int(s) for s in (seeds or ()) if held_out(int(s))]
    if held and not allow:
        raise SkyrouteError(
            f"{what} holds scenes with held-out seeds (e.g. {held[0]}, "
            f"{split_of(held[0])}): test seeds {TEST.start}-{TEST.stop - 1} and seeds >= "
            f"{OUTSIDE_START} are for measuring, not training; pass --allow-test-seeds to "
            "train on them anyway (the model card records it)")
    return len(held)
