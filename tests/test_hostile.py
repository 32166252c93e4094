"""Hostile but realistic use (issue 18): bad files, odd paths, full disks, interrupts, races.

Table-driven: every case builds its inputs, runs the CLI in-process, and asserts the exit
code, a one-line message on stderr that names the file or field (no traceback), and that no
file that existed before was changed and no temporary file was left behind. One tiny world
is trained once per module (two 4-step detectors); the cases copy what they corrupt.
Full-disk and read-only cases use a small tmpfs (skipped where `mount` is not allowed).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import logging
import os
import pickle
import shutil
import stat
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import unlearned, write_frame_folder, write_video
from test_pipeline import TINY as PIPELINE_TINY
from test_pipeline import make_world, set_thresholds

from lfd_nemo.cli import main
from lfd_nemo.config import TaskConfig
from lfd_nemo.detector import Detector
from lfd_nemo.errors import InputError
from lfd_nemo.reward import RewardFunction
from lfd_nemo.spec import GoalSpec, RewardSpec, RewardTerm

TINY = {**PIPELINE_TINY, "val_batches": 1}
TRAIN_FLAGS = [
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
    "--set",
    "val_batches=1",
    "--set",
    "d_min=3",
    "--set",
    "d_max=6",
    "--set",
    "precision=fp32",
]


# --------------------------------------------------------------------------------------------
# the world, trained once


@dataclass(frozen=True)
class Base:
    """A trained tiny world: task file, a consistent output folder, its detector cache."""

    root: Path
    task: Path
    out: Path
    cache: Path
    spec: Path  # a reward.json with one term (red), its detectors next to it
    video: Path  # an .mp4 of a demo

    @property
    def red(self) -> Path:
        return self.out / "detectors" / "red.pt"

    @property
    def demo(self) -> Path:
        return self.root / "w" / "demos" / "demo_01"


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """One torch thread: the tiny networks gain nothing from two on a busy 2-core machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def tiny_task(root: Path) -> Path:
    task = make_world(root)
    data = json.loads(task.read_text())
    data["detector"] = TINY
    task.write_text(json.dumps(data))
    return task


def build_base(tmp_path_factory: pytest.TempPathFactory) -> Base:
    """Train the tiny world (the `hostile_base` session fixture of conftest.py calls this)."""
    root = tmp_path_factory.mktemp("hostile")
    task = tiny_task(root / "w")
    out, cache = root / "out", root / "cache"
    args = ["-q", "extract", str(task), "--out", str(out), "--cache-dir", str(cache)]
    with one_thread():
        main(args)  # trains both detectors (the exit code depends on what 4 steps learn)
    set_thresholds(cache, -1e9)  # always present: the next run and every case are deterministic
    assert main(args) == 0
    # A reward spec with one term, for the reward cases (4-step detectors find no motion).
    spec_dir = root / "spec"
    shutil.copytree(out / "detectors", spec_dir / "detectors")
    fp = json.loads((spec_dir / "detectors" / "red.json").read_text())["fingerprint"]
    goal = GoalSpec.load(out / "goal.json")
    RewardSpec(
        task=goal.task,
        frame_size=goal.frame_size,
        detectors={"red": "detectors/red.pt"},
        terms=[RewardTerm("red", (10.0, 8.0), ((16.0, 0.0), (0.0, 16.0)))],
        min_std_px=2.0,
        detector_fingerprints={"red": fp},
    ).save(spec_dir / "reward.json")
    frames = np.stack([np.full((48, 64, 3), 100 + i, np.uint8) for i in range(12)])
    video = write_video(root / "demo.mp4", frames)
    return Base(root, task, out, cache, spec_dir / "reward.json", video)


@pytest.fixture(scope="module")
def base(hostile_base: Base) -> Iterator[Base]:
    with one_thread():
        yield hostile_base


# --------------------------------------------------------------------------------------------
# helpers


def tree_hashes(*roots: Path) -> dict[str, str]:
    """sha256 of every file under `roots` (lock files excluded: they are created on purpose)."""
    out = {}
    for r in roots:
        for p in sorted(r.rglob("*")) if r.is_dir() else [r]:
            if p.is_file() and not p.name.endswith(".lock"):
                out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def temp_files(*roots: Path) -> list[Path]:
    return [p for r in roots if r.is_dir() for p in r.rglob("*.tmp")]


def can_mount() -> bool:
    return os.geteuid() == 0 and shutil.which("mount") is not None


