from __future__ import annotations

import subprocess
import sys

from lfd_nemo import __version__
from lfd_nemo.cli import main


def test_version(capsys):
    try:
        main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    assert __version__ in capsys.readouterr().out


def test_usage_error_is_one_line_exit_2():
    proc = subprocess.run(
        [sys.executable, "-m", "lfd_nemo.cli", "no-such-command"], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) <= 2  # argparse usage line + one error line
    assert "Traceback" not in proc.stderr
