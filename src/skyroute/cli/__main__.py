"""`python -m skyroute.cli`: the same as the `skyroute` command."""

from skyroute.cli import run

if __name__ == "__main__":
    run()
