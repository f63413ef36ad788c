"""The `skyroute` command. Each area registers its own subcommands; this file only routes.

Area modules (`skyroute.<area>.commands`) expose `register(cli: Subcommands)`: add
top-level commands to `cli.sub`, `skyroute train MODEL` to `cli.train`, `skyroute evaluate
PART` to `cli.evaluate`, and options of plain `skyroute evaluate` to `cli.evaluate_parser`.
Handlers are set with
`parser.set_defaults(handler=fn)`; `fn(args) -> int | None`. Heavy imports (torch) belong
inside handlers so that `skyroute --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from dataclasses import dataclass

from skyroute import __version__
from skyroute.errors import SkyrouteError

AREAS = (
    "skyroute.world.commands",
    "skyroute.planning.commands",
    "skyroute.perception.commands",
    "skyroute.perception.ood_commands",
    "skyroute.occlusion.commands",
    "skyroute.pipeline_commands",
    "skyroute.grid_command",
    "skyroute.experiments.commands",
)


@dataclass
class Subcommands:
    sub: argparse._SubParsersAction
    train: argparse._SubParsersAction
    evaluate: argparse._SubParsersAction
    evaluate_parser: argparse.ArgumentParser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="skyroute", description="Risk-aware UGV routes from one occluded drone photo."
    )
    parser.add_argument("--version", action="version", version=f"skyroute {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    train = sub.add_parser("train", help="train a model (reproduces the shipped weights)")
    train_sub = train.add_subparsers(dest="train_command", metavar="MODEL")
    train.set_defaults(handler=lambda args: _missing(train))
    evaluate = sub.add_parser("evaluate", help="measure quality on held-out scenes")
    evaluate_sub = evaluate.add_subparsers(dest="evaluate_command", metavar="PART")
    evaluate.set_defaults(handler=lambda args: _missing(evaluate))
    cli = Subcommands(sub, train_sub, evaluate_sub, evaluate)
    for area in AREAS:
        importlib.import_module(area).register(cli)
    return parser


def _missing(parser: argparse.ArgumentParser) -> int:
    parser.print_help(sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    # Idle OpenMP threads that spin steal the cores a busy machine has left: torch ran 2-9x
    # faster on shared cores with passive waiting. Must be set before torch is imported.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        code = handler(args)
    except SkyrouteError as e:
        print(f"skyroute: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("skyroute: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


def run() -> None:
    """The console entry point: `main`, then exit without torch's slow interpreter teardown.

    Every output is written and closed (atomically) before `main` returns, so skipping the
    teardown loses nothing; it saves 0.5-1.5 s per command.
    """
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    run()
