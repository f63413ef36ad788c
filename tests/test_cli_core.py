import subprocess
import sys

from skyroute.cli import main


def test_no_command_prints_help_and_exits_2(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: skyroute") and "plan" in err and "evaluate" in err


def test_version_runs_as_a_program():
    out = subprocess.run([sys.executable, "-m", "skyroute.cli", "--version"],
                         capture_output=True, text=True, check=True)
    assert out.stdout.startswith("skyroute ")
