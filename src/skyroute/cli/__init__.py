"""The `skyroute` command: every argument parser and handler lives in this package.

Each module here (`skyroute.cli.<area>`) exposes `register(cli: Subcommands)`: add
top-level commands to `cli.sub`, `skyroute train MODEL` to `cli.train`, `skyroute evaluate
PART` to `cli.evaluate`, and options of plain `skyroute evaluate` to `cli.evaluate_parser`.
Handlers are set with
`parser.set_defaults(handler=fn)`; `fn(args) -> int | None`. Heavy imports (torch) belong
inside handlers so that `skyroute --help` stays fast.

The one error policy, for every command: a user's mistake (a `SkyrouteError`, a usage
error, a file the system refuses, a job too large for the memory) is one line
`skyroute: error: …` on stderr and exit 2, with no traceback (so is a command that needs
torch where only `pip install skyroute` is installed: torch is the `train` extra); SIGTERM
and Ctrl-C end the command cleanly (exit 143 and 130), and output written through
`skyroute.io.outdir` or `skyroute.io.atomic` is then removed, never left half-written.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys
from dataclasses import dataclass

from skyroute import __version__
from skyroute.errors import SkyrouteError
from skyroute.io.interrupts import Interrupts, Terminated

__all__ = ["AREAS", "OneLineParser", "Subcommands", "Terminated", "UsageError", "build_parser",
           "main", "run"]

AREAS = (
    "skyroute.cli.world",
    "skyroute.cli.movingai",
    "skyroute.cli.perception",
    "skyroute.cli.ood",
    "skyroute.cli.occlusion",
    "skyroute.cli.plan",
    "skyroute.cli.demo",
    "skyroute.cli.grid",
    "skyroute.cli.experiments",
    "skyroute.cli.drive",
    "skyroute.cli.view",
)


class UsageError(Exception):
    """A command line argparse cannot parse (printed as one line by `main`)."""


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line (`main` prints it), not the whole usage."""

    def error(self, message: str):
        hint = ""
        if "expected one argument" in message:
            hint = " (a value that starts with '-' is written --option=VALUE)"
        raise UsageError(f"{message}{hint}; see '{self.prog} --help'")


