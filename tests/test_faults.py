"""Fault injection (issue 18): interrupts, kills, full disks and read-only folders.

`extract` and `train` run on a tiny budget in subprocesses and are interrupted (SIGINT) or
killed (SIGKILL) while training and while writing; ENOSPC and Ctrl-C are injected at every
write and rename of an in-process `extract`; a folder is made read-only under a running
`extract`. Every run must end within a timeout (no hang), print no traceback, and leave the
output folder holding the previous consistent result or the new one. A SIGKILL that lands in
the final renames (they take about a millisecond) may leave a mix, which the fingerprints in
the specs flag; the test accepts that state only there and says so.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import unlearned
from test_hostile import (
    TINY,
    TRAIN_FLAGS,
    Base,
    make_readonly,
    one_thread,
    temp_files,
    tmpfs,
    tree_hashes,
)

from lfd_nemo.cli import main
from lfd_nemo.detector import Detector
from lfd_nemo.spec import GoalSpec, RewardSpec

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
HANG = 120  # s: a run that takes longer than this has hung


class Run:
    """`lfd-nemo ARGS` in a subprocess whose stderr is collected as it comes."""

    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "lfd_nemo.cli", *args],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env=ENV,
            # a shell starts background jobs with SIGINT ignored, and Python then never raises
            # KeyboardInterrupt: the Ctrl-C below would be lost (as in tests/test_label.py)
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        self.buf = bytearray()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        while chunk := self.proc.stderr.read1(4096):
            self.buf += chunk

    @property
    def err(self) -> str:
        return self.buf.decode(errors="replace")

    def wait_for(self, marker: str, timeout: float = HANG) -> bool:
        """True once `marker` is on stderr; False if the process ended first."""
        deadline = time.monotonic() + timeout
        while marker not in self.err:
            if self.proc.poll() is not None:
                self.reader.join(5)
                return marker in self.err
            if time.monotonic() > deadline:
                self.proc.kill()
                pytest.fail(f"no {marker!r} within {timeout} s: {self.err[-2000:]}")
            time.sleep(0.01)
        return True

    def send(self, sig: int) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)

    def finish(self) -> tuple[int, str]:
        try:
            rc = self.proc.wait(HANG)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            pytest.fail(f"hung: no exit within {HANG} s after the fault: {self.err[-2000:]}")
        self.reader.join(10)
        assert "Traceback" not in self.err, self.err
        return rc, self.err


@pytest.fixture(scope="module")
def base(hostile_base: Base):
    with one_thread():
        yield hostile_base


def write_task(base: Base, **detector) -> Path:
    """The base world's task with other training settings (so other fingerprints)."""
    data = json.loads(base.task.read_text())
    data["detector"] = {**TINY, **detector}
    key = hashlib.sha256(json.dumps(detector, sort_keys=True).encode()).hexdigest()[:10]
    p = base.task.parent / f"task_{key}.yaml"  # beside the task: its paths are relative
    p.write_text(json.dumps(data))
    return p


def extract_args(task: Path, out: Path, cache: Path) -> list[str]:
    return ["extract", str(task), "--out", str(out), "--cache-dir", str(cache)]


def folder_state(out: Path, previous: dict[str, str]) -> str:
    """``"previous"``, ``"new"`` (a whole consistent result) or ``"flagged"`` (a mix that the
    specs' detector fingerprints give away)."""
    now = {p: h for p, h in tree_hashes(out).items() if not p.endswith(".tmp")}
    if now == previous:
        return "previous"
    goal = GoalSpec.load(out / "goal.json")
    reward = RewardSpec.load(out / "reward.json")
    have = {
        n: Detector.load(out / "detectors" / f"{n}.pt").metadata["fingerprint"]
        for n in goal.objects
    }
    if goal.detector_fingerprints != have or any(
        have[n] != fp for n, fp in reward.detector_fingerprints.items()
    ):
        return "flagged"
    summary = (out / "summary.md").read_text()
    assert f"relevance threshold {goal.relevance_px:g} px" in summary
    assert (out / "recording.rrd").stat().st_size > 0
    return "new"


@pytest.fixture
def world(base, tmp_path):
    """A copy of the base output folder (the previous result) and cache, per test."""
    out = shutil.copytree(base.out, tmp_path / "out")
    cache = shutil.copytree(base.cache, tmp_path / "cache")
    return out, cache, tree_hashes(out)


