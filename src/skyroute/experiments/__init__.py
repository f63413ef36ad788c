"""skyroute.experiments: the paper's experiments and the demo, quantified, with tables.

Each submodule is a public part: `run` (the three experiments of `skyroute evaluate`:
`masking`, `inpainting`, `planning`), `report` and `findings`, `perceptions`, `drive` and
`drive_eval` (`skyroute evaluate drive`), `demo`; `common` and `stats` serve them.
"""

__all__ = [
    "common",
    "demo",
    "drive",
    "drive_eval",
    "findings",
    "inpainting",
    "masking",
    "perceptions",
    "planning",
    "report",
    "run",
    "stats",
]