@dataclass
class Subcommands:
    sub: argparse._SubParsersAction
    train: argparse._SubParsersAction
    evaluate: argparse._SubParsersAction
    evaluate_parser: argparse.ArgumentParser


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="skyroute", description="Risk-aware UGV routes from one occluded drone photo."
    )
    parser.add_argument("--version", action="version", version=f"skyroute {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    train = sub.add_parser("train", help="train a model (reproduces the shipped weights)")
    train_sub = train.add_subparsers(dest="train_command", metavar="MODEL")
    train.set_defaults(handler=lambda args: _missing(train, train_sub))
    evaluate = sub.add_parser("evaluate", help="measure quality on held-out scenes")
    evaluate_sub = evaluate.add_subparsers(dest="evaluate_command", metavar="PART")
    evaluate.set_defaults(handler=lambda args: _missing(evaluate, evaluate_sub))
    cli = Subcommands(sub, train_sub, evaluate_sub, evaluate)
    for area in AREAS:
        importlib.import_module(area).register(cli)
    return parser


def _missing(parser: argparse.ArgumentParser, sub: argparse._SubParsersAction) -> int:
    raise SkyrouteError(f"{parser.prog} needs one of: {', '.join(sub.choices)}; "
                        f"see '{parser.prog} --help'")


#: A value that looks like a negative number (or pair of them, "-5,-5"), which argparse
#: would otherwise take for an option.
_NEGATIVE = re.compile(r"^-\.?\d[\d.,;eE+-]*$")


def _join_negative_values(argv: list[str]) -> list[str]:
    """`--start -5,-5` → `--start=-5,-5`, so that the value reaches its option and the
    handler can say what is wrong with it."""
    out: list[str] = []
    for arg in argv:
        prev = out[-1] if out else ""
        if _NEGATIVE.match(arg) and prev.startswith("--") and "=" not in prev and prev != "--":
            out[-1] = f"{prev}={arg}"
        else:
            out.append(arg)
    return out


def _out_of_memory(e: BaseException) -> bool:
    return isinstance(e, MemoryError) or (
        isinstance(e, RuntimeError) and "alloc" in str(e) and "memory" in str(e))


def main(argv: list[str] | None = None) -> int:
    # Idle OpenMP threads that spin steal the cores a busy machine has left: torch ran 2-9x
    # faster on shared cores with passive waiting (measured: the pconv inpainter on 512²
    # 2.2-2.7 s spinning, 0.3 s passive; the 20-sample segmentation 3.5 s and 1.6 s). Must
    # be set before torch is imported; every command goes through here, so once is enough.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    interrupts = Interrupts()
    try:
        with interrupts.installed():
            return _main(argv, interrupts)
    except BaseException as e:  # noqa: BLE001 - a signal may surface as any error
        code = interrupts.exit_code(e)
        if code is None:
            raise
        print(f"skyroute: {interrupts.message(code)}", file=sys.stderr)
        return code


def _main(argv: list[str] | None, interrupts: Interrupts) -> int:
    """Parse and run one command; a user's mistake is one line and exit 2 (unless a signal
    came first: whatever failed after it failed because of it)."""
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parser.parse_args(_join_negative_values(argv))
        handler = getattr(args, "handler", None)
        if handler is None:
            parser.print_help(sys.stderr)
            return 2
        code = handler(args)
    except (SkyrouteError, UsageError) as e:
        _raise_if_signalled(interrupts)
        return _error(str(e))
    except ImportError as e:  # torch is the train extra: `pip install skyroute` lacks it
        if not _is_torch(e.name):
            raise
        _raise_if_signalled(interrupts)
        words = " ".join(w for w in argv[:2] if not w.startswith("-"))
        return _error(f"'skyroute {words}' needs torch, the training extra: "
                      "pip install 'skyroute[train]'")
    except OSError as e:  # a file or folder the system refused: the user's to fix
        _raise_if_signalled(interrupts)
        where = f": {e.filename}" if e.filename else ""
        return _error(f"{e.strerror or e}{where}")
    except RecursionError:  # a reader without its own guard met a deeply nested file
        _raise_if_signalled(interrupts)
        return _error("an input file is nested too deeply to read")
    except (MemoryError, RuntimeError) as e:
        if not _out_of_memory(e) or interrupts.received is not None:
            raise
        return _error("out of memory; use a smaller image or fewer --samples")
    return int(code or 0)


def _is_torch(module: str | None) -> bool:
    """Whether a module that failed to import is torch (or a part of it).

    Examples
    --------
    >>> _is_torch("torch.nn"), _is_torch("torchvision"), _is_torch(None)
    (True, False, False)
    """
    return module is not None and (module == "torch" or module.startswith("torch."))


def _raise_if_signalled(interrupts: Interrupts) -> None:
    """Inside an `except`: re-raise (for `main` to report the signal) once one came."""
    if interrupts.received is not None:
        raise


def _error(message: str) -> int:
    """Print the one line of a user error; the exit code is 2."""
    line = " ".join(message.split())  # one line, whatever the message held
    print(f"skyroute: error: {line}", file=sys.stderr)
    return 2


def run() -> None:
    """The console entry point: `main`, then exit without torch's slow interpreter teardown.

    Every output is written and closed (atomically) before `main` returns, so skipping the
    teardown loses nothing; it saves 0.5-1.5 s per command.
    """
    code = main()

    for s in (signal.SIGTERM, signal.SIGINT):  # everything is written: a late signal
        signal.signal(s, signal.SIG_IGN)       # must not turn into a traceback here
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    run()
