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


def test_an_empty_path_is_a_usage_error(capsys):
    """``-o ""`` is ``Path(".")``: `train` failed with a traceback, `extract` wrote into ``.``."""
    train = ["train", "--positive", "p.mp4", "--negative", "n.mp4"]
    for args in (
        [*train, "-o", ""],
        ["train", "--positive", "", "--negative", "n.mp4", "-o", "d.pt"],
        ["extract", "task.yaml", "--out", ""],
    ):
        assert "an empty path" in _usage_error(args, capsys)


def _usage_error(args: list[str], capsys) -> str:
    """The one line of stderr of `args`, a usage error (argparse: exit 2)."""
    try:
        main(["-q", *args])
    except SystemExit as exc:
        assert exc.code == 2
    else:
        raise AssertionError(f"{args} was accepted")
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_dash_is_no_path_where_a_file_or_folder_is_written(capsys):
    """``-`` is standard output for detect and reward; elsewhere it made a file (label's
    parquet) or a folder (extract's --out) named '-'."""
    train = ["train", "--positive", "p.mp4", "--negative", "n.mp4"]
    for args in (
        [*train, "-o", "-"],
        ["label", "reward.json", "data", "--camera", "c", "-o", "-"],
        ["export", "d.pt", "-o", "-"],
        ["extract", "task.yaml", "--out", "-"],
    ):
        assert "'-' (standard output) is not possible" in _usage_error(args, capsys)


def test_a_detector_name_is_checked_before_training(capsys):
    args = ["train", "--positive", "p.mp4", "--negative", "n.mp4", "-o", "d.pt"]
    assert main(["-q", *args, "--name", "Big Cow"]) == 2  # before the missing videos
    assert "--name 'Big Cow' is not a valid object name" in capsys.readouterr().err


def test_quiet_and_verbose_after_the_command_too():
    from lfd_nemo.cli import build_parser

    parse = build_parser().parse_args
    assert parse(["extract", "t.yaml", "-q"]).quiet and parse(["-q", "extract", "t.yaml"]).quiet
    assert not parse(["extract", "t.yaml"]).quiet  # not given after it: the default stands
    args = parse(["-v", "detect", "d.pt", "v.mp4"])
    assert args.verbose and not args.quiet
