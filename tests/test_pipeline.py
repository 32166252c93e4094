"""extract() and the extract/reward CLI on a tiny synthetic world with a tiny training budget.

These tests check the pipeline's mechanics (outputs, cache, failures, exit codes), not the
detectors' accuracy: a 6-step detector is not accurate. To make the outcome deterministic
where it matters, some tests rewrite a cached detector's presence threshold (its JSON
metadata) so that it reports the object present everywhere (or nowhere).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import write_frame_folder

from lfd_nemo.cli import main
from lfd_nemo.config import TaskConfig
from lfd_nemo.detector import Detector
from lfd_nemo.errors import InputError
from lfd_nemo.pipeline import (
    ExtractError,
    ExtractProgress,
    default_cache_dir,
    extract,
    fingerprint,
    summary_table,
)
from lfd_nemo.spec import GoalSpec, RewardSpec
from lfd_nemo.viz import recorded_entities, recorded_views

H, W = 48, 64
TINY = {
    "height": 24,
    "depth": 1,
    "channels": 4,
    "steps": 4,
    "restarts": 1,
    "d_min": 3,
    "d_max": 6,
    "val_every": 2,
    "precision": "fp32",
}
COLORS = {"red": (220, 40, 40), "blue": (40, 60, 220)}


def _frames(n: int, positions: dict[str, np.ndarray], seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    bg = (120 + rng.integers(0, 40, (H, W, 1))).repeat(3, axis=2).astype(np.uint8)
    out = np.repeat(bg[None], n, axis=0)
    for name, xy in positions.items():
        for i in range(n):
            x, y = np.round(xy[i]).astype(int)
            out[i, max(0, y - 3) : y + 3, max(0, x - 3) : x + 3] = COLORS[name]
    return out


def make_world(root: Path, short_blue: bool = False) -> Path:
    """Object videos, a hand-only video and two demos (red moves to the top left); the task."""
    t = np.arange(24)
    path = np.stack([32 + 20 * np.sin(t / 4.0), 24 + 14 * np.cos(t / 5.0)], 1)
    write_frame_folder(root / "objects" / "red", _frames(24, {"red": path}))
    blue_n = 4 if short_blue else 24
    write_frame_folder(root / "objects" / "blue", _frames(blue_n, {"blue": path[::-1][:blue_n]}))
    write_frame_folder(root / "objects" / "hand", _frames(12, {}, seed=1))
    for d, start in enumerate([(50.0, 38.0), (44.0, 30.0)]):
        k = np.minimum(np.arange(10) / 6.0, 1.0)[:, None]
        red = np.array(start) + k * (np.array([10.0, 8.0]) - np.array(start))
        blue = np.tile([20.0 + d, 36.0], (10, 1))
        write_frame_folder(
            root / "demos" / f"demo_{d + 1:02d}", _frames(10, {"red": red, "blue": blue})
        )
    task = {
        "name": "red_top_left",
        "objects": {"red": "objects/red", "blue": "objects/blue"},
        "negatives": ["objects/hand"],
        "demonstrations": ["demos/demo_*"],
        "detector": TINY,
    }
    p = root / "task.yaml"
    p.write_text(json.dumps(task))  # JSON is YAML
    return p


def set_thresholds(cache: Path, value: float) -> None:
    """Rewrite every cached detector's presence threshold (see the module docstring)."""
    for meta in (cache / "detectors").glob("*.json"):
        d = json.loads(meta.read_text())
        d["threshold"] = value
        meta.write_text(json.dumps(d))


def run(task, out, cache, **kw):
    try:
        return extract(task, out, cache_dir=cache, **kw)
    except ExtractError as err:  # tiny detectors may miss an object everywhere
        return err.result


class Recorder(ExtractProgress):
    def __init__(self) -> None:
        self.events: list[tuple] = []

    def object_start(self, name, index, total, cached):
        self.events.append(("start", name, cached))

    def train_step(self, name, step, total, losses):
        self.events.append(("step", name))

    def object_done(self, name, status, seconds):
        self.events.append(("done", name, status))


