"""The house rules of tests/layering.py on skyroute's own tree.

`KNOWN` lists the violations accepted for now, each under the work that removes it; it is
empty. The test fails on any violation that is not in it, and on an entry that no longer
happens (take it out: the list only shrinks). `python tests/test_layers.py`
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
#: reason -> path under src/skyroute -> what is wrong there (`Violation.what`): a violation
#: accepted for now, under the work that removes it. Empty, and it should stay so.
KNOWN: dict[str, dict[str, list[str]]] = {}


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