def test_extract_interrupted_and_killed(base, world, tmp_path):
    """SIGINT and SIGKILL while training and while writing, then a clean run."""
    out, cache, previous = world
    long = write_task(base, steps=100000, time_budget=4.0, seed=7)

    # Ctrl-C while the second detector trains: exit 130, the first one kept in the cache.
    run = Run(extract_args(long, out, cache))
    assert run.wait_for("[2/2] blue")
    time.sleep(0.5)
    run.send(signal.SIGINT)
    rc, err = run.finish()
    assert rc == 130 and "finished detectors are kept" in err, err
    assert folder_state(out, previous) == "previous"
    assert len(list((cache / "detectors").glob("*.pt"))) == 3  # red of `long` is kept

    # Run again and kill it while it trains: still the previous result; red reused.
    run = Run(extract_args(long, out, cache))
    assert run.wait_for("[2/2] blue")
    assert "[1/2] red" in run.err
    time.sleep(0.3)
    run.send(signal.SIGKILL)
    rc, _ = run.finish()
    assert rc == -signal.SIGKILL
    assert folder_state(out, previous) == "previous"

    # New short detectors; kill (or Ctrl-C) at several points of the writing stage.
    short = write_task(base, seed=3)
    states = []
    for sig, delay in [
        (signal.SIGKILL, 0.0),
        (signal.SIGINT, 0.0),
        (signal.SIGKILL, 0.05),
        (signal.SIGKILL, 0.2),
    ]:
        run = Run(extract_args(short, out, cache))
        if run.wait_for("writing outputs"):
            time.sleep(delay)
            run.send(sig)
        rc, err = run.finish()
        assert rc in (0, 2, 130, -signal.SIGKILL), err
        if rc == 2:
            assert unlearned(err), err
        state = folder_state(out, previous)
        assert state == "previous" or state == "new" or (state == "flagged" and rc < 0)
        states.append(state)
        if state != "previous":
            previous = {p: h for p, h in tree_hashes(out).items() if not p.endswith(".tmp")}

    # A clean run: the new result, and no temporary file of the killed runs is left.
    run = Run(["-q", *extract_args(short, out, cache)])
    rc, err = run.finish()
    assert rc == 0 or (rc == 2 and unlearned(err)), err
    assert folder_state(out, {}) == "new", states
    assert not temp_files(out, cache)


def test_train_interrupted_and_killed(base, tmp_path):
    """Ctrl-C never overwrites a detector unless asked; SIGKILL never leaves half of one."""
    objects = base.root / "w" / "objects"
    old = shutil.copytree(base.out / "detectors", tmp_path / "old") / "red.pt"
    before = tree_hashes(old.parent)
    args = ["train", "--positive", str(objects / "red"), "--negative", str(objects / "blue")]
    long = [*TRAIN_FLAGS, "--steps", "100000", "--time-budget", "60"]

    for sig, keep in [(signal.SIGINT, False), (signal.SIGKILL, False), (signal.SIGINT, True)]:
        extra = ["--keep-interrupted"] if keep else []
        run = Run([*args, "-o", str(old), *long, *extra])
        assert run.wait_for("/100000 [")  # the progress bar counts steps: training runs
        time.sleep(0.3)
        run.send(sig)
        rc, err = run.finish()
        if sig == signal.SIGKILL:
            assert rc == -signal.SIGKILL
        else:
            assert rc == 130, err
            assert "interrupted" in err
        if keep:
            det = Detector.load(old)  # a whole pair from this run
            assert det.metadata["interrupted"] is True
            assert det.metadata["config"]["steps"] == 100000
        else:
            assert tree_hashes(old.parent) == before, err
    assert not temp_files(old.parent)


def _count(monkeypatch, target: str, fail_at: int, exc) -> dict:
    """Patch `target` (e.g. ``os.fsync``) to raise `exc` at its `fail_at`-th call (0: never)."""
    import importlib

    mod_name, attr = target.rsplit(".", 1)
    mod = importlib.import_module(mod_name)
    real = getattr(mod, attr)
    calls = {"n": 0}

    def wrapper(*a, **kw):
        calls["n"] += 1
        if calls["n"] == fail_at:
            raise exc
        return real(*a, **kw)

    monkeypatch.setattr(mod, attr, wrapper)
    return calls


@pytest.mark.parametrize(
    ("target", "exc", "rc", "says"),
    [
        ("os.fsync", OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)), 2, "ENOSPC"),
        ("os.fsync", OSError(errno.EIO, os.strerror(errno.EIO)), 2, "EIO"),
        ("os.replace", KeyboardInterrupt(), 130, "interrupted"),
        ("os.replace", OSError(errno.EACCES, os.strerror(errno.EACCES)), 2, "EACCES"),
        ("tempfile.mkstemp", OSError(errno.EROFS, os.strerror(errno.EROFS)), 2, "EROFS"),
    ],
)
def test_every_write_of_extract_can_fail(
    base, world, tmp_path, capsys, monkeypatch, target, exc, rc, says
):
    """A fault at each write, sync or rename of extract: one line, the previous result."""
    out, cache, previous = world
    task = write_task(base)  # the base task: everything is cached
    with monkeypatch.context() as m:
        calls = _count(m, target, 0, exc)
        assert main(["-q", *extract_args(task, tmp_path / "dry", cache)]) == 0
        total = calls["n"]
    assert total >= 5
    for k in sorted({round(x) for x in np.linspace(1, total, 6)}):  # first, last, between
        with monkeypatch.context() as m:
            calls = _count(m, target, k, exc)
            capsys.readouterr()
            got = main(["-q", *extract_args(task, out, cache)])
        err = capsys.readouterr().err.strip()
        if got == 0 and calls["n"] < k:  # this run made fewer such calls than the dry run
            continue
        if got == 0:  # the fault hit after the commit (a folder's fsync): the new result
            assert folder_state(out, previous) == "new", k
            previous = tree_hashes(out)
            continue
        assert got == rc, (k, err)
        assert len(err.splitlines()) == 1 and says in err, (k, err)
        assert folder_state(out, previous) == "previous", k
        assert not temp_files(out, cache), k


