"""End-to-end runs of `lfd-nemo train` and `lfd-nemo detect`, and their one-line errors."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import write_video

from lfd_nemo.cli import main

TINY = [
    "--steps",
    "4",
    "--restarts",
    "1",
    "--height",
    "24",
    "--set",
    "depth=1",
    "--set",
    "channels=4",
    "--set",
    "val_every=2",
]


@pytest.fixture(scope="module")
def trained(synthetic_clip, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "det" / "square.pt"
    rc = main(
        [
            "-q",
            "train",
            "--positive",
            str(synthetic_clip.positive),
            "--negative",
            str(synthetic_clip.negative_dir),
            "-o",
            str(out),
            "--name",
            "square",
            *TINY,
        ]
    )
    assert rc == 0
    return out


def test_train_writes_detector(trained, synthetic_clip):
    import json

    from lfd_nemo.pipeline import fingerprint
    from lfd_nemo.video import file_digest

    assert trained.is_file()
    meta = json.loads(trained.with_suffix(".json").read_text())
    assert meta["name"] == "square" and meta["config"]["steps"] == 4
    assert meta["config"]["depth"] == 1 and len(meta["losses"]["total"]) == 4
    # what it was trained from, as extract records it: the videos and the cache key
    pos, neg = synthetic_clip.positive, synthetic_clip.negative_dir
    assert meta["positive"] == str(pos) and meta["negatives"] == [str(neg)]
    assert meta["fingerprint"] == fingerprint(file_digest(pos), [file_digest(neg)], meta["config"])


def test_detect_csv(trained, synthetic_clip, tmp_path):
    out = tmp_path / "det.csv"
    assert main(["-q", "detect", str(trained), str(synthetic_clip.positive), "-o", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0]) == ["frame", "x", "y", "confidence", "present", "x0", "y0", "x1", "y1"]
    assert [int(r["frame"]) for r in rows] == list(range(240))
    xy = np.array([[float(r["x"]), float(r["y"])] for r in rows])
    w, h = synthetic_clip.size
    assert (xy >= -0.5).all() and (xy[:, 0] <= w - 0.5).all() and (xy[:, 1] <= h - 0.5).all()
    assert {r["present"] for r in rows} <= {"0", "1"}
    box = np.array([[float(r[k]) for k in ("x0", "y0", "x1", "y1")] for r in rows])
    assert (box[:, :2] <= box[:, 2:]).all()  # the trained detector has an extent head


def test_detect_removes_a_killed_runs_temporary_file(trained, synthetic_clip, tmp_path):
    """`kill -9` during a write leaves ``.det.csv.<pid>-xyz.tmp``; the next `detect` there
    removes it (a live process's file is kept)."""
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], text=True, capture_output=True
    ).stdout.strip()  # a process that has ended
    stale = tmp_path / f".det.csv.{gone}-abc123.tmp"
    live = tmp_path / f".det.csv.{os.getpid()}-def456.tmp"
    stale.write_text("half a csv")
    live.write_text("being written")
    out = tmp_path / "det.csv"
    assert main(["-q", "detect", str(trained), str(synthetic_clip.positive), "-o", str(out)]) == 0
    assert out.exists() and not stale.exists() and live.exists()


