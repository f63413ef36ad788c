"""The house rules of tests/layering.py on skyroute's own tree.

`KNOWN` lists the violations of today, each under the work that removes it. The test fails
on any violation that is not in it, and on an entry that no longer happens (take it out:
the list only shrinks, and an empty list is the goal). `python tests/test_layers.py`
prints what the check finds now: new violations, entries to take out, and with `--known`
the known ones by reason; it exits 1 when there is something new or something to take out.
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

from layering import Violation, check, read_layers, report

ROOT = Path(__file__).resolve().parents[1]
PIPE = ("pipeline.py becomes the pipeline/ package, and the tiled path shares its "
        "composition (branch pipe)")
HOUSE = ("world/layout.py and perception/predict.py are split; the io/frames-io/geotiff and "
         "cli/plan-cli/tiled cycles and geotiff._to_uint8_rgb go (branch house)")
TRAIN = ("training moves to skyroute/training/, dataset readers and seed splits to "
         "skyroute/datasets/, evaluation to experiments/, and figures run no model (branch "
         "train)")
LIGHT = "the inpainter runs on ONNX Runtime; the occlusion/api-inpainter cycle goes (branch light)"
CLI = ("the handlers of cli/ import their modules inside themselves, most of them light; "
       "`skyroute --help` imports every cli module, so moved to the top they would load "
       "experiments, pipeline, viz, PIL and tqdm on start-up (no owner yet)")
WARM = ("cli/options warms numba's kernels through the private perception._moments: "
        "perception needs a public warm-up, as planning has (no owner yet)")

#: reason -> path under src/skyroute -> what is wrong there (`Violation.what`)
KNOWN: dict[str, dict[str, list[str]]] = {
    PIPE: {
        "cli/tiled.py": [
            "lazy import of skyroute.tiled.source loads no heavy module",
            "lazy import of skyroute.perception.predict loads no heavy module",
            "lazy import of skyroute.planning has no `# lazy: numba` comment",
            "lazy import of os loads no heavy module",
            "lazy import of skyroute.limits loads no heavy module",
            "function plan_tiled_command over 100 lines",
            "lazy import of skyroute.cli.options loads no heavy module",
            "lazy import of skyroute.cli.plan loads no heavy module",
            "lazy import of skyroute.io.frames loads no heavy module",
            "lazy import of skyroute.io.outdir loads no heavy module",
            "lazy import of skyroute.parsing loads no heavy module",
            "lazy import of skyroute.perception.netconfig loads no heavy module",
            "lazy import of skyroute.pipeline loads no heavy module",
            "lazy import of skyroute.tiled.perceive loads no heavy module",
            "lazy import of skyroute.tiled.store loads no heavy module",
            "lazy import of skyroute.tiled.outputs loads no heavy module",
            "lazy import of functools loads no heavy module",
            "lazy import of skyroute.tiled.plan loads no heavy module",
        ],
        "pipeline.py": [
            "over 500 lines",
            "lazy import of skyroute.perception loads no heavy module",
            "lazy import of skyroute.occlusion has no `# lazy: cv2` comment",
            "lazy import of skyroute.limits loads no heavy module",
            "lazy import of skyroute.camera loads no heavy module",
            "lazy import of skyroute.perception.predict loads no heavy module",
            "lazy import of skyroute.classes loads no heavy module",
            "lazy import of dataclasses loads no heavy module",
            "lazy import of skyroute.io.images loads no heavy module",
            "lazy import of skyroute.perception.ood loads no heavy module",
            "lazy import of skyroute.planning loads no heavy module",
            "lazy import of skyroute.planning has no `# lazy: numba` comment",
        ],
        "tiled/cluster.py": [
            "import cycle: skyroute.tiled.cluster, skyroute.tiled.perceive",
            "lazy import of skyroute.tiled.perceive loads no heavy module",
        ],
        "tiled/perceive.py": [
            "lazy import of skyroute.perception.predict loads no heavy module",
            "lazy import of skyroute.perception.netconfig loads no heavy module",
            "lazy import of skyroute.pipeline loads no heavy module",
            "function perceive_tiled over 100 lines",
            "lazy import of tqdm loads no heavy module",
            "lazy import of skyroute.classes loads no heavy module",
            "lazy import of skyroute.perception.ood loads no heavy module",
            "uses skyroute.perception.predict._finish, private to perception",
        ],
        "web/viewer.py": [
            "lazy import of skyroute.pipeline loads no heavy module",
            "uses skyroute.pipeline._class_costs, private to pipeline",
        ],
    },
    HOUSE: {
        "cli/plan.py": [
            "lazy import of skyroute.pipeline loads no heavy module",
            "import cycle: skyroute.cli.plan, skyroute.cli.tiled",
            "lazy import of skyroute.cli.tiled loads no heavy module",
            "lazy import of skyroute.io.frames loads no heavy module",
            "lazy import of skyroute.io.outdir loads no heavy module",
            "lazy import of skyroute.io.outputs loads no heavy module",
            "lazy import of skyroute.viz.route loads no heavy module",
        ],
        "experiments/findings.py": [
            "function findings over 100 lines",
        ],
        "io/frames.py": [
            "import cycle: skyroute.io.frames, skyroute.io.geotiff",
            "lazy import of skyroute.io.geotiff loads no heavy module",
        ],
        "io/geotiff.py": [
            "lazy import of importlib loads no heavy module",
            "lazy import of skyroute.io.files loads no heavy module",
        ],
        "perception/predict.py": [
            "over 500 lines",
            "lazy import of skyroute.io.images loads no heavy module",
            "lazy import of skyroute.limits loads no heavy module",
            "lazy import of skyroute.perception.torch_runtime has no `# lazy: torch` comment",
            "lazy import of skyroute.perception._moments has no `# lazy: numba` comment",
            "lazy import of skyroute.perception.onnx_runtime loads no heavy module",
            "lazy import of skyroute.perception.network has no `# lazy: torch` comment",
            "lazy import of skyroute.io.weights loads no heavy module",
            "lazy import of skyroute.perception.ood loads no heavy module",
        ],
        "tiled/source.py": [
            "lazy import of skyroute.io.geotiff loads no heavy module",
            "uses skyroute.io.geotiff._to_uint8_rgb, private to io",
        ],
        "world/layout.py": [
            "over 500 lines",
        ],
    },
    TRAIN: {
        "cli/demo.py": [
            "lazy import of skyroute.world.seeds loads no heavy module",
        ],
        "cli/drive.py": [
            "lazy import of skyroute.world.seeds loads no heavy module",
        ],
        "cli/experiments.py": [
            "lazy import of skyroute.world.seeds loads no heavy module",
        ],
        "cli/occlusion.py": [
            "function register over 100 lines",
            "lazy import of skyroute.datasets loads no heavy module",
            "lazy import of skyroute.io.weights loads no heavy module",
            "lazy import of skyroute.occlusion.train has no `# lazy: cv2, torch` comment",
            "lazy import of skyroute.occlusion.evaluate has no `# lazy: cv2` comment",
            "lazy import of skyroute.occlusion.inpainter has no `# lazy: torch` comment",
            "lazy import of skyroute.occlusion.pconv has no `# lazy: torch` comment",
            "lazy import of skyroute.world.seeds loads no heavy module",
            "lazy import of skyroute.perception.network has no `# lazy: torch` comment",
            "lazy import of skyroute.perception loads no heavy module",
            "lazy import of skyroute.occlusion.api has no `# lazy: cv2` comment",
            "lazy import of skyroute.io.atomic loads no heavy module",
            "lazy import of skyroute.io.routes loads no heavy module",
            "lazy import of skyroute.viz.occlusion has no `# lazy: cv2` comment",
            "lazy import of skyroute.occlusion.masks has no `# lazy: cv2` comment",
        ],
        "cli/ood.py": [
            "lazy import of skyroute.parsing loads no heavy module",
            "lazy import of skyroute.errors loads no heavy module",
            "lazy import of skyroute.io.weights loads no heavy module",
            "lazy import of skyroute.perception.ood loads no heavy module",
            "lazy import of skyroute.perception.ood_train loads no heavy module",
            "lazy import of skyroute.perception.predict loads no heavy module",
            "lazy import of skyroute.perception.colourmasks loads no heavy module",
            "lazy import of skyroute.pipeline loads no heavy module",
            "lazy import of skyroute.io.atomic loads no heavy module",
            "lazy import of skyroute.io.routes loads no heavy module",
            "lazy import of skyroute.perception.ood_evaluate loads no heavy module",
        ],
        "cli/perception.py": [
            "function register over 100 lines",
            "lazy import of skyroute.perception.lite loads no heavy module",
            "lazy import of skyroute.perception.network has no `# lazy: torch` comment",
            "lazy import of skyroute.perception.train has no `# lazy: torch` comment",
            "lazy import of skyroute.io.weights loads no heavy module",
            "lazy import of skyroute.perception.calibrate loads no heavy module",
            "lazy import of skyroute.perception.visible_head loads no heavy module",
            "lazy import of json loads no heavy module",
            "lazy import of skyroute.io.atomic loads no heavy module",
            "lazy import of skyroute.io.routes loads no heavy module",
            "lazy import of skyroute.perception.evaluate loads no heavy module",
            "lazy import of skyroute.perception.predict loads no heavy module",
            "lazy import of skyroute.pipeline loads no heavy module",
            "lazy import of PIL loads no heavy module",
            "lazy import of skyroute.perception.data loads no heavy module",
            "lazy import of skyroute.viz.perception loads no heavy module",
            "lazy import of numpy loads no heavy module",
            "lazy import of skyroute.perception.colourmasks loads no heavy module",
        ],
        "datasets/folder.py": [
            "lazy import of PIL loads no heavy module",
            "lazy import of skyroute.ground loads no heavy module",
        ],
        "experiments/demo.py": [
            "lazy import of skyroute.world.seeds loads no heavy module",
        ],
        "experiments/run.py": [
            "lazy import of skyroute.world.seeds loads no heavy module",
        ],
        "occlusion/evaluate.py": [
            "lazy import of skyroute.ground loads no heavy module",
            "lazy import of time loads no heavy module",
            "lazy import of tqdm loads no heavy module",
            "lazy import of skyroute.occlusion.api has no `# lazy: cv2` comment",
        ],
        "occlusion/train.py": [
            "function train over 100 lines",
            "lazy import of tqdm loads no heavy module",
        ],
        "perception/calibrate.py": [
            "lazy import of tqdm loads no heavy module",
            "lazy import of skyroute.ground loads no heavy module",
            "import cycle: skyroute.perception.calibrate, skyroute.perception.realsets, "
            "skyroute.perception.train",
            "lazy import of skyroute.perception.train has no `# lazy: torch` comment",
            "lazy import of skyroute.io.weights loads no heavy module",
            "lazy import of skyroute.perception.data loads no heavy module",
            "lazy import of skyroute.perception.predict loads no heavy module",
            "imports skyroute.world.seeds: world and perception are one layer",
            "lazy import of skyroute.world.seeds loads no heavy module",
            "lazy import of skyroute.perception.realsets loads no heavy module",
        ],
        "perception/evaluate.py": [
            "lazy import of skyroute.perception.colourmasks loads no heavy module",
        ],
        "perception/ood_evaluate.py": [
            "lazy import of skimage.data loads no heavy module",
            "lazy import of skyroute.io.images loads no heavy module",
            "imports skyroute.viz.canvas: viz and perception are one layer",
            "lazy import of skyroute.viz.canvas loads no heavy module",
            "lazy import of skyroute.classes loads no heavy module",
            "lazy import of skyroute.perception.metrics loads no heavy module",
            "imports skyroute.pipeline: pipeline is above perception",
            "lazy import of skyroute.pipeline loads no heavy module",
            "imports skyroute.world.scene: world and perception are one layer",
            "lazy import of skyroute.world has no `# lazy: cv2, numba` comment",
            "lazy import of skyroute.perception.colourmasks loads no heavy module",
        ],
        "perception/ood_train.py": [
            "imports skyroute.world.scene: world and perception are one layer",
            "lazy import of skyroute.world has no `# lazy: cv2, numba` comment",
            "lazy import of skyroute.io.images loads no heavy module",
            "imports skyroute.world.seeds: world and perception are one layer",
            "lazy import of skyroute.world.seeds loads no heavy module",
        ],
        "perception/realsets.py": [
            "lazy import of skyroute.perception.colourmasks loads no heavy module",
            "lazy import of skyroute.perception.train has no `# lazy: torch` comment",
        ],
        "perception/train.py": [
            "over 500 lines",
            "imports skyroute.world.seeds: world and perception are one layer",
            "lazy import of skyroute.perception.colourmasks loads no heavy module",
            "lazy import of skyroute.perception.calibrate loads no heavy module",
            "lazy import of skyroute.perception.predict loads no heavy module",
            "function train_segmenter over 100 lines",
            "lazy import of skyroute.io.weights loads no heavy module",
        ],
        "perception/visible_head.py": [
            "lazy import of skyroute.perception.network has no `# lazy: torch` comment",
            "lazy import of skyroute.perception.metrics loads no heavy module",
            "function train_visible_head over 100 lines",
            "lazy import of tqdm loads no heavy module",
            "lazy import of skyroute.io.weights loads no heavy module",
            "lazy import of skyroute.limits loads no heavy module",
            "lazy import of skyroute.perception.calibrate loads no heavy module",
            "lazy import of skyroute.perception.data loads no heavy module",
            "lazy import of skyroute.perception.netconfig loads no heavy module",
            "lazy import of skyroute.perception.predict loads no heavy module",
            "imports skyroute.world.seeds: world and perception are one layer",
            "lazy import of skyroute.world.seeds loads no heavy module",
        ],
        "viz/occlusion.py": [
            "imports skyroute.occlusion.api: occlusion and viz are one layer",
            "imports skyroute.occlusion.evaluate: occlusion and viz are one layer",
            "imports skyroute.occlusion.masks: occlusion and viz are one layer",
        ],
        "viz/perception.py": [
            "lazy import of skyroute.classes loads no heavy module",
            "imports skyroute.perception.colourmasks: perception and viz are one layer",
            "lazy import of skyroute.perception.colourmasks loads no heavy module",
        ],
        "world/dataset.py": [
            "lazy import of tqdm loads no heavy module",
            "lazy import of skyroute.io.files loads no heavy module",
            "lazy import of skyroute.world.scene has no `# lazy: cv2, numba` comment",
            "lazy import of skyroute.world.style loads no heavy module",
        ],
    },
    LIGHT: {
        "occlusion/api.py": [
            "lazy import of skyroute.io.images loads no heavy module",
            "import cycle: skyroute.occlusion.api, skyroute.occlusion.inpainter",
            "lazy import of skyroute.occlusion.inpainter has no `# lazy: torch` comment",
        ],
        "occlusion/inpainter.py": [
            "lazy import of skyroute.occlusion.api has no `# lazy: cv2` comment",
            "lazy import of skyroute.limits loads no heavy module",
        ],
    },
    CLI: {
        "cli/__init__.py": [
            "lazy import of signal loads no heavy module",
        ],
        "cli/demo.py": [
            "lazy import of random loads no heavy module",
            "lazy import of skyroute.experiments.demo loads no heavy module",
            "lazy import of skyroute.io.outdir loads no heavy module",
            "lazy import of skyroute.limits loads no heavy module",
            "lazy import of skyroute.pipeline loads no heavy module",
        ],
        "cli/drive.py": [
            "lazy import of skyroute.experiments.drive loads no heavy module",
            "lazy import of skyroute.io.outdir loads no heavy module",
            "lazy import of skyroute.experiments.drive_eval loads no heavy module",
            "lazy import of skyroute.io.images loads no heavy module",
            "lazy import of skyroute.io.routes loads no heavy module",
            "lazy import of skyroute.pipeline loads no heavy module",
        ],
        "cli/experiments.py": [
            "lazy import of skyroute.experiments.perceptions loads no heavy module",
            "lazy import of skyroute.occlusion has no `# lazy: cv2` comment",
            "lazy import of skyroute.perception.predict loads no heavy module",
            "lazy import of skyroute.io.outdir loads no heavy module",
            "lazy import of skyroute.io.images loads no heavy module",
            "lazy import of skyroute.io.routes loads no heavy module",
            "lazy import of skyroute.pipeline loads no heavy module",
            "lazy import of skyroute.experiments.planning loads no heavy module",
            "lazy import of skyroute.experiments.run has no `# lazy: cv2` comment",
            "lazy import of skyroute.experiments.common loads no heavy module",
            "lazy import of skyroute.experiments.report loads no heavy module",
        ],
        "cli/grid.py": [
            "lazy import of skyroute.io.images loads no heavy module",
            "lazy import of skyroute.parsing loads no heavy module",
            "lazy import of skyroute.viz.pictures loads no heavy module",
        ],
        "cli/options.py": [
            "lazy import of skyroute.occlusion has no `# lazy: cv2` comment",
            "lazy import of skyroute.pipeline loads no heavy module",
            "lazy import of skyroute.io.costs loads no heavy module",
            "lazy import of skyroute.io.files loads no heavy module",
            "lazy import of skyroute.classes loads no heavy module",
            "lazy import of skyroute.perception.predict loads no heavy module",
            "lazy import of skyroute.camera loads no heavy module",
            "lazy import of skyroute.io.atomic loads no heavy module",
            "lazy import of threading loads no heavy module",
            "lazy import of skyroute.planning loads no heavy module",
            "lazy import of skyroute.io.geotiff loads no heavy module",
            "lazy import of skyroute.io.images loads no heavy module",
            "lazy import of skyroute.limits loads no heavy module",
        ],
        "cli/view.py": [
            "lazy import of skyroute.web.server loads no heavy module",
            "lazy import of skyroute.cli.plan loads no heavy module",
            "lazy import of skyroute.web.app has no `# lazy: numba, starlette` comment",
            "lazy import of skyroute.io.frames loads no heavy module",
            "lazy import of skyroute.pipeline loads no heavy module",
            "lazy import of skyroute.web.viewer loads no heavy module",
            "lazy import of pathlib loads no heavy module",
            "lazy import of threading loads no heavy module",
            "lazy import of webbrowser loads no heavy module",
        ],
        "cli/world.py": [
            "lazy import of skyroute.world.dataset loads no heavy module",
            "lazy import of skyroute.io.atomic loads no heavy module",
            "lazy import of skyroute.io.files loads no heavy module",
            "lazy import of skyroute.viz.scene loads no heavy module",
            "lazy import of skyroute.world.scene has no `# lazy: cv2, numba` comment",
        ],
    },
    WARM: {
        "cli/options.py": [
            "lazy import of skyroute.perception._moments has no `# lazy: numba` comment",
            "uses skyroute.perception._moments, private to perception",
            "uses skyroute.perception._moments.warmup, private to perception",
        ],
    },
}


def known() -> dict[str, str]:
    """`Violation.key -> reason` of every entry of `KNOWN`."""
    return {f"src/skyroute/{path}: {what}": reason for reason, paths in KNOWN.items()
            for path, whats in paths.items() for what in whats}


@functools.cache
def found() -> tuple[Violation, ...]:
    """Every violation in the tree now."""
    return tuple(check(ROOT / "src", read_layers(ROOT / "tests" / "layers.toml")))


def test_no_new_violation():
    new = [v for v in found() if v.key not in known()]
    assert not new, ("new violations of the house rules (see tests/layering.py):\n"
                     + report(new))


def test_every_known_violation_still_happens():
    seen = {v.key for v in found()}
    gone = sorted(k for k in known() if k not in seen)
    assert not gone, ("fixed: take these entries out of KNOWN in tests/test_layers.py:\n"
                      + "\n".join(gone))


def test_the_command_says_what_it_found(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert f"{len(found())} violations: 0 new" in out and "0 known entries no longer" in out


def main(argv: list[str] | None = None) -> int:
    """Print the violations now; exit 1 on a new one or on a known one that is gone."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--known", action="store_true", help="also list the known ones")
    args = parser.parse_args(argv)
    table, now = known(), found()
    new = [v for v in now if v.key not in table]
    gone = sorted(set(table) - {v.key for v in now})
    print(f"{len(now)} violations: {len(new)} new, {len(now) - len(new)} known; "
          f"{len(gone)} known entries no longer happen")
    if new:
        print("\nnew:\n" + report(new))
    if gone:
        print("\ntake out of KNOWN (fixed):\n" + "\n".join(gone))
    if args.known:
        for reason in dict.fromkeys(table.values()):
            mine = [v for v in now if table.get(v.key) == reason]
            print(f"\nknown, {reason}: {len(mine)}\n" + report(mine))
    return 1 if new or gone else 0


if __name__ == "__main__":
    sys.exit(main())