def test_full_disk_under_train(base, tmp_path):
    """`train -o` onto a full disk: refused before training (one line naming the room it
    needs), the existing detector as it was, no temp file. (A disk that fills during
    training: tests/test_hostile.py's ``train-disk-fills``.)"""
    with tmpfs(tmp_path / "disk", "256k") as disk:
        shutil.copy2(base.red, disk / "red.pt")
        shutil.copy2(base.red.with_suffix(".json"), disk / "red.json")
        with open(disk / "filler", "wb", buffering=0) as fh:
            try:
                while True:
                    fh.write(b"\0" * 4096)
            except OSError as err:
                assert err.errno == errno.ENOSPC
        before = tree_hashes(disk / "red.pt", disk / "red.json")
        objects = base.root / "w" / "objects"
        run = Run(
            [
                "-q",
                "train",
                "--positive",
                str(objects / "red"),
                "--negative",
                str(objects / "blue"),
                "-o",
                str(disk / "red.pt"),
                *TRAIN_FLAGS,
            ]
        )
        rc, err = run.finish()
        assert rc == 2 and len(err.strip().splitlines()) == 1, err
        assert "no room for detector 'red.pt'" in err and "KiB free" in err, err
        assert tree_hashes(disk / "red.pt", disk / "red.json") == before
        assert not temp_files(disk)


def test_folder_turns_read_only_under_a_running_extract(base, tmp_path):
    """The output folder becomes read-only while extract trains: one line, previous result."""
    with tmpfs(tmp_path / "ro", "2m") as ro:
        out = shutil.copytree(base.out, ro / "out")
        previous = tree_hashes(out)
        task = write_task(base, steps=100000, time_budget=2.0, seed=11)
        run = Run(extract_args(task, out, tmp_path / "cache"))
        assert run.wait_for("[1/2] red")
        make_readonly(ro)
        rc, err = run.finish()
        assert rc == 2 and "EROFS" in err and str(out) in err, err
        assert err.strip().splitlines()[-1].startswith("lfd-nemo: error:")
        assert folder_state(out, previous) == "previous"


def test_two_extracts_on_one_cache_train_each_detector_once(base, tmp_path):
    """Concurrent runs on one cache: each missing detector is trained by one of them."""
    task = write_task(base, seed=5, steps=30)  # new fingerprints: both detectors missing
    cache = tmp_path / "cache"
    runs = [Run(extract_args(task, tmp_path / f"out{i}", cache)) for i in range(2)]
    trained: list[str] = []
    for run in runs:
        rc, err = run.finish()
        assert rc == 0 or (rc == 2 and unlearned(err)), err
        # Each object's progress bar ends with "trained (s)" or "cached (s)".
        status = dict(re.findall(r"\] (red|blue): [^\r\n]*?(trained|cached) \(", err))
        assert set(status) == {"red", "blue"}, err
        trained += [n for n, st in status.items() if st == "trained"]
    assert sorted(trained) == ["blue", "red"], trained  # once each, by either run
    assert len(list((cache / "detectors").glob("*.pt"))) == 2


def test_check_folder_without_create_proves_the_folder_creatable_and_makes_nothing(tmp_path):
    from lfd_nemo.errors import InputError
    from lfd_nemo.fileio import check_folder

    later = tmp_path / "a" / "b"
    assert check_folder(later, create=False) == later
    assert list(tmp_path.iterdir()) == []  # neither a/ nor a probe file left
    (tmp_path / "f").write_text("")
    with pytest.raises(InputError, match="folder .*f/b': '.*f' is not a folder"):
        check_folder(tmp_path / "f" / "b", create=False)  # a file where a folder must go
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    for folder in (tmp_path / "dangling", tmp_path / "dangling" / "b"):  # a link in the way
        with pytest.raises(InputError, match="dangling' is a link to nowhere"):
            check_folder(folder, create=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling", "f"]
    assert check_folder(later) == later and later.is_dir()  # create=True makes it