def test_detect_stdout(trained, synthetic_clip, capsys):
    assert main(["-q", "detect", str(trained), str(synthetic_clip.negative_dir)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == "frame,x,y,confidence,present,x0,y0,x1,y1" and len(lines) == 241


def _with_agreement(trained: Path, det: Path, agreement: float) -> Path:
    """A copy of the ``trained`` detector at ``det`` whose self-check gave ``agreement``."""
    import json
    import shutil

    shutil.copyfile(trained, det)
    meta = json.loads(trained.with_suffix(".json").read_text())
    meta["agreement"], meta["draws"] = agreement, [{"seed": 0, "agreement": agreement}]
    det.with_suffix(".json").write_text(json.dumps(meta))
    return det


def test_detect_warns_of_a_detector_that_failed_its_self_check(
    trained, synthetic_clip, tmp_path, capsys, caplog
):
    bad = _with_agreement(trained, tmp_path / "bad.pt", 0.5)
    good = _with_agreement(trained, tmp_path / "good.pt", 0.95)
    assert main(["-q", "detect", str(bad), str(synthetic_clip.negative_dir)]) == 0
    warned = [r.getMessage() for r in caplog.records if "self-check failed" in r.getMessage()]
    assert len(warned) == 1 and warned[0].startswith(f"{bad}: ") and "50 %" in warned[0]
    assert len(capsys.readouterr().out.splitlines()) == 241  # the detections all the same
    caplog.clear()
    assert main(["-q", "detect", str(good), str(synthetic_clip.negative_dir)]) == 0
    assert not any("self-check" in r.getMessage() for r in caplog.records)


def test_detect_warns_of_a_video_of_another_camera(trained, synthetic_clip, tmp_path, caplog):
    """Frames of another aspect ratio than the training video's are detected, with one
    warning; other sizes of the same aspect ratio, and old detectors without the size, none."""
    import json

    from lfd_nemo.video import read_video, resize_frames

    frames = read_video(synthetic_clip.negative).frames[:5]
    h, w = frames.shape[1:3]
    write_video(tmp_path / "turned.mp4", resize_frames(frames, (w, h)))
    write_video(tmp_path / "larger.mp4", resize_frames(frames, (2 * h, 2 * w)))
    assert main(["-q", "detect", str(trained), str(tmp_path / "turned.mp4")]) == 0
    (said,) = [r.getMessage() for r in caplog.records if "aspect ratio" in r.getMessage()]
    assert said.startswith(f"{trained}: ") and f"turned.mp4 is {h}x{w} but the detector" in said
    assert f"trained on {w}x{h} frames" in said, said
    caplog.clear()
    assert main(["-q", "detect", str(trained), str(tmp_path / "larger.mp4")]) == 0
    old = tmp_path / "old.pt"
    old.write_bytes(trained.read_bytes())
    meta = json.loads(trained.with_suffix(".json").read_text())
    del meta["original_size"]
    old.with_suffix(".json").write_text(json.dumps(meta))
    assert main(["-q", "detect", str(old), str(tmp_path / "turned.mp4")]) == 0
    assert not any("aspect ratio" in r.getMessage() for r in caplog.records)


def test_train_says_how_its_detector_did_on_the_self_check(
    synthetic_clip, tmp_path, monkeypatch, caplog
):
    import logging

    import lfd_nemo.train as tr

    caplog.set_level(logging.INFO)
    monkeypatch.setattr(tr, "motion_agreement", lambda *a: 0.934)
    out = tmp_path / "d.pt"
    args = _train_args(synthetic_clip.positive, synthetic_clip.negative, out, *TINY)
    assert main(args[1:]) == 0  # without -q: the closing info line
    (line,) = [r.getMessage() for r in caplog.records if r.getMessage().startswith("wrote ")]
    assert "centre on what moves in 93 % of held-out frames" in line, line


@pytest.mark.parametrize("agreement", [0.95, 0.5])
def test_detect_on_a_bad_video_writes_one_line_and_no_csv(trained, tmp_path, agreement):
    """An .mp4 that is not one: stdout stays empty (not a lone header), and stderr has our
    line only (FFmpeg's own "moov atom not found" came first; it is written by C code, so
    the test runs the command in a child process), a failed self-check's warning included."""
    det = _with_agreement(trained, tmp_path / "d.pt", agreement)
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00garbage" * 500)
    run = subprocess.run(
        [sys.executable, "-m", "lfd_nemo.cli", "detect", str(det), str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
        env={k: v for k, v in os.environ.items() if k != "OPENCV_FFMPEG_LOGLEVEL"},
    )
    assert run.returncode == 2 and run.stdout == "", run.stdout
    err = run.stderr.strip().splitlines()
    assert len(err) == 1 and "bad.mp4' cannot be decoded" in err[0], err


def _train_args(positive, negative, output, *extra: str) -> list[str]:
    """`lfd-nemo -q train` arguments for one positive and one negative video."""
    return [
        "-q",
        "train",
        "--positive",
        str(positive),
        "--negative",
        str(negative),
        "-o",
        str(output),
        *extra,
    ]


def _error(args, capsys) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    return err


def test_missing_positive(tmp_path, synthetic_clip, capsys):
    err = _error(
        _train_args(tmp_path / "none.mp4", synthetic_clip.negative, tmp_path / "d.pt", *TINY),
        capsys,
    )
    assert "none.mp4" in err and "not found" in err


def test_unreadable_video(tmp_path, synthetic_clip, capsys):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00garbage" * 500)
    err = _error(_train_args(synthetic_clip.positive, bad, tmp_path / "d.pt", *TINY), capsys)
    assert "bad.mp4" in err and "decoded" in err


def test_a_bad_input_comes_without_a_progress_bar(tmp_path, synthetic_clip, capsys):
    """Without -q, the bar starts with the first step: an input refused before it leaves
    only the error line (the bar used to be drawn first)."""
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00garbage" * 500)
    args = _train_args(synthetic_clip.positive, bad, tmp_path / "d.pt", *TINY)
    assert args[0] == "-q"
    err = _error(args[1:], capsys)
    assert err.startswith("lfd-nemo: error:") and "bad.mp4" in err


def test_too_short_video(tmp_path, synthetic_clip, capsys):
    short = write_video(tmp_path / "short.mp4", np.zeros((30, 24, 32, 3), np.uint8))
    err = _error(_train_args(short, synthetic_clip.negative, tmp_path / "d.pt", *TINY), capsys)
    assert "30 frames" in err and "at least 101" in err


def test_negative_identical_to_positive(tmp_path, synthetic_clip, capsys):
    same = tmp_path / "copy.mp4"
    same.write_bytes(synthetic_clip.positive.read_bytes())
    err = _error(_train_args(synthetic_clip.positive, same, tmp_path / "d.pt", *TINY), capsys)
    assert "same content" in err


def test_unwritable_output(tmp_path, synthetic_clip, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    err = _error(
        _train_args(synthetic_clip.positive, synthetic_clip.negative, blocker / "d.pt", *TINY),
        capsys,
    )
    assert "cannot write" in err


def test_unknown_config_key(tmp_path, synthetic_clip, capsys):
    err = _error(
        _train_args(
            synthetic_clip.positive,
            synthetic_clip.negative,
            tmp_path / "d.pt",
            "--set",
            "stepz=3",
        ),
        capsys,
    )
    assert "'stepz'" in err


def test_a_key_given_by_its_flag_and_by_set_is_refused(tmp_path, synthetic_clip, capsys):
    """`--steps 4 --set steps=5` used to train 4 steps without a word."""
    args = _train_args(synthetic_clip.positive, synthetic_clip.negative, tmp_path / "d.pt", *TINY)
    err = _error([*args, "--set", "steps=5"], capsys)
    assert "'steps' is given twice, by --steps and by --set: give one" in err, err
    assert not (tmp_path / "d.pt").exists()


def test_detect_missing_detector(tmp_path, synthetic_clip, capsys):
    err = _error(["detect", str(tmp_path / "no.pt"), str(synthetic_clip.positive)], capsys)
    assert "no.pt" in err


def test_exit_code_2_in_a_subprocess(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "lfd_nemo.cli",
            "detect",
            str(tmp_path / "no.pt"),
            str(tmp_path / "v.mp4"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_training_that_diverges_is_one_line_naming_the_config_to_lower(
    synthetic_clip, tmp_path, capsys
):
    out = tmp_path / "d.pt"
    args = ["-q", "train", "--positive", str(synthetic_clip.positive)]
    args += ["--negative", str(synthetic_clip.negative_dir), "-o", str(out), *TINY]
    assert main([*args, "--set", "lr=1e30"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "diverged in every restart" in err[0] and "'lr'" in err[0], err
    assert not out.exists()


@pytest.mark.parametrize(
    "error",
    [MemoryError(), RuntimeError("DefaultCPUAllocator: can't allocate memory: you tried to alloc")],
)
def test_out_of_memory_is_one_line_not_a_traceback(error, monkeypatch, capsys):
    import lfd_nemo.cli as cli

    def detect(args):
        raise error

    monkeypatch.setattr(cli, "_cmd_detect", detect)
    assert main(["detect", "d.pt", "v.mp4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("lfd-nemo: error: out of memory"), err


def test_other_runtime_errors_keep_their_traceback(monkeypatch):
    import lfd_nemo.cli as cli

    def detect(args):
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli, "_cmd_detect", detect)
    with pytest.raises(RuntimeError, match="a bug"):
        main(["detect", "d.pt", "v.mp4"])


def test_ctrl_c_says_what_was_written_to_a_file_or_to_stdout(monkeypatch, capsys):
    import lfd_nemo.cli as cli

    def detect(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_cmd_detect", detect)
    assert main(["detect", "d.pt", "v.mp4", "-o", "d.csv"]) == 130
    assert "interrupted; no output was written" in capsys.readouterr().err
    assert main(["detect", "d.pt", "v.mp4"]) == 130  # rows went out as they came
    assert "interrupted; the rows so far went to standard output" in capsys.readouterr().err