def test_fingerprint_depends_on_contents_and_config_not_order():
    a = fingerprint("p", ["n1", "n2"], {"steps": 5})
    assert a == fingerprint("p", ["n2", "n1"], {"steps": 5})
    assert a != fingerprint("p", ["n1", "n2"], {"steps": 6})
    assert a != fingerprint("q", ["n1", "n2"], {"steps": 5})
    assert a != fingerprint("p", ["n1"], {"steps": 5})
    assert len(a) == 64


def test_default_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("LFD_NEMO_CACHE", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("LFD_NEMO_CACHE")
    assert default_cache_dir() == Path.home() / ".cache" / "lfd-nemo"


def test_extract_outputs_cache_and_retrain(tmp_path):
    task = TaskConfig.load(make_world(tmp_path / "w"))
    out, cache = tmp_path / "out", tmp_path / "cache"
    rec = Recorder()
    first = run(task, out, cache, progress=rec)
    assert sorted(first.trained) == ["blue", "red"] and first.cached == []
    assert ("start", "red", False) in rec.events and ("step", "red") in rec.events
    cached = sorted((cache / "detectors").glob("*.pt"))
    assert len(cached) == 2
    for name in ("red", "blue"):
        assert (out / "detectors" / f"{name}.pt").is_file()
        meta = json.loads((out / "detectors" / f"{name}.json").read_text())
        assert meta["name"] == name and len(meta["fingerprint"]) == 64
        assert (cache / "detectors" / f"{meta['fingerprint']}.pt").is_file()

    # Second run: nothing to train; with always-present detectors the run succeeds.
    set_thresholds(cache, -1e9)
    stamps = {p: p.stat().st_mtime_ns for p in cached}
    rec = Recorder()
    second = extract(task, out, cache_dir=cache, progress=rec)
    assert second.trained == [] and sorted(second.cached) == ["blue", "red"]
    assert not any(e[0] == "step" for e in rec.events)
    assert {p: p.stat().st_mtime_ns for p in cached} == stamps

    goal = GoalSpec.load(out / "goal.json")
    assert goal == second.goal
    assert list(goal.objects) == ["red", "blue"] and goal.frame_size.width == W
    for o in goal.objects.values():
        assert len(o.demos) == 2 and o.goal is not None and o.demos[0].last.frame == 9
        assert o.relevant == (o.motion_px >= 10.0)
    reward = RewardSpec.load(out / "reward.json")
    assert [t.object for t in reward.terms] == goal.relevant_objects
    assert all((out / reward.detectors[t.object]).is_file() for t in reward.terms)
    entities = recorded_entities(out / "recording.rrd")
    red = "/goal/image/red/mean" if goal.objects["red"].relevant else "/goal/image/red/where"
    assert red in entities and "/demos/demo_01/last/image/heatmaps/red" in entities
    panels = {
        v["origin"] for v in recorded_views(out / "recording.rrd") if v["kind"] == "TimeSeries"
    }
    assert panels == {"training/red", "training/blue"}
    summary = (out / "summary.md").read_text()
    assert "| red " in summary and "| blue " in summary
    assert summary_table(goal) in summary

    third = run(task, out, cache, retrain=True)
    assert sorted(third.trained) == ["blue", "red"]


def test_tta_from_the_task_file_reaches_the_detectors(tmp_path):
    """`detector: {tta: true}`: the detectors extract writes read out with tta (and
    `RewardFunction.from_spec` loads them with `Detector.load`, which keeps it)."""
    world = make_world(tmp_path / "w")
    task = json.loads(world.read_text())
    task["detector"] = {**TINY, "tta": True}
    world.write_text(json.dumps(task))
    out, cache = tmp_path / "out", tmp_path / "cache"
    run(TaskConfig.load(world), out, cache)
    set_thresholds(cache, -1e9)
    result = extract(TaskConfig.load(world), out, cache_dir=cache)
    assert sorted(result.cached) == ["blue", "red"]
    for name in ("red", "blue"):  # the copies in the output folder
        assert Detector.load(result.paths[f"detector:{name}"]).tta


def test_spawn_opens_the_viewer_or_says_how_without_a_display(tmp_path, monkeypatch, caplog):
    import lfd_nemo.viz

    world = make_world(tmp_path / "w")
    out, cache = tmp_path / "out", tmp_path / "cache"
    args = ["-q", "extract", str(world), "--out", str(out), "--cache-dir", str(cache)]
    main(args)  # trains
    set_thresholds(cache, -1e9)
    opened: list[list[str]] = []
    monkeypatch.setattr(lfd_nemo.viz.subprocess, "Popen", lambda cmd: opened.append(cmd))
    for key in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setattr(lfd_nemo.viz.sys, "platform", "linux")
    caplog.clear()
    assert main([*args, "--spawn"]) == 0  # the outputs are written all the same
    said = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    # once before the training, once with the way to open the file instead of winit's error
    assert any("no display" in m and "written, not opened" in m for m in said), said
    rrd = str(out / "recording.rrd")
    assert any(f"rerun --serve-web {rrd}" in m for m in said), said
    assert opened == [] and (out / "recording.rrd").is_file()

    monkeypatch.setenv("DISPLAY", ":0")
    caplog.clear()
    assert main([*args, "--spawn"]) == 0
    assert opened == [[sys.executable, "-m", "rerun", rrd]]
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


def test_cli_extract_and_reward(tmp_path, capsys, caplog):
    world = make_world(tmp_path / "w")
    out, cache = tmp_path / "out", tmp_path / "cache"
    args = ["-q", "extract", str(world), "--out", str(out), "--cache-dir", str(cache)]
    main(args)  # trains (exit code depends on what 4-step detectors see)
    set_thresholds(cache, -1e9)
    capsys.readouterr()
    assert main(args) == 0
    table = capsys.readouterr().out
    assert "red" in table and "relevant" in table

    csv = tmp_path / "r.csv"
    demo = tmp_path / "w" / "demos" / "demo_01"
    for meta in (out / "detectors").glob("*.json"):  # as if every one failed its self-check
        meta.write_text(json.dumps(json.loads(meta.read_text()) | {"agreement": 0.3}))
    caplog.set_level(logging.WARNING)
    caplog.clear()
    assert main(["reward", str(out / "reward.json"), str(demo), "-o", str(csv)]) == 0
    lines = csv.read_text().splitlines()
    relevant = GoalSpec.load(out / "goal.json").relevant_objects
    assert lines[0] == ",".join(["frame", "reward", *[f"term_{k}" for k in relevant], "success"])
    assert len(lines) == 11
    values = [float(x) for x in lines[1].split(",")[1:-1]]
    assert all(0.0 <= v <= 1.0 for v in values)
    warned = [r.getMessage() for r in caplog.records if "self-check failed" in r.getMessage()]
    assert relevant and len(warned) == len(relevant), warned  # one per detector of the reward
    assert all(str(out / "detectors") in w and "30 %" in w for w in warned), warned

    # Never detected: outputs written with null locations, one line, exit 2.
    set_thresholds(cache, 1e9)
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "never detected" in err and "'red'" in err
    goal = GoalSpec.load(out / "goal.json")
    assert goal.objects["red"].goal is None and goal.objects["red"].demos[0].last.xy is None
    assert "never detected" in (out / "summary.md").read_text()


def test_objects_found_at_one_end_only_are_an_error_after_the_outputs(
    tmp_path, capsys, monkeypatch
):
    """Every demo ends with its objects unseen (as if the hand still covered them): no motion
    is known, so nothing was learned: exit 2 with one line naming them and the fix, not
    exit 0 with a warning that the reward is 0; the outputs are written."""
    import lfd_nemo.goals as goals

    world = make_world(tmp_path / "w")
    out, cache = tmp_path / "out", tmp_path / "cache"
    args = ["-q", "extract", str(world), "--out", str(out), "--cache-dir", str(cache)]
    main(args)  # trains
    set_thresholds(cache, -1e9)  # present wherever they are looked for ...
    locate_end = goals.locate_end

    def unseen_at_the_end(detect, frames, indices, end, at_end=None):
        if end == "first":
            return locate_end(detect, frames, indices, end, at_end)

        def absent(f):  # ... but at the last end
            d = detect(f)
            return type(d)(xy=d.xy, confidence=d.confidence, present=0 * d.present, box=d.box)

        return locate_end(absent, frames, indices, end)

    monkeypatch.setattr(goals, "locate_end", unseen_at_the_end)
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err  # no "reward is 0 everywhere" warning before it
    assert "'red', 'blue'" in err and "motion unknown" in err and "tasks/README.md" in err, err
    assert "--retrain" not in err  # retraining on the same videos gives the same detector
    goal = GoalSpec.load(out / "goal.json")
    assert goal.objects["red"].motion_px is None and goal.objects["red"].start is not None
    assert goal.relevant_objects == []


def test_a_detector_that_failed_its_self_check_is_named_beside_its_locations(tmp_path):
    """A detector whose best draw still disagrees with motion: the summary and goal.json
    say so on its row (its locations may be the background's); the others have no note."""
    task = TaskConfig.load(make_world(tmp_path / "w"))
    out, cache = tmp_path / "out", tmp_path / "cache"
    run(task, out, cache)
    set_thresholds(cache, -1e9)
    for meta in (cache / "detectors").glob("*.json"):
        d = json.loads(meta.read_text())
        if d["name"] == "red":
            d["agreement"], d["draws"] = 0.42, [{"seed": 0, "agreement": 0.3}] * 3
        else:
            d["agreement"] = 0.95
        meta.write_text(json.dumps(d))
    result = extract(task, out, cache_dir=cache)
    assert result.trained == []  # the cached detectors, not retrained
    goal = GoalSpec.load(out / "goal.json")
    (note,) = [n for n in goal.objects["red"].notes if "self-check" in n]
    assert "42 %" in note and "kept draw of 3" in note and "tasks/README.md" in note, note
    assert not any("self-check" in n for n in goal.objects["blue"].notes)
    (row,) = [r for r in (out / "summary.md").read_text().splitlines() if r.startswith("| red ")]
    assert "self-check failed" in row


def test_one_failed_object_keeps_the_others(tmp_path, caplog):
    caplog.set_level(logging.INFO)
    task = TaskConfig.load(make_world(tmp_path / "w", short_blue=True))
    cache = tmp_path / "cache"
    rec = Recorder()
    with pytest.raises(InputError) as err:
        extract(task, tmp_path / "out", cache_dir=cache, progress=rec)
    # said before anything trained, not only in the end's summary
    said = [r for r in caplog.records if "'blue'" in r.getMessage() and r.levelname == "ERROR"]
    assert len(said) == 1, [r.getMessage() for r in said]  # once, before the final summary
    assert "cannot be trained" in said[0].getMessage() and "frames" in said[0].getMessage()
    trained = [i for i, r in enumerate(caplog.records) if "trained in" in r.getMessage()]
    assert trained and caplog.records.index(said[0]) < trained[0]
    msg = str(err.value)
    assert "1 of 2 detectors failed" in msg and "blue:" in msg and "(red)" in msg
    assert "\n" not in msg
    assert ("done", "blue", "failed") in rec.events and ("done", "red", "trained") in rec.events
    assert len(list((cache / "detectors").glob("*.pt"))) == 1  # red is kept
    assert not (tmp_path / "out" / "goal.json").exists()


def _blue_only(root: Path, name: str, frames: int) -> Path:
    """`make_world`'s task with its blue object alone, blue's video `frames` long."""
    world = make_world(root, short_blue=True)  # 4 frames
    for extra in sorted((root / "objects" / "blue").iterdir())[frames:]:
        extra.unlink()
    task = json.loads(world.read_text())
    task.update(name=name, objects={"blue": task["objects"]["blue"]})
    world.write_text(json.dumps(task))
    return world


def test_nothing_to_train_but_a_failed_object_is_one_line(tmp_path, capsys, caplog):
    """With no other detector to train, the planning's reason is said once, by the error;
    a later task's reason, which that error does not name, is said before it."""
    one = _blue_only(tmp_path / "a", "a", 4)
    args = ["-q", "extract", "--cache-dir", str(tmp_path / "cache")]
    assert main([*args, str(one), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "1 of 1 detectors failed" in err and "4 frames" in err
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert main([*args, str(one), str(_blue_only(tmp_path / "b", "b", 3))]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "a/objects/blue' has 4 frames" in err, err
    said = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(said) == 1 and "has 3 frames" in said[0], said  # b's, which no error names


def _cut_off_demo(world: Path) -> Path:
    """`make_world`'s task, demo_02 an AVI cut off: it decodes fewer frames than it declares."""
    import cv2

    from lfd_nemo.video import read_video

    make_world(world)
    frames = read_video(world / "demos" / "demo_02").frames
    whole = world / "whole.avi"
    writer = cv2.VideoWriter(str(whole), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
    for f in frames:
        writer.write(f[:, :, ::-1])
    writer.release()
    cut = world / "demos" / "demo_02.avi"
    data = whole.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 5])
    task = json.loads((world / "task.yaml").read_text())
    task["demonstrations"] = ["demos/demo_01", "demos/demo_02.avi"]
    (world / "task.yaml").write_text(json.dumps(task))
    return world / "task.yaml"


def test_demos_are_read_before_training_and_once(tmp_path, caplog, monkeypatch):
    """A cut-off demonstration is said before any detector trains, not after the training;
    the ends read then are the ones the goal uses (each demo decoded once), unless they are
    over the memory budget; with every detector cached, once too."""
    import lfd_nemo.pipeline as pipeline
    import lfd_nemo.video as video

    caplog.set_level(logging.INFO)
    task = TaskConfig.load(_cut_off_demo(tmp_path / "w"))
    calls: list[str] = []
    read_ends = video.read_ends

    def counted(path, window):
        calls.append(Path(path).name)
        return read_ends(path, window)

    monkeypatch.setattr(video, "read_ends", counted)
    cache = tmp_path / "cache"
    run(task, tmp_path / "out", cache)
    said = [r.getMessage() for r in caplog.records]
    cut = [i for i, m in enumerate(said) if "may be cut off" in m and "demo_02.avi" in m]
    trained = [i for i, m in enumerate(said) if "trained in" in m]
    assert len(cut) == 1 and trained and cut[0] < trained[0], said
    assert sorted(calls) == ["demo_01", "demo_02.avi"]  # read once, before training

    calls.clear()
    run(task, tmp_path / "out", cache)  # all cached: read once, by the goal stage
    assert sorted(calls) == ["demo_01", "demo_02.avi"]

    calls.clear()
    monkeypatch.setattr(pipeline, "EARLY_ENDS_BYTES", 0)
    run(task, tmp_path / "out2", cache, retrain=True)  # over the budget: checked, read again
    assert sorted(calls) == ["demo_01", "demo_01", "demo_02.avi", "demo_02.avi"]


def _other_camera(folder: Path, size: tuple[int, int]) -> None:
    """Rewrite a frame folder's frames at ``(width, height)`` `size` (another camera's)."""
    import cv2

    for f in sorted(folder.iterdir()):
        cv2.imwrite(str(f), cv2.resize(cv2.imread(str(f)), size, interpolation=cv2.INTER_AREA))


def test_a_negative_of_another_camera_is_refused_before_training(tmp_path, capsys):
    """A negative of another aspect ratio than the positive (another camera, or turned)
    would reach the network squashed: both detectors that it is a negative of are refused
    before either trains, in one line. A row more (97 for 96, as an encoder's 1088 for 1080)
    is the same camera."""
    world = make_world(tmp_path / "w")
    _other_camera(tmp_path / "w" / "objects" / "hand", (H, W))  # turned: 48x64 for 64x48
    cache = tmp_path / "cache"
    assert main(["-q", "extract", str(world), "--cache-dir", str(cache)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "2 of 2 detectors failed" in err, err
    assert "objects/hand' is 48x64" in err and "is 64x48 (another aspect ratio" in err, err
    assert not list((cache / "detectors").glob("*.pt"))

    _other_camera(tmp_path / "w" / "objects" / "hand", (2 * W, 2 * H + 1))  # within 2 %
    task = TaskConfig.load(world)
    assert run(task, tmp_path / "out", cache).trained == ["red", "blue"]


def test_a_task_file_given_twice_and_a_video_given_as_the_detector_are_named(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    task = make_world(tmp_path / "w")
    cache = tmp_path / "cache"
    assert main(["-q", "extract", str(task), str(task), "--cache-dir", str(cache)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"lfd-nemo: error: task file '{task}' is given twice: give it once", err
    assert not cache.exists()
    demo = next((tmp_path / "w" / "demos").iterdir())
    assert main(["-q", "detect", str(demo), str(demo)]) == 2  # a frame folder
    err = capsys.readouterr().err.strip()
    assert "is a folder, not a detector" in err and "the detector comes first" in err, err


def test_a_training_that_cannot_fit_in_memory_is_refused_before_any_trains(
    tmp_path, capsys, monkeypatch
):
    import lfd_nemo.train_config as tc

    monkeypatch.setattr(tc, "available_memory", lambda: int(1e8))
    cache = tmp_path / "cache"
    assert main(["-q", "extract", str(make_world(tmp_path / "w")), "--cache-dir", str(cache)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "2 of 2 detectors failed" in err, err
    assert "needs about 0.4 GiB of memory, more than the 0.1 GiB available" in err, err
    assert not list(cache.rglob("*.pt"))


def test_demonstrations_of_another_camera_are_warned_of_once(tmp_path, caplog, monkeypatch):
    """Demonstrations of another aspect ratio than the object videos are warned of once per
    run: before training when anything trains (the ends read then or, over the memory
    budget, read again), by the goal stage when everything is cached."""
    import lfd_nemo.pipeline as pipeline

    world = make_world(tmp_path / "w")
    for demo in (tmp_path / "w" / "demos").iterdir():
        _other_camera(demo, (W, W))
    task, cache = TaskConfig.load(world), tmp_path / "cache"

    def warnings() -> list[str]:
        said = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
        caplog.clear()
        return [m for m in said if "another aspect ratio" in m]

    caplog.set_level(logging.INFO)
    run(task, tmp_path / "out", cache)
    (said,) = warnings()
    assert "demonstrations are 64x64 but the videos of 'red' 64x48, 'blue' 64x48" in said, said
    run(task, tmp_path / "out", cache)  # all cached
    assert len(warnings()) == 1
    monkeypatch.setattr(pipeline, "EARLY_ENDS_BYTES", 0)
    run(task, tmp_path / "out", cache, retrain=True)
    assert len(warnings()) == 1
    make_world(tmp_path / "same")  # the demos of the objects' camera: nothing said
    run(TaskConfig.load(tmp_path / "same" / "task.yaml"), tmp_path / "out2", cache)
    assert warnings() == []


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["extract", "nope.yaml"], "task file 'nope.yaml' not found"),
        (["reward", "nope.json", "v.mp4"], "reward spec 'nope.json' not found"),
    ],
)
def test_cli_bad_input_exit_2(args, message, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_cli_bad_demo_video_exit_2(tmp_path, capsys):
    world = make_world(tmp_path / "w")
    (tmp_path / "w" / "demos" / "demo_09.mp4").write_bytes(b"garbage")
    task = json.loads(world.read_text())
    task["demonstrations"] = ["demos/demo_01", "demos/demo_09.mp4"]
    world.write_text(json.dumps(task))
    assert main(["extract", str(world), "--cache-dir", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "demo_09.mp4' cannot be decoded" in err
    assert not (tmp_path / "c").exists()  # failed before any training


def test_summary_table_rows():
    from test_spec import make_goal

    table = summary_table(make_goal())
    lines = table.splitlines()
    assert lines[0].startswith("| object ") and "relevant" in lines[0] and "notes" in lines[0]
    assert lines[1].startswith("|---")
    cow = next(line for line in lines if line.startswith("| cow "))
    assert "| yes " in cow and "83.4" in cow and "(160.0, 40.1)" in cow and "(6.0, 3.0)" in cow
    assert "not detected in frame 119" in cow
    ghost = next(line for line in lines if line.startswith("| ghost "))
    assert "| no " in ghost and "never detected" in ghost


def test_planner_example_prints_plan(tmp_path, capsys):
    from test_spec import make_goal

    from examples.plan_from_goal import main as plan_main

    make_goal().save(tmp_path / "goal.json")
    assert plan_main([str(tmp_path / "goal.json")]) == 0
    out = capsys.readouterr().out
    step = "1. pick cow at (100.2, 150.5) [mean start of the demos] -> place at (160.0, 40.1)"
    assert step in out
    assert "Leave in place: ghost" in out
    assert plan_main([str(tmp_path / "nope.json")]) == 2


@pytest.mark.parametrize("time_budget", [None, 600.0])
def test_ctrl_c_keeps_finished_detectors(tmp_path, time_budget):
    task = TaskConfig.load(make_world(tmp_path / "w"))
    if time_budget is not None:  # a budget stop is finished; a Ctrl-C under a budget is not
        task = dataclasses.replace(task, detector={**task.detector, "time_budget": time_budget})
    cache = tmp_path / "cache"

    class StopInSecond(ExtractProgress):
        def train_step(self, name, step, total, losses):
            if name == "blue" and step == 3:
                raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        extract(task, tmp_path / "out", cache_dir=cache, progress=StopInSecond())
    metas = [json.loads(p.read_text()) for p in (cache / "detectors").glob("*.json")]
    assert [m["name"] for m in metas] == ["red"]  # the interrupted one is not cached
    again = run(task, tmp_path / "out", cache)
    assert again.cached == ["red"] and again.trained == ["blue"]


def test_summary_table_names_the_goal_frame():
    from test_spec import make_goal

    from lfd_nemo.spec import GoalStats

    goal = make_goal()
    cow = goal.objects["cow"]
    offset = GoalStats((50.25, -4.5), (2.0, 1.0), ((4.0, 0.0), (0.0, 1.0)), (6.0, 3.0))
    rel = dataclasses.replace(cow, relative_to="ghost", relative_goal=offset)
    table = summary_table(dataclasses.replace(goal, objects={**goal.objects, "cow": rel}))
    lines = table.splitlines()
    assert "| frame " in lines[0]
    row = next(line for line in lines if line.startswith("| cow "))
    assert "| ghost (offset) |" in row and "(50.2, -4.5)" in row and "(160.0, 40.1)" not in row
    row = next(line for line in summary_table(goal).splitlines() if line.startswith("| cow "))
    assert "| image " in row and "(160.0, 40.1)" in row