@contextlib.contextmanager
def tmpfs(path: Path, size: str = "1m", readonly: bool = False) -> Iterator[Path]:
    """A small tmpfs at `path` (skips the test where mounting is not allowed)."""
    path.mkdir(parents=True, exist_ok=True)
    if not can_mount():
        pytest.skip("needs root and mount(8) for a tmpfs")
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def make_readonly(path: Path) -> None:
    r = subprocess.run(["mount", "-o", "remount,ro", str(path)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot remount read-only: {r.stderr.decode().strip()}")


def fill(folder: Path, leave: int = 0) -> None:
    """Fill the file system of `folder` until at most `leave` bytes are free."""
    with open(folder / "filler", "wb", buffering=0) as fh:
        block = b"\0" * 4096
        try:
            while True:
                fh.write(block)
        except OSError as err:
            assert err.errno == errno.ENOSPC
    if leave:
        with open(folder / "filler", "r+b") as fh:
            fh.truncate(max(0, (folder / "filler").stat().st_size - leave))


# --------------------------------------------------------------------------------------------
# the table


@dataclass
class Ctx:
    """What a case's `build` gets: the trained world, a fresh folder, the stack of fixtures."""

    base: Base
    tmp: Path
    stack: contextlib.ExitStack
    monkeypatch: pytest.MonkeyPatch
    checks: list[Callable[[], None]] = field(default_factory=list)
    watch: list[Path] = field(default_factory=list)  # more files that must not change

    def copy(self, src: Path, name: str | None = None) -> Path:
        dst = self.tmp / (name or src.name)
        (shutil.copytree if src.is_dir() else shutil.copy2)(src, dst)
        return dst

    def detector(self, mutate: Callable[[dict], None] | None = None) -> Path:
        """A copy of the red detector in `tmp`, its metadata changed by `mutate`."""
        d = self.tmp / "det"
        d.mkdir(exist_ok=True)
        shutil.copy2(self.base.red, d / "red.pt")
        meta = json.loads(self.base.red.with_suffix(".json").read_text())
        if mutate is not None:
            mutate(meta)
        (d / "red.json").write_text(json.dumps(meta))
        return d / "red.pt"

    def spec(self, mutate: Callable[[dict], None] | None = None) -> Path:
        """A copy of the one-term reward spec with its detectors, changed by `mutate`."""
        d = self.tmp / "spec"
        if not d.exists():
            shutil.copytree(self.base.spec.parent, d)
        if mutate is not None:
            data = json.loads((d / "reward.json").read_text())
            mutate(data)
            (d / "reward.json").write_text(json.dumps(data))
        return d / "reward.json"

    def task(self, text: str) -> Path:
        """A task file in the world's folder (so its relative paths resolve)."""
        p = self.tmp / "w"
        if not p.exists():
            shutil.copytree(self.base.task.parent, p)
        t = p / "task.yaml"
        t.write_text(text)
        return t

    def extract(self, task: Path, out: Path | None = None, cache: Path | None = None) -> list[str]:
        return [
            "-q",
            "extract",
            str(task),
            "--out",
            str(out or self.tmp / "out"),
            "--cache-dir",
            str(cache or self.tmp / "cache"),
        ]

    def train(self, output: Path, *extra: str) -> list[str]:
        w = self.base.root / "w" / "objects"
        return [
            "-q",
            "train",
            "--positive",
            str(w / "red"),
            "--negative",
            str(w / "blue"),
            "-o",
            str(output),
            *TRAIN_FLAGS,
            *extra,
        ]


TASK_YAML = """\
name: red_top_left
objects:
  red: objects/red
  blue: objects/blue
negatives: [objects/hand]
demonstrations: [demos/demo_*]
detector: {detector}
{extra}
"""


def task_yaml(detector: str = "{height: 24, depth: 1, channels: 4, steps: 4}", extra: str = ""):
    return TASK_YAML.format(detector=detector, extra=extra)


def _no_cache(ctx: Ctx) -> None:
    ctx.checks.append(lambda: not (ctx.tmp / "cache").exists() or pytest.fail("it trained"))


def negative_is_a_link_to_a_positive(ctx: Ctx) -> list[str]:
    """A negative that is a symbolic link to an object's video: the same video, refused
    with the task file's other checks (it was caught by content only, after the other
    detectors trained)."""
    _no_cache(ctx)
    task = ctx.task(task_yaml().replace("[objects/hand]", "[objects/hand, redlink]"))
    (task.parent / "redlink").symlink_to("objects/red")
    return ctx.extract(task)


def two_objects_one_video_copied(ctx: Ctx) -> list[str]:
    """Blue's video a copy of red's: said as two objects with one video (the task names no
    negative with red's content), before anything trains."""
    _no_cache(ctx)
    task = ctx.task(task_yaml().replace("blue: objects/blue", "blue: objects/red_copy"))
    shutil.copytree(task.parent / "objects" / "red", task.parent / "objects" / "red_copy")
    return ctx.extract(task)


def _extract_task(text: str) -> Callable[[Ctx], list[str]]:
    def build(ctx: Ctx) -> list[str]:
        _no_cache(ctx)  # every such error comes before any training
        return ctx.extract(ctx.task(text))

    return build


# --- class 1: full disk / read-only places ----------------------------------------------------


def full_disk_recording(ctx: Ctx) -> list[str]:
    """recording.rrd (and the rest) onto a full disk: the previous result stays."""
    disk = ctx.stack.enter_context(tmpfs(ctx.tmp / "disk", "1m"))
    out = disk / "out"
    shutil.copytree(ctx.base.out, out)
    cache = ctx.copy(ctx.base.cache)
    fill(disk, leave=64 * 1024)  # room for the detectors and specs, not for the recording
    ctx.watch += [out, cache]
    return ctx.extract(ctx.base.task, out, cache)


def out_readonly(ctx: Ctx) -> list[str]:
    ro = ctx.stack.enter_context(tmpfs(ctx.tmp / "ro", "1m"))
    make_readonly(ro)
    _no_cache(ctx)
    return ctx.extract(ctx.base.task, ro / "out")


def cache_readonly_missing(ctx: Ctx) -> list[str]:
    """A read-only cache that lacks a detector: refused before training, not after."""
    ro = ctx.stack.enter_context(tmpfs(ctx.tmp / "ro", "1m"))
    make_readonly(ro)
    ctx.checks.append(lambda: not (ctx.tmp / "out" / "goal.json").exists() or pytest.fail())
    return ctx.extract(ctx.base.task, ctx.tmp / "out", ro)


def train_readonly(ctx: Ctx) -> list[str]:
    ro = ctx.stack.enter_context(tmpfs(ctx.tmp / "ro", "1m"))
    make_readonly(ro)
    return ctx.train(ro / "d.pt")


def train_full_disk(ctx: Ctx) -> list[str]:
    """`train -o` onto a full disk: refused before the training, not after it."""
    disk = ctx.stack.enter_context(tmpfs(ctx.tmp / "disk", "1m"))
    fill(disk, leave=16 * 1024)
    ctx.monkeypatch.setattr("lfd_nemo.train.train_detector", _must_not_train)
    return ctx.train(disk / "d.pt")


def _must_not_train(*args, **kwargs):
    pytest.fail("it trained")


def cache_full_disk(ctx: Ctx) -> list[str]:
    """`extract` with its cache on a full disk: said before the first detector trains (its
    write failed after the training, and the run stopped there)."""
    disk = ctx.stack.enter_context(tmpfs(ctx.tmp / "disk", "1m"))
    fill(disk, leave=16 * 1024)
    ctx.monkeypatch.setattr("lfd_nemo.train.train_detector", _must_not_train)
    return ctx.extract(ctx.base.task, ctx.tmp / "out", disk / "cache")


def train_disk_fills_during_training(ctx: Ctx) -> list[str]:
    """The disk fills while `train` runs (its room check passed): the trained detector goes
    to the temporary folder, and the one line says where."""
    disk = ctx.stack.enter_context(tmpfs(ctx.tmp / "disk", "1m"))
    fill(disk)
    ctx.monkeypatch.setattr("lfd_nemo.fileio.check_room", lambda *a, **k: None)
    spare = ctx.tmp / "spare"
    spare.mkdir()
    ctx.monkeypatch.setattr("tempfile.tempdir", str(spare))

    def kept() -> None:
        (det,) = spare.glob("lfd-nemo-train-*/d.pt")
        assert Detector.load(det).metadata["config"]["steps"] == 4

    ctx.checks.append(kept)
    return ctx.train(disk / "d.pt")


def csv_full_disk_injected(ctx: Ctx) -> list[str]:
    """ENOSPC while a CSV is written (injected): the previous CSV stays, no temp file."""
    out = ctx.tmp / "old.csv"
    out.write_text("previous result\n")

    def no_space(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    ctx.monkeypatch.setattr("lfd_nemo.cli.os.fsync", no_space)
    return ["-q", "detect", str(ctx.base.red), str(ctx.base.demo), "-o", str(out)]


def parent_is_a_file(ctx: Ctx) -> list[str]:
    (ctx.tmp / "file").write_text("x")
    return [
        "-q",
        "detect",
        str(ctx.base.red),
        str(ctx.base.demo),
        "-o",
        str(ctx.tmp / "file/x.csv"),
    ]


# --- class 2: interrupts ---------------------------------------------------------------------


def _ctrl_c_in_training(ctx: Ctx, after_steps: int = 3) -> None:
    """Ctrl-C after a few optimiser steps: train_detector returns the best model so far."""
    from lfd_nemo import train

    real = train._Run.step
    calls = {"n": 0}

    def step(self, data):
        calls["n"] += 1
        if calls["n"] > after_steps:
            raise KeyboardInterrupt
        return real(self, data)

    ctx.monkeypatch.setattr(train._Run, "step", step)


def train_ctrl_c(ctx: Ctx) -> list[str]:
    existing = ctx.copy(ctx.base.out / "detectors", "old")
    _ctrl_c_in_training(ctx)
    return ctx.train(existing / "red.pt")


def train_ctrl_c_new(ctx: Ctx) -> list[str]:
    _ctrl_c_in_training(ctx)
    ctx.checks.append(lambda: not (ctx.tmp / "new.pt").exists() or pytest.fail("written"))
    return ctx.train(ctx.tmp / "new.pt")


def extract_ctrl_c_in_commit(ctx: Ctx) -> list[str]:
    """Ctrl-C raised by the 3rd rename of extract's final commit: all renames are undone."""
    out, cache = ctx.copy(ctx.base.out), ctx.copy(ctx.base.cache)
    ctx.watch += [out]
    real, calls = os.replace, {"n": 0}

    def replace(a, b):
        if Path(b).parent in (out, out / "detectors") and not Path(b).name.endswith(".tmp"):
            calls["n"] += 1
            if calls["n"] == 3:
                raise KeyboardInterrupt
        return real(a, b)

    ctx.monkeypatch.setattr("lfd_nemo.fileio.os.replace", replace)
    return ctx.extract(ctx.base.task, out, cache)


# --- class 4: output paths that destroy data -------------------------------------------------


def train_o_json(ctx: Ctx) -> list[str]:
    (ctx.tmp / "x.json").write_text('{"precious": true}')
    return ctx.train(ctx.tmp / "x.json")


def detect_o_own_json(ctx: Ctx) -> list[str]:
    det = ctx.detector()
    return ["-q", "detect", str(det), str(ctx.base.demo), "-o", str(det.with_suffix(".json"))]


def detect_o_video(ctx: Ctx) -> list[str]:
    v = ctx.copy(ctx.base.video)
    return ["-q", "detect", str(ctx.base.red), str(v), "-o", str(v)]


def reward_o_spec(ctx: Ctx) -> list[str]:
    spec = ctx.spec()
    return ["-q", "reward", str(spec), str(ctx.base.demo), "-o", str(spec)]


def reward_o_video(ctx: Ctx) -> list[str]:
    v = ctx.copy(ctx.base.video)
    return ["-q", "reward", str(ctx.spec()), str(v), "-o", str(v)]


def reward_o_detector(ctx: Ctx) -> list[str]:
    spec = ctx.spec()
    det = spec.parent / "detectors" / "red.pt"
    return ["-q", "reward", str(spec), str(ctx.base.demo), "-o", str(det)]


def detect_o_dev_full(ctx: Ctx) -> list[str]:
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")

    def still_a_device() -> None:
        assert stat.S_ISCHR(os.stat("/dev/full").st_mode)

    ctx.checks.append(still_a_device)
    return ["-q", "detect", str(ctx.base.red), str(ctx.base.demo), "-o", "/dev/full"]


def detect_o_symlink_to_device(ctx: Ctx) -> list[str]:
    (ctx.tmp / "link.csv").symlink_to("/dev/null")
    return ["-q", "detect", str(ctx.base.red), str(ctx.base.demo), "-o", str(ctx.tmp / "link.csv")]


def detect_o_folder(ctx: Ctx) -> list[str]:
    (ctx.tmp / "folder").mkdir()
    return ["-q", "detect", str(ctx.base.red), str(ctx.base.demo), "-o", str(ctx.tmp / "folder")]


def detect_o_inside_frame_folder(ctx: Ctx) -> list[str]:
    demo = ctx.copy(ctx.base.demo)
    return ["-q", "detect", str(ctx.base.red), str(demo), "-o", str(demo / "999999.png")]


def detect_o_hard_link_of_video(ctx: Ctx) -> list[str]:
    v = ctx.copy(ctx.base.video)
    os.link(v, ctx.tmp / "alias.csv")
    return ["-q", "detect", str(ctx.base.red), str(v), "-o", str(ctx.tmp / "alias.csv")]


def train_json_is_a_folder(ctx: Ctx) -> list[str]:
    (ctx.tmp / "d.json").mkdir()
    return ctx.train(ctx.tmp / "d.pt")


# --- class 7: malformed detector and spec files ----------------------------------------------


def _detect_with(mutate: Callable[[dict], None]) -> Callable[[Ctx], list[str]]:
    def build(ctx: Ctx) -> list[str]:
        return ["-q", "detect", str(ctx.detector(mutate)), str(ctx.base.demo)]

    return build


def _detect_with_pt(content: bytes) -> Callable[[Ctx], list[str]]:
    def build(ctx: Ctx) -> list[str]:
        det = ctx.detector()
        det.write_bytes(content)
        return ["-q", "detect", str(det), str(ctx.base.demo)]

    return build


def _reward_with(mutate: Callable[[dict], None]) -> Callable[[Ctx], list[str]]:
    def build(ctx: Ctx) -> list[str]:
        return ["-q", "reward", str(ctx.spec(mutate)), str(ctx.base.demo)]

    return build


def _reward_file(content: bytes) -> Callable[[Ctx], list[str]]:
    def build(ctx: Ctx) -> list[str]:
        spec = ctx.spec()
        spec.write_bytes(content)
        return ["-q", "reward", str(spec), str(ctx.base.demo)]

    return build


def _set(path: str, value):
    def mutate(d: dict) -> None:
        *keys, last = path.split(".")
        for k in keys:
            d = d[k]
        if value is KeyError:
            del d[last]
        else:
            d[last] = value

    return mutate


def _duplicate_term(d: dict) -> None:
    d["terms"] = d["terms"] * 2


def _spec_text(ctx_spec: Path) -> str:
    return ctx_spec.read_text()


def reward_duplicate_json_key(ctx: Ctx) -> list[str]:
    spec = ctx.spec()
    text = spec.read_text().replace('"min_std_px"', '"min_std_px": 5.0, "min_std_px"', 1)
    spec.write_text(text)
    return ["-q", "reward", str(spec), str(ctx.base.demo)]


def _goal_with(mutate: Callable[[dict], None]) -> Callable[[Ctx], list[str]]:
    def build(ctx: Ctx) -> list[str]:
        data = json.loads((ctx.base.out / "goal.json").read_text())
        mutate(data)
        p = ctx.tmp / "goal.json"
        p.write_text(json.dumps(data))
        return ["plan", str(p)]

    return build


def _relevant_without_goal(d: dict) -> None:
    d["objects"]["red"].update(relevant=True, goal=None)


def _negative_std(d: dict) -> None:
    d["objects"]["red"]["goal"]["std"] = [-1.0, 2.0]


def _negative_cov(d: dict) -> None:
    d["objects"]["red"]["goal"]["cov"] = [[-4.0, 0.0], [0.0, 1.0]]


def _not_psd_cov(d: dict) -> None:
    d["objects"]["red"]["goal"]["cov"] = [[1.0, 5.0], [5.0, 1.0]]


# --- class 6: late or missing validation -----------------------------------------------------


def dup_object_key(ctx: Ctx) -> list[str]:
    text = task_yaml().replace(
        "  blue: objects/blue\n", "  blue: objects/blue\n  red: objects/blue\n"
    )
    _no_cache(ctx)
    return ctx.extract(ctx.task(text))


def mixed_demo_sizes(ctx: Ctx) -> list[str]:
    t = ctx.task(task_yaml())
    write_frame_folder(t.parent / "demos" / "demo_03", np.zeros((10, 24, 32, 3), np.uint8))
    _no_cache(ctx)
    return ctx.extract(t)


def glob_chars_in_task_folder(ctx: Ctx) -> list[str]:
    """A task folder named like a glob ('w[1]'): its own path is not a pattern."""
    src = ctx.task(task_yaml(extra="relevance_px: .inf"))
    odd = ctx.tmp / "w[1]"
    src.parent.rename(odd)
    _no_cache(ctx)
    return ctx.extract(odd / "task.yaml")  # reaches the relevance_px check: globs matched


def corrupt_last_demo_frame(ctx: Ctx) -> list[str]:
    """A frame-folder demo whose last image is broken: said before training, not after it."""
    t = ctx.task(task_yaml())
    last = sorted((t.parent / "demos" / "demo_01").iterdir())[-1]
    last.write_bytes(b"not a png")
    _no_cache(ctx)
    return ctx.extract(t)


def utf16_task(ctx: Ctx) -> list[str]:
    t = ctx.task("")
    t.write_bytes(task_yaml().encode("utf-16"))
    return ctx.extract(t)


def train_set_bool(ctx: Ctx) -> list[str]:
    return ctx.train(ctx.tmp / "d.pt", "--set", "val_every=true")


def train_time_budget_inf(ctx: Ctx) -> list[str]:
    return ctx.train(ctx.tmp / "d.pt", "--time-budget", "inf")


def train_height_zero(ctx: Ctx) -> list[str]:
    return ctx.train(ctx.tmp / "d.pt", "--height", "0")


def train_o_long_name(ctx: Ctx) -> list[str]:
    """A name that fits the file system but not with the temporary file's prefix and suffix:
    refused before the training, not by the write after it."""
    return ctx.train(ctx.tmp / ("m" * 240 + ".pt"))


@dataclass(frozen=True)
class Case:
    id: str
    build: Callable[[Ctx], list[str]]
    rc: int
    says: tuple[str, ...]  # parts of the one-line message
    changes: bool = False  # the case is meant to write something (it says what in checks)


CASES = [
    # 1. full disk / read-only places
    Case("recording-full-disk", full_disk_recording, 2, ("recording.rrd", "ENOSPC")),
    Case("out-read-only", out_readonly, 2, ("output folder", "/ro/out", "EROFS")),
    Case("cache-read-only", cache_readonly_missing, 2, ("detector cache folder", "EROFS")),
    Case("train-o-read-only", train_readonly, 2, ("detector folder", "/ro'", "EROFS")),
    Case("train-full-disk", train_full_disk, 2, ("no room for detector", "d.pt'", "KiB free")),
    Case("cache-full-disk", cache_full_disk, 2, ("no room for 2 detectors of this run", "KiB")),
    Case(
        "train-disk-fills",
        train_disk_fills_during_training,
        2,
        ("cannot write detector", "ENOSPC", "was written to", "spare/lfd-nemo-train-"),
        changes=True,
    ),
    Case("csv-enospc", csv_full_disk_injected, 2, ("cannot write output", "old.csv", "ENOSPC")),
    Case("parent-is-a-file", parent_is_a_file, 2, ("output folder", "file'", "not a folder")),
    # 2. interrupts
    Case("train-ctrl-c-keeps-old", train_ctrl_c, 130, ("interrupted", "no detector was written")),
    Case("train-ctrl-c-new", train_ctrl_c_new, 130, ("interrupted", "--keep-interrupted")),
    Case("extract-ctrl-c-commit", extract_ctrl_c_in_commit, 130, ("interrupted", "previous")),
    # 4. output paths that destroy data
    Case("train-o-json", train_o_json, 2, ("x.json", "must end in .pt")),
    Case("detect-o-own-json", detect_o_own_json, 2, ("red.json", "is also an input")),
    Case("detect-o-video", detect_o_video, 2, ("demo.mp4", "is also an input")),
    Case("reward-o-spec", reward_o_spec, 2, ("reward.json", "is also an input")),
    Case("reward-o-video", reward_o_video, 2, ("demo.mp4", "is also an input")),
    Case("reward-o-detector", reward_o_detector, 2, ("red.pt", "is also an input")),
    Case("detect-o-dev-full", detect_o_dev_full, 2, ("/dev/full", "a character device")),
    Case("detect-o-link-to-device", detect_o_symlink_to_device, 2, ("link.csv", "device")),
    Case("detect-o-folder", detect_o_folder, 2, ("folder", "is a folder")),
    Case("detect-o-in-frames", detect_o_inside_frame_folder, 2, ("999999.png", "input folder")),
    Case("detect-o-hard-link", detect_o_hard_link_of_video, 2, ("alias.csv", "also an input")),
    Case("train-json-is-folder", train_json_is_a_folder, 2, ("d.json", "is a folder")),
    Case("train-o-long-name", train_o_long_name, 2, ("mmm.pt': its file name is too long",)),
    # 6. late or missing validation
    Case("dup-object-key", dup_object_key, 2, ("task.yaml", "'red' appears twice", "line 5")),
    Case(
        "detector-list",
        _extract_task(task_yaml(detector="[]")),
        2,
        ("task.yaml", "'detector' must be a mapping"),
    ),
    Case(
        "detector-zero",
        _extract_task(task_yaml(detector="0")),
        2,
        ("task.yaml", "'detector' must be a mapping", "int 0"),
    ),
    Case(
        "steps-true",
        _extract_task(task_yaml(detector="{steps: true}")),
        2,
        ("task.yaml", "'steps' = True (a bool)"),
    ),
    Case(
        "height-true",
        _extract_task(task_yaml(detector="{height: true}")),
        2,
        ("'height' = True (a bool)",),
    ),
    Case(
        "height-huge",
        _extract_task(task_yaml(detector="{height: 100000}")),
        2,
        ("'height' = 100000", "at most 2048"),
    ),
    Case(
        "relevance-inf",
        _extract_task(task_yaml(extra="relevance_px: .inf")),
        2,
        ("'relevance_px' must be a finite number",),
    ),
    Case("mixed-demo-sizes", mixed_demo_sizes, 2, ("demo_03", "32x24", "64x48", "one size")),
    Case(
        "yaml-syntax",
        _extract_task("name: red\nobjects: {red: [unclosed\n"),
        2,
        ("task.yaml", "not valid YAML", "line 3"),
    ),
    Case(  # the parser recursed into a RecursionError traceback
        "yaml-nested-deep",
        _extract_task("name: " + "[" * 100_000 + "]" * 100_000 + "\n"),
        2,
        ("task.yaml", "nested too deeply"),
    ),
    Case(  # a traceback: "embedded null byte"
        "path-with-nul",
        _extract_task(task_yaml().replace("red: objects/red", 'red: "objects/red\\0"')),
        2,
        ("'objects.red'", "control character", "'\\x00'"),
    ),
    Case(  # the message was three lines
        "path-with-newline",
        _extract_task(task_yaml().replace("[objects/hand]", '["objects/\\nhand"]')),
        2,
        ("'negatives[0]'", "control character", "'\\n'"),
    ),
    Case(
        "lr-nan",
        _extract_task(task_yaml(detector="{lr: .nan}")),
        2,
        ("'lr' = nan", "finite"),
    ),
    Case(
        "time-budget-inf",
        _extract_task(task_yaml(detector="{time_budget: .inf}")),
        2,
        ("'time_budget' = inf",),
    ),
    Case(
        "same-video-twice",
        _extract_task(task_yaml().replace("blue: objects/blue", "blue: objects/red")),
        2,
        ("objects 'red' and 'blue' have the same video",),
    ),
    Case(
        "negative-is-positive",
        _extract_task(task_yaml().replace("[objects/hand]", "[objects/hand, objects/red]")),
        2,
        ("'negatives[1]' is the positive video of object 'red'",),
    ),
    Case(
        "negative-links-to-positive",
        negative_is_a_link_to_a_positive,
        2,
        ("'negatives[1]' is the positive video of object 'red'",),
    ),
    Case("task-folder-glob-chars", glob_chars_in_task_folder, 2, ("w[1]", "'relevance_px'")),
    Case(
        "two-objects-one-video-copied",
        two_objects_one_video_copied,
        2,
        ("the video of object 'blue'", "red_copy') has the same content", "of its own"),
    ),
    Case("utf16-task", utf16_task, 2, ("task.yaml", "not UTF-8")),
    Case("corrupt-demo-frame", corrupt_last_demo_frame, 2, ("demonstrations", "cannot be decoded")),
    Case("train-set-bool", train_set_bool, 2, ("'val_every' = True (a bool)",)),
    Case("train-time-budget-inf", train_time_budget_inf, 2, ("'time_budget' = inf",)),
    Case("train-height-zero", train_height_zero, 2, ("'height' = 0",)),
    # 7. malformed detector and spec files
    Case("pt-random", _detect_with_pt(os.urandom(3000)), 2, ("red.pt", "not a readable")),
    Case("pt-empty", _detect_with_pt(b""), 2, ("red.pt", "not a readable")),
    Case(
        "pt-foreign-pickle",
        _detect_with_pt(pickle.dumps({"weights": np.zeros(3)})),
        2,
        ("red.pt", "not a readable", "UnpicklingError"),
    ),
    Case(
        "json-no-input-size",
        _detect_with(_set("model.input_size", KeyError)),
        2,
        ("red.json", "'model.input_size'"),
    ),
    Case("json-no-threshold", _detect_with(_set("threshold", KeyError)), 2, ("'threshold'",)),
    Case(
        "threshold-high",
        _detect_with(_set("threshold", "high")),
        2,
        ("red.json", "'threshold' must be a finite number", "'high'"),
    ),
    Case("threshold-nan", _detect_with(_set("threshold", float("nan"))), 2, ("'threshold'",)),
    Case(
        "readout-unknown",
        _detect_with(_set("model.readout", "magic")),
        2,
        ("'model.readout' must be one of",),
    ),
    Case(
        "input-size-zero",
        _detect_with(_set("model.input_size", [0, 0])),
        2,
        ("'model.input_size'", "[0, 0]"),
    ),
    Case(
        "input-size-negative",
        _detect_with(_set("model.input_size", [-5, 80])),
        2,
        ("'model.input_size'",),
    ),
    Case(
        "input-size-huge",  # cv2 asked for 30 GB, torch for 60 GB (a hand-edited file)
        _detect_with(_set("model.input_size", [100000, 100000])),
        2,
        ("'model.input_size'", "2048"),
    ),
    Case(
        "radius-huge",  # overflowed in the readout, after the file had loaded
        _detect_with(_set("model.readout_radius", 10**21)),
        2,
        ("'model.readout_radius'",),
    ),
    Case(
        "input-size-string",
        _detect_with(_set("model.input_size", "60x80")),
        2,
        ("'model.input_size'", "'60x80'"),
    ),
    Case(
        "foreign-schema",
        _detect_with(_set("schema", "acme/detector/7")),
        2,
        ("red.json", "'schema'", "acme/detector/7"),
    ),
    Case("depth-true", _detect_with(_set("model.depth", True)), 2, ("'model.depth'",)),
    # a hand-edited shape: named in the .json, not blamed on the weights as unreadable
    Case(
        "depth-other",
        _detect_with(_set("model.depth", 2)),
        2,
        ("red.pt': its weights are not of the network", "red.json", "depth 2"),
    ),
    Case(
        "extent-gone",
        _detect_with(_set("model.extent", KeyError)),
        2,
        ("its weights are not of the network", "red.json' describes ('model': depth 1"),
    ),
    Case(
        "radius-negative",
        _detect_with(_set("model.readout_radius", -1)),
        2,
        ("'model.readout_radius'",),
    ),
    Case(
        "spec-detector-json",
        _reward_with(_set("detectors.red", "detectors/red.json")),
        2,
        ("reward.json", "'detectors.red'", ".pt"),
    ),
    Case(
        "spec-nested-deep",
        _reward_file(b"[" * 100_000 + b"]" * 100_000),
        2,
        ("reward.json", "nested too deeply"),
    ),
    Case(
        "spec-utf16",
        _reward_file(json.dumps({"schema": "lfd-nemo/reward/1"}).encode("utf-16")),
        2,
        ("reward.json", "not UTF-8"),
    ),
    Case("spec-binary", _reward_file(bytes(range(256)) * 4), 2, ("reward.json", "not UTF-8")),
    Case(
        "spec-is-a-detector",
        lambda ctx: ["-q", "reward", str(ctx.detector()), str(ctx.base.demo)],
        2,
        ("red.pt' is a detector's weights, not a reward spec", "give the reward.json"),
    ),
    Case("spec-duplicate-term", _reward_with(_duplicate_term), 2, ("terms[1] repeats", "'red'")),
    Case("spec-duplicate-key", reward_duplicate_json_key, 2, ("'min_std_px' appears twice",)),
    Case(
        "spec-mixed-runs",
        _reward_with(_set("detector_fingerprints.red", "0" * 64)),
        2,
        ("reward.json", "mixes two runs"),
    ),
    Case(
        "goal-relevant-null",
        _goal_with(_relevant_without_goal),
        2,
        ("goal.json", "'objects.red.relevant' is true", "null"),
    ),
    Case("goal-negative-std", _goal_with(_negative_std), 2, ("'objects.red.goal.std'",)),
    Case("goal-negative-cov", _goal_with(_negative_cov), 2, ("'objects.red.goal.cov'",)),
    Case("goal-cov-not-psd", _goal_with(_not_psd_cov), 2, ("'objects.red.goal.cov'",)),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hostile(case: Case, base: Base, tmp_path, capsys, monkeypatch):
    with contextlib.ExitStack() as stack:
        ctx = Ctx(base, tmp_path, stack, monkeypatch)
        argv = case.build(ctx)
        watched = [base.root, tmp_path, *ctx.watch]
        before = tree_hashes(*watched)
        capsys.readouterr()
        if argv[0] == "plan":
            from examples.plan_from_goal import main as plan_main

            rc = plan_main(argv[1:])
        else:
            rc = main(argv)
        err = capsys.readouterr().err.strip()
        assert rc == case.rc, err
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        for part in case.says:
            assert part in err, f"{part!r} not in {err!r}"
        after = tree_hashes(*watched)
        changed = [p for p, h in before.items() if after.get(p) != h]
        assert not changed, f"changed or removed: {changed}"
        assert not temp_files(*watched), temp_files(*watched)
        for check in ctx.checks:
            check()


# --------------------------------------------------------------------------------------------
# cases whose answer is to change something, or that have no exit code


def test_train_ctrl_c_keep_interrupted_writes_best_so_far(base, tmp_path, capsys, monkeypatch):
    ctx = Ctx(base, tmp_path, contextlib.ExitStack(), monkeypatch)
    old = ctx.copy(base.out / "detectors", "old") / "red.pt"
    _ctrl_c_in_training(ctx)
    assert main(ctx.train(old, "--keep-interrupted")) == 130
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "wrote the best model so far" in err
    det = Detector.load(old)  # a whole pair, from this run
    assert det.metadata["interrupted"] is True and det.metadata["config"]["steps"] == 4


CORRUPTIONS = {
    "pt-random-bytes": lambda pt: pt.write_bytes(os.urandom(2000)),
    "pt-zero-length": lambda pt: pt.write_bytes(b""),
    "pt-foreign-pickle": lambda pt: pt.write_bytes(pickle.dumps({"w": np.ones(2)})),
    "pt-truncated": lambda pt: pt.write_bytes(pt.read_bytes()[:100]),
    "pt-not-finite": lambda pt: _not_finite(pt),  # NaN detections, then a failed export
    "pt-of-another-detector": lambda pt: pt.write_bytes(_other_pt(pt).read_bytes()),
    "json-no-input-size": lambda pt: _edit_json(pt, _set("model.input_size", KeyError)),
    "json-no-threshold": lambda pt: _edit_json(pt, _set("threshold", KeyError)),
    # own cases: metadata that is not JSON, of another entry, or missing altogether
    "json-garbage": lambda pt: pt.with_suffix(".json").write_bytes(b"\xff\xfe{"),
    "json-nested-deep": lambda pt: pt.with_suffix(".json").write_bytes(b"[" * 10**5 + b"]" * 10**5),
    "json-other-fingerprint": lambda pt: _edit_json(pt, _set("fingerprint", "f" * 64)),
    # `train --keep-interrupted` writes the fingerprint too: a best-so-far model, not finished
    "json-interrupted": lambda pt: _edit_json(pt, _set("interrupted", True)),
    "json-missing": lambda pt: pt.with_suffix(".json").unlink(),
}


def test_a_folder_in_place_of_a_cache_entry_is_said_before_training(base, tmp_path, capsys, caplog):
    """It trained first and failed on the save; now nothing trains."""
    caplog.set_level(logging.INFO)
    cache = shutil.copytree(base.cache, tmp_path / "cache")
    fp = json.loads(base.red.with_suffix(".json").read_text())["fingerprint"]
    pt = cache / "detectors" / f"{fp}.pt"
    pt.unlink()
    pt.mkdir()
    args = ["-q", "extract", str(base.task), "--out", str(tmp_path / "out")]
    assert main([*args, "--cache-dir", str(cache)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "detector cache entry" in err[0] and "a folder" in err[0], err
    assert not [r for r in caplog.records if "trained in" in r.getMessage()]  # nothing trained
    assert pt.is_dir() and not (tmp_path / "out" / "goal.json").exists()


def _not_finite(pt: Path) -> None:
    """NaN weights under metadata that names them (as `Detector.save` would write them)."""
    import torch

    state = torch.load(pt, weights_only=True)
    state["stem.0.weight"][0] = float("nan")
    torch.save(state, pt)
    _edit_json(pt, _set("weights_sha256", hashlib.sha256(pt.read_bytes()).hexdigest()))


def _other_pt(pt: Path) -> Path:
    """Another detector's weights file in the same cache."""
    return next(p for p in pt.parent.glob("*.pt") if p != pt)


def _edit_json(pt: Path, mutate: Callable[[dict], None]) -> None:
    p = pt.with_suffix(".json")
    d = json.loads(p.read_text())
    mutate(d)
    p.write_text(json.dumps(d))


@pytest.mark.parametrize("corruption", list(CORRUPTIONS))
def test_corrupt_cache_entry_is_retrained(corruption, base, tmp_path, capsys, caplog):
    """Any unreadable cache entry counts as missing: a warning, a retrain, a replacement."""
    cache = shutil.copytree(base.cache, tmp_path / "cache")
    fp = json.loads(base.red.with_suffix(".json").read_text())["fingerprint"]
    pt = cache / "detectors" / f"{fp}.pt"
    CORRUPTIONS[corruption](pt)
    args = ["-q", "extract", str(base.task), "--out", str(tmp_path / "out")]
    rc = main([*args, "--cache-dir", str(cache)])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    # The retrained detector has a calibrated threshold: it may see nothing in 4 steps.
    assert rc == 0 or (rc == 2 and unlearned(err)), err
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    said = [w for w in warnings if f"{fp}.pt" in w and "training it again" in w]
    assert len(said) == 1, warnings  # once (it was said twice: planned, then under the lock)
    det = Detector.load(pt)  # replaced by a whole, valid entry
    assert det.metadata["fingerprint"] == fp and det.name == "red"


# --- class 5: memory flat in video length ------------------------------------------------------


def test_reward_detect_and_demo_ends_never_decode_a_whole_video(base, tmp_path, monkeypatch):
    """`reward`, `detect` and the demo ends stream: `read_video` (whole video) is not used."""
    import lfd_nemo.video

    def whole(*args, **kwargs):
        raise AssertionError("read_video decodes a whole video")

    monkeypatch.setattr(lfd_nemo.video, "read_video", whole)
    monkeypatch.setattr("lfd_nemo.detector.read_video", whole)
    assert (
        main(["-q", "reward", str(base.spec), str(base.video), "-o", str(tmp_path / "r.csv")]) == 0
    )
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 13
    assert (
        main(["-q", "detect", str(base.red), str(base.video), "-o", str(tmp_path / "d.csv")]) == 0
    )
    assert len((tmp_path / "d.csv").read_text().splitlines()) == 13
    from lfd_nemo.demos import read_demo_ends

    demos, size = read_demo_ends([base.video, base.video], window=5)
    assert (size.width, size.height) == (64, 48) and demos[0].last_indices[0] == 11


@pytest.mark.parametrize("n", [1, 4, 12, 40])
@pytest.mark.parametrize("kind", ["mp4", "folder"])
def test_streamed_reads_equal_whole_reads(kind, n, tmp_path, base):
    """Streaming readers give the frames and detections the whole-video readers give."""
    from lfd_nemo.streams import detect_chunks
    from lfd_nemo.video import iter_video, read_ends, read_frames, read_video

    rng = np.random.default_rng(n)
    frames = rng.integers(0, 255, (n, 24, 40, 3), dtype=np.uint8)
    path = (
        write_video(tmp_path / "v.mp4", frames)
        if kind == "mp4"
        else write_frame_folder(tmp_path / "v", frames)
    )
    whole = read_video(path).frames
    np.testing.assert_array_equal(np.concatenate(list(iter_video(path, chunk=5))), whole)
    small = np.concatenate(list(iter_video(path, (12, 20), chunk=3)))
    np.testing.assert_array_equal(small, read_video(path, (12, 20)).frames)
    ends = read_ends(path, 15)
    k = min(15, n)
    assert ends.num_frames == n and ends.original_size == (40, 24)
    np.testing.assert_array_equal(ends.first, read_frames(path, list(range(k))))
    np.testing.assert_array_equal(ends.last, read_frames(path, [n - 1 - i for i in range(k)]))
    det = Detector.load(base.red)
    streamed = list(detect_chunks(det, path, chunk=7))
    assert len(streamed) == -(-n // 7)
    # the same up to float rounding: a batch of 7 frames and one of 40 run different conv
    # kernels in fp32 (3e-6 px apart on an AVX2-only CPU)
    np.testing.assert_allclose(
        np.concatenate([d.xy for d in streamed]), det.detect_video(path).xy, rtol=0, atol=1e-4
    )


# --- class 8: the reward API's edges --------------------------------------------------------


@pytest.fixture(scope="module")
def rf(base) -> RewardFunction:
    return RewardFunction.from_spec(base.spec)


def test_reward_of_no_frames_is_empty(rf):
    res = rf.evaluate(np.zeros((0, 48, 64, 3), np.uint8))
    assert res.reward.shape == (0,) and res.success.shape == (0,)
    assert res.terms["red"].shape == (0,) and res.xy["red"].shape == (0, 2)
    assert rf.rewards(np.zeros((0, 48, 64, 3), np.uint8)).shape == (0,)
    assert rf.success_batch(np.zeros((0, 48, 64, 3), np.uint8)).shape == (0,)


@pytest.mark.parametrize(
    ("call", "image", "message"),
    [
        ("evaluate", np.zeros((0, 0, 3), np.uint8), "at least 1x1 pixels"),
        ("__call__", np.zeros((0, 0, 3), np.uint8), "at least 1x1 pixels"),
        ("__call__", np.zeros((2, 48, 64, 3), np.uint8), "rf.rewards(frames)"),
        ("success", np.zeros((2, 48, 64, 3), np.uint8), "rf.success_batch(frames)"),
        ("terms", np.zeros((2, 48, 64, 3), np.uint8), "rf.terms_batch(frames)"),
        ("__call__", np.zeros((48, 64), np.uint8), "one (H, W, 3) RGB image"),  # own: grey
        ("rewards", np.zeros((3, 48, 64, 3), np.float32), "uint8"),  # own: floats
    ],
)
def test_reward_api_edges(rf, call, image, message):
    with pytest.raises(InputError) as err:
        getattr(rf, call)(image)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_single_and_batched_agree(rf):
    frames = np.random.default_rng(0).integers(0, 255, (3, 48, 64, 3), dtype=np.uint8)
    batch = rf.rewards(frames)
    assert batch.shape == (3,)
    # to float rounding: detection's folded convolutions may sum in another order for one
    # frame than for a batch (~1e-6 px), and a far object's reward exp(-d^2 / 18) turns
    # that into a relative 2e-6 at d = 14 px
    assert [rf(f) for f in frames] == pytest.approx(list(batch), rel=1e-5)
    assert rf.success_batch(frames).tolist() == [rf.success(f) for f in frames]


# --- class 9: concurrency ---------------------------------------------------------------------


def test_extract_waits_for_the_run_that_holds_an_entry(base, tmp_path, caplog):
    """A run that finds an entry locked waits, then loads what the other run left there."""
    import fcntl
    import logging

    from lfd_nemo.pipeline import extract

    cache = shutil.copytree(base.cache, tmp_path / "cache")
    fp = json.loads(base.red.with_suffix(".json").read_text())["fingerprint"]
    pt = cache / "detectors" / f"{fp}.pt"
    saved = pt.read_bytes()
    pt.unlink()  # missing now: the run must wait for the lock holder to put it back
    task = TaskConfig.load(base.task)
    result: dict = {}
    fd = os.open(pt.with_suffix(".lock"), os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    with caplog.at_level(logging.INFO, logger="lfd_nemo.pipeline"):
        worker = threading.Thread(
            target=lambda: result.update(r=extract(task, tmp_path / "out", cache_dir=cache))
        )
        worker.start()
        deadline = time.monotonic() + 60
        while not any("waiting for another" in r.getMessage() for r in caplog.records):
            assert time.monotonic() < deadline and worker.is_alive()
            time.sleep(0.05)
        pt.write_bytes(saved)  # the "other run" finishes its detector ...
        fcntl.flock(fd, fcntl.LOCK_UN)  # ... and lets go
        os.close(fd)
        worker.join(120)
    assert not worker.is_alive()
    assert sorted(result["r"].cached) == ["blue", "red"] and result["r"].trained == []


def _to_dev_full(args: list[str]) -> subprocess.CompletedProcess:
    """``lfd-nemo ARGS > /dev/full`` in a child interpreter (skipped without /dev/full)."""
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    with open("/dev/full", "w") as full:
        return subprocess.run(
            [sys.executable, "-m", "lfd_nemo.cli", *args],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )


def test_stdout_to_dev_full_is_one_line(base):
    """`lfd-nemo detect ... > /dev/full`: exit 2 and one line, not a traceback at exit."""
    r = _to_dev_full(["detect", str(base.red), str(base.video)])
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "standard output" in err and "ENOSPC" in err


def test_extract_to_dev_full_names_stdout_and_where_the_table_is(base, tmp_path):
    cache = shutil.copytree(base.cache, tmp_path / "cache")  # nothing to train
    out = tmp_path / "out"
    r = _to_dev_full(
        ["-q", "extract", str(base.task), "--out", str(out), "--cache-dir", str(cache)]
    )
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip()  # it said "No space left on device (ENOSPC)", naming nothing
    assert len(err.splitlines()) == 1 and "summary table to standard output" in err, err
    assert "ENOSPC" in err and str(out / "summary.md") in err and (out / "summary.md").is_file()


def test_pipes_and_devices_as_inputs_are_refused_not_waited_on(base, tmp_path):
    """A named pipe given as a video, a frame, a task, a detector or a spec: exit 2 naming
    it; opening one used to block until a writer came (`train` hung). /dev/zero as a video:
    a device, said so; a folder as the task file too. Run in a child interpreter with a
    timeout, so that a hang fails the test."""
    fifo = tmp_path / "pipe.mp4"
    os.mkfifo(fifo)
    frames = shutil.copytree(base.demo, tmp_path / "frames")
    last = sorted(frames.iterdir())[-1]
    last.unlink()
    os.mkfifo(last)
    task = tmp_path / "w" / "task.yaml"
    shutil.copytree(base.task.parent, task.parent)
    task.write_text(base.task.read_text().replace("objects/red", str(fifo), 1))
    task_fifo = tmp_path / "task_pipe.yaml"
    os.mkfifo(task_fifo)
    red = str(base.root / "w" / "objects" / "red")
    train = ["-q", "train", "--negative", red, "-o", str(tmp_path / "d.pt"), "--positive"]
    cases = [
        ([*train, str(fifo)], f"video '{fifo}' is a pipe"),
        ([*train, str(frames)], f"frame '{last}' is a pipe"),
        ([*train, "/dev/zero"], "video '/dev/zero' is a character device"),
        (["-q", "extract", str(task_fifo)], "task file"),
        (["-q", "extract", str(tmp_path)], "is a folder"),
        (["-q", "extract", str(task)], "'objects.red' video"),
        (["-q", "detect", str(fifo), str(base.video)], "detector file"),
        (["-q", "reward", str(fifo), str(base.video)], "reward spec"),
    ]
    code = (
        "import json, sys\n"
        "from lfd_nemo.cli import main\n"
        "for argv in json.loads(sys.argv[1]):\n"
        "    print(main(argv), flush=True)\n"
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    argv = json.dumps([c for c, _ in cases])
    run = subprocess.run(
        [sys.executable, "-c", code, argv], capture_output=True, text=True, env=env, timeout=120
    )
    assert run.stdout.split() == ["2"] * len(cases), run.stderr[-2000:]
    said = run.stderr.strip().splitlines()
    assert len(said) == len(cases) and "Traceback" not in run.stderr, said
    for line, (_, part) in zip(said, cases, strict=True):
        assert part in line and "not a file" in line, (part, line)


def test_dead_symbolic_links_as_inputs_are_named_not_called_missing(base, tmp_path, capsys):
    """A link to a missing file, or a loop of links, given as a video, a frame, a task, a
    task's video, a detector or a spec: exit 2, one line naming the link and what is wrong
    with it (it used to say "not found" of a path that ``ls`` lists)."""
    dangling = tmp_path / "moved.mp4"
    dangling.symlink_to(tmp_path / "nowhere.mp4")
    loop_a, loop_b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    loop_a.symlink_to(loop_b)
    loop_b.symlink_to(loop_a)
    frames = shutil.copytree(base.demo, tmp_path / "frames")
    last = sorted(frames.iterdir())[-1]
    last.unlink()
    last.symlink_to(tmp_path / "gone.png")
    task = tmp_path / "w" / "task.yaml"
    shutil.copytree(base.task.parent, task.parent)
    task.write_text(base.task.read_text().replace("objects/red", str(dangling), 1))
    red = str(base.root / "w" / "objects" / "red")
    train = ["-q", "train", "--negative", red, "-o", str(tmp_path / "d.pt"), "--positive"]
    cases = [
        ([*train, str(dangling)], f"video '{dangling}' is a symbolic link that leads to"),
        ([*train, str(frames)], f"frame '{last}' is a symbolic link that leads to"),
        (["-q", "extract", str(loop_a)], f"task file '{loop_a}' goes round a loop"),
        (["-q", "extract", str(task)], "'objects.red' video"),
        (["-q", "detect", str(loop_a), str(base.video)], "detector file"),
        (["-q", "reward", str(dangling), str(base.video)], "reward spec"),
    ]
    for argv, part in cases:
        assert main(argv) == 2, argv
        out, err = capsys.readouterr()
        line = err.strip()
        assert len(line.splitlines()) == 1 and "Traceback" not in err, err
        assert part in line and "not found" not in line, (part, line)
        assert "symbolic link" in line, line


def test_csv_to_a_closed_stdout_is_refused_and_dash_is_stdout(base, tmp_path, monkeypatch):
    """``>&-`` (no stdout at all): exit 2, one line, before any work (it was an
    AttributeError traceback); ``-o -`` writes the rows to stdout, not to a file named -."""
    for argv in (
        ["-q", "detect", str(base.red), str(base.demo)],
        ["-q", "reward", str(base.spec), str(base.demo)],
    ):
        run = subprocess.run(
            [sys.executable, "-m", "lfd_nemo.cli", *argv],
            capture_output=False,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=lambda: os.close(1),
            timeout=120,
        )
        err = run.stderr.strip()
        assert run.returncode == 2 and len(err.splitlines()) == 1, run.stderr[-2000:]
        assert "standard output is closed" in err and "-o FILE.csv" in err, err
    monkeypatch.chdir(tmp_path)
    run = subprocess.run(
        [sys.executable, "-m", "lfd_nemo.cli", "-q", "detect", str(base.red), str(base.demo)]
        + ["-o", "-"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0 and run.stdout.startswith("frame,x,y,"), run.stderr[-2000:]
    assert not (tmp_path / "-").exists()


def test_unreadable_inputs_name_the_errno_and_wrong_files_say_what_they_are(
    base, tmp_path, capsys, monkeypatch
):
    """A video, a frame or a detector that cannot be opened (EACCES): one line naming it
    and the errno, with "check its permissions" (OpenCV called it undecodable, after a WARN
    line of its own; torch "not a readable detector: retrain it"). A detector's .json or an
    exported .onnx given as the detector: said so. Root reads every file, so there the
    refusal is simulated at the one place that opens them; elsewhere a real chmod 000."""
    import lfd_nemo.fileio as fileio

    video = shutil.copy(base.video, tmp_path / "v.mp4")
    frames = shutil.copytree(base.demo, tmp_path / "frames")
    frame = sorted(frames.iterdir())[-1]
    det = shutil.copy(base.red, tmp_path / "red.pt")
    shutil.copy(base.red.with_suffix(".json"), tmp_path / "red.json")
    locked = [Path(video), frame, Path(det)]
    if os.geteuid() == 0:
        real_open = open

        def refusing_open(path, *args, **kwargs):
            if Path(path) in locked:
                raise PermissionError(errno.EACCES, "Permission denied", str(path))
            return real_open(path, *args, **kwargs)

        monkeypatch.setattr(fileio, "open", refusing_open, raising=False)
    else:
        for f in locked:
            os.chmod(f, 0)
    cases = [
        (["-q", "detect", str(base.red), str(video)], f"video '{video}' cannot be read"),
        (["-q", "detect", str(base.red), str(frames)], f"frame '{frame}' cannot be read"),
        (["-q", "detect", str(det), str(base.video)], f"detector file '{det}' cannot be read"),
    ]
    for argv, part in cases:
        assert main(argv) == 2, argv
        out, err = capsys.readouterr()
        assert out == "" and len(err.strip().splitlines()) == 1, err
        assert part in err and "(EACCES)" in err and "check its permissions" in err, err
    onnx = tmp_path / "red.onnx"
    onnx.write_bytes(b"not read")
    for given, part in (
        (base.red.with_suffix(".json"), "is a detector's metadata: give its weights"),
        (onnx, "is an exported ONNX graph, not a detector"),
    ):
        assert main(["-q", "detect", str(given), str(base.video)]) == 2
        _, err = capsys.readouterr()
        assert part in err and len(err.strip().splitlines()) == 1, err


def test_an_output_that_is_a_link_or_read_only_is_refused_not_replaced(
    base, tmp_path, capsys, monkeypatch
):
    """``-o link.csv`` where link.csv -> target.csv: exit 2 naming the link, before any
    work (the rename replaced the link with a file and left the target old; writing through
    it would split a detector's .pt from its .json). A file that cannot be written (read-only:
    simulated, as root writes any file) is refused with its errno, not replaced; an input
    among the outputs is still said to be an input first."""
    import lfd_nemo.fileio as fileio

    target = tmp_path / "target.csv"
    target.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to("target.csv")
    train_link = tmp_path / "latest.pt"
    train_link.symlink_to("models/v3.pt")
    red = str(base.root / "w" / "objects" / "red")
    for argv, named in (
        (["-q", "detect", str(base.red), str(base.demo), "-o", str(link)], link),
        (["-q", "train", "--positive", red, "--negative", red, "-o", str(train_link)], train_link),
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"'{named}' is a symbolic link" in err, err
    assert link.is_symlink() and target.read_text() == "old\n" and not temp_files(tmp_path)

    keep = tmp_path / "keep.csv"
    keep.write_text("precious\n")

    def read_only(p):
        raise PermissionError(errno.EACCES, "Permission denied", str(p))

    monkeypatch.setattr(fileio, "_open_for_writing", read_only)
    assert main(["-q", "detect", str(base.red), str(base.demo), "-o", str(keep)]) == 2
    err = capsys.readouterr().err.strip()
    assert f"cannot write output '{keep}': Permission denied (EACCES); make it writable" in err
    assert keep.read_text() == "precious\n" and len(err.splitlines()) == 1
    video = shutil.copy(base.video, tmp_path / "v.mp4")
    assert main(["-q", "detect", str(base.red), str(video), "-o", str(video)]) == 2
    assert "is also an input" in capsys.readouterr().err


def test_reward_on_an_undecodable_video_writes_no_csv_header(base, tmp_path, capsys):
    """The video is opened before the header: stdout stays empty, not a lone header line."""
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00garbage" * 500)
    assert main(["-q", "reward", str(base.spec), str(bad)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "bad.mp4' cannot be decoded" in err


def test_read_only_cache_with_everything_cached_still_works(base, tmp_path):
    """Own case: a shared read-only cache that has every detector is only read."""
    with tmpfs(tmp_path / "ro", "4m") as ro:
        shutil.copytree(base.cache, ro / "cache")
        make_readonly(ro)
        before = tree_hashes(ro)
        args = ["-q", "extract", str(base.task), "--out", str(tmp_path / "out")]
        assert main([*args, "--cache-dir", str(ro / "cache")]) == 0
        assert tree_hashes(ro) == before
        assert (tmp_path / "out" / "goal.json").is_file()


# --- class 6: what must be accepted -----------------------------------------------------------


def test_yaml_1_2_floats_and_literal_paths_are_accepted(base, tmp_path):
    """`lr: 1e-3` is a number; an existing path with glob characters is used as written."""
    w = shutil.copytree(base.task.parent, tmp_path / "w")
    shutil.copytree(w / "demos" / "demo_01", w / "demos" / "take[1]")
    text = task_yaml(detector="{lr: 1e-3, noise_std: 2E-5, beta: +1e1}").replace(
        "[demos/demo_*]", "['demos/take[1]', 'demos/demo_0?']"
    )
    (w / "task.yaml").write_text(text)
    task = TaskConfig.load(w / "task.yaml")
    cfg = task.train_config()
    assert (cfg.lr, cfg.noise_std, cfg.beta) == (0.001, 2e-5, 10.0)
    assert [p.name for p in task.demonstrations] == ["take[1]", "demo_01", "demo_02"]
    assert TaskConfig.load(w / "task.yaml").detector["lr"] == 0.001
