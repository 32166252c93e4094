"""LeRobot datasets as demonstrations (issue 16): the reader, the task file, extract's demo ends.

The fixtures are LeRobot datasets written by `benchmarks.lerobot_fixtures` as LeRobot's own
code writes them (huggingface/lerobot ``src/lerobot/datasets/``): layout **v3.0** (every
episode of a camera in one concatenated mp4, ``meta/episodes/chunk-000/file-000.parquet``
with ``videos/<camera>/from_timestamp``/``to_timestamp``) and layout **v2.1** (one mp4 per
episode, ``meta/episodes.jsonl``), each with AV1 (libsvtav1, LeRobot's default) and h264.
Their frames are the demo world's renders, ``demos/cow_top/demo_0[1-3].mp4``, so every
episode is checked against the mp4 it came from and its ground truth (``demo_0k.json``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from benchmarks import lerobot_fixtures as lf
from lfd_nemo.config import TaskConfig
from lfd_nemo.demos import read_demo_ends
from lfd_nemo.errors import InputError
from lfd_nemo.lerobot import LeRobotDataset, iter_episode, read_episode_ends
from lfd_nemo.video import read_video

pytest.importorskip("av")

ROOT = Path(__file__).resolve().parents[1]
DEMOS = sorted((ROOT / "demos" / "cow_top").glob("demo_0[1-3].mp4"))
CAMERA = "observation.images.top"
LAYOUTS = [("v3.0", "libsvtav1"), ("v3.0", "libx264"), ("v2.1", "libsvtav1"), ("v2.1", "libx264")]
MAX_MEAN_ABS_ERR = 6.0  # grey levels: the re-encoding's loss (measured 2-3 at crf 30)


@pytest.fixture(scope="session")
def datasets(tmp_path_factory) -> dict[tuple[str, str], Path]:
    """(version, codec) -> a LeRobot dataset of the three cow_top demos."""
    if len(DEMOS) < 3:
        pytest.skip("bundled demos not rendered (lfd-nemo render-demos)")
    base = tmp_path_factory.mktemp("lerobot")
    out = {}
    for version, codec in LAYOUTS:
        write = lf.write_v30 if version == "v3.0" else lf.write_v21
        root = base / f"{version}_{codec}"
        out[(version, codec)] = write(root, [lf.mp4_frames(p) for p in DEMOS], CAMERA, vcodec=codec)
    return out


@pytest.fixture(scope="module")
def mp4s() -> list[np.ndarray]:
    return [read_video(p).frames for p in DEMOS]


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda v: "-".join(v))
def test_episodes_are_the_demos_frame_for_frame(datasets, mp4s, layout):
    ds = LeRobotDataset.open(datasets[layout])
    assert ds.version == layout[0] and ds.cameras == [CAMERA] and ds.fps == 15
    eps = ds.episodes(CAMERA)
    assert [e.index for e in eps] == [0, 1, 2]
    starts = np.cumsum([0] + [len(m) for m in mp4s[:-1]])
    assert [e.dataset_from_index for e in eps] == list(starts)
    for ep, ref, demo in zip(eps, mp4s, DEMOS, strict=True):
        gt = json.loads(demo.with_suffix(".json").read_text())
        assert ep.length == len(ref) == gt["num_frames"]
        frames = np.concatenate(list(iter_episode(ep, ds.fps, chunk=16)))
        assert frames.shape == ref.shape
        err = np.abs(frames.astype(np.int16) - ref).mean(axis=(1, 2, 3))  # (N,)
        assert err.max() < MAX_MEAN_ABS_ERR, (ep.index, err.max())
        assert_no_time_shift(frames, ref)


def assert_no_time_shift(frames: np.ndarray, ref: np.ndarray) -> None:
    """Where the scene moves, decoded frame i is nearest to mp4 frame i (not i - 1 or i + 1).

    Compared on the pixels that change between neighbours (> 40 grey levels), where the
    motion, not the codec's noise, decides.
    """
    ref16 = ref.astype(np.int16)
    step = np.abs(np.diff(ref16, axis=0)).max(axis=-1) > 40  # (N-1, H, W): i -> i+1 changed
    checked = 0
    for i in range(len(ref)):
        for j in (i - 1, i + 1):  # the neighbour, on the pixels that differ from it
            if not 0 <= j < len(ref) or step[min(i, j)].sum() < 200:
                continue
            mask = step[min(i, j)]
            f = frames[i].astype(np.int16)[mask]
            mine, other = np.abs(f - ref16[i][mask]).mean(), np.abs(f - ref16[j][mask]).mean()
            assert mine < other, (i, j, mine, other)
            checked += 1
    assert checked > 10  # the hand moves in every demo


@pytest.mark.parametrize("layout", [LAYOUTS[0], LAYOUTS[3]], ids=lambda v: "-".join(v))
def test_episode_ends_match_the_stream(datasets, layout):
    ds = LeRobotDataset.open(datasets[layout])
    for ep in ds.episodes(CAMERA):
        frames = np.concatenate(list(iter_episode(ep, ds.fps)))
        ends = read_episode_ends(ep, ds.fps, window=15)
        assert ends.num_frames == ep.length and ends.original_size == (320, 240)
        np.testing.assert_array_equal(ends.first, frames[:15])
        np.testing.assert_array_equal(ends.last, frames[::-1][:15])


def _task(tmp_path: Path, demonstrations) -> Path:
    objects = {"cow": str(ROOT / "demos" / "objects" / "cow.mp4")}
    p = tmp_path / "task.yaml"
    p.write_text(
        yaml.safe_dump({"name": "t", "objects": objects, "demonstrations": demonstrations})
    )
    return p


def test_task_file_reads_a_dataset_beside_videos(datasets, tmp_path):
    root = datasets[("v3.0", "libsvtav1")]
    entry = {"lerobot": str(root), "camera": CAMERA, "episodes": [2, 0]}
    task = TaskConfig.load(_task(tmp_path, [str(DEMOS[1]), entry]))
    assert task.demonstrations == [DEMOS[1]]
    assert len(task.datasets) == 1 and task.datasets[0].episodes == [2, 0]
    demos, size = read_demo_ends(task.demonstrations, datasets=task.datasets)
    assert (size.width, size.height) == (320, 240) and len(demos) == 3
    assert demos[0].episode is None
    assert [d.episode.episode_index for d in demos[1:]] == [2, 0]
    assert demos[1].video.endswith("episode_000002")
    # the episode's first frame is demo_03's first frame, re-encoded
    ref = read_video(DEMOS[2]).frames
    assert np.abs(demos[1].first_frames[0].astype(np.int16) - ref[0]).mean() < MAX_MEAN_ABS_ERR
    assert demos[1].last_indices[0] == len(ref) - 1


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ({"lerobot": "DS", "camera": CAMERA, "fps": 3}, "unknown key 'fps'"),
        ({"lerobot": "DS"}, "needs 'camera'"),
        ({"lerobot": "DS", "camera": CAMERA, "episodes": []}, "non-empty list"),
        ({"lerobot": "DS", "camera": CAMERA, "episodes": [0, 0]}, "twice"),
        ({"lerobot": "DS", "camera": CAMERA, "episodes": [-1]}, "integers >= 0"),
        ({"lerobot": "DS", "camera": "observation.images.wrist"}, "cameras are " + CAMERA),
        ({"lerobot": "DS", "camera": CAMERA, "episodes": [7]}, "has no episode 7"),
        ({"lerobot": "nowhere", "camera": CAMERA}, "not found"),
    ],
)
def test_bad_lerobot_entries_name_the_problem(datasets, tmp_path, entry, message):
    entry = {k: (str(datasets[("v2.1", "libx264")]) if v == "DS" else v) for k, v in entry.items()}
    with pytest.raises(InputError, match=message) as err:
        TaskConfig.load(_task(tmp_path, [entry]))
    assert "demonstrations[0]" in str(err.value)


def test_not_a_dataset_and_unknown_version(tmp_path):
    (tmp_path / "ds" / "meta").mkdir(parents=True)
    with pytest.raises(InputError, match="not a LeRobot dataset"):
        LeRobotDataset.open(tmp_path / "ds")
    (tmp_path / "ds" / "meta" / "info.json").write_text(json.dumps({"codebase_version": "v1.6"}))
    with pytest.raises(InputError, match="codebase_version 'v1.6'.*v2.1 and v3.0"):
        LeRobotDataset.open(tmp_path / "ds")


def test_episode_metadata_without_a_column_is_one_line(datasets, tmp_path):
    """pyarrow's error goes on with the file's whole schema; the message keeps its first line."""
    import shutil

    import pyarrow.parquet as pq

    root = shutil.copytree(datasets[("v3.0", "libsvtav1")], tmp_path / "ds")
    meta = next((root / "meta" / "episodes").rglob("*.parquet"))
    pq.write_table(pq.read_table(meta).drop_columns(["length"]), meta)
    with pytest.raises(InputError, match="cannot be read as episode metadata") as err:
        LeRobotDataset.open(root).episodes(CAMERA)
    assert "\n" not in str(err.value) and "length" in str(err.value)


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_undecodable_video_is_an_error_not_an_empty_demo(datasets, tmp_path, damage):
    import shutil

    root = shutil.copytree(datasets[("v3.0", "libsvtav1")], tmp_path / "ds")
    video = next((root / "videos").rglob("*.mp4"))
    data = video.read_bytes()
    video.write_bytes(b"\x00" * 4096 if damage == "garbage" else data[: len(data) // 3])
    ds = LeRobotDataset.open(root)
    with pytest.raises(InputError, match="cannot be|gives \\d+ frames"):
        for ep in ds.episodes(CAMERA):
            for _ in iter_episode(ep, ds.fps):
                pass
    if damage == "garbage":  # caught when the task file is read, before any training
        with pytest.raises(InputError, match="demonstrations\\[0\\]"):
            TaskConfig.load(_task(tmp_path, [{"lerobot": str(root), "camera": CAMERA}]))


def test_cli_extract_exit_2_on_undecodable_dataset(datasets, tmp_path, capsys):
    import shutil

    from lfd_nemo.cli import main

    root = shutil.copytree(datasets[("v2.1", "libsvtav1")], tmp_path / "ds")
    for v in (root / "videos").rglob("*.mp4"):
        v.write_bytes(b"not a video")
    task = _task(tmp_path, [{"lerobot": str(root), "camera": CAMERA}])
    assert main(["-q", "extract", str(task), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "demonstrations[0]" in err[0] and "Traceback" not in err[0]


def test_without_pyav_the_error_says_what_to_install(datasets, tmp_path, monkeypatch, capsys):
    import sys

    from lfd_nemo.cli import main

    monkeypatch.setitem(sys.modules, "av", None)  # `import av` fails as if not installed
    root = datasets[("v3.0", "libsvtav1")]
    with pytest.raises(InputError, match=r"pip install 'lfd-nemo\[lerobot\]'"):
        TaskConfig.load(_task(tmp_path, [{"lerobot": str(root), "camera": CAMERA}]))
    task = _task(tmp_path, [{"lerobot": str(root), "camera": CAMERA}])
    assert main(["-q", "extract", str(task), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "lfd-nemo[lerobot]" in err[0]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        # label stopped with a numpy traceback (length 0) or "negative dimensions" (-3)
        (lambda rows: rows[0].update(length=0), "episode 0 has length 0"),
        (lambda rows: rows[1].update(length=-3), "episode 1 has length -3"),
        # label wrote one of them and dropped the other's frames, exit 0
        (lambda rows: rows[1].update(episode_index=0), "episode 0 is listed twice"),
        (lambda rows: rows[2].update(episode_index=-1), "episode -1 has a negative index"),
    ],
)
def test_episode_metadata_that_would_lose_frames_is_refused(datasets, tmp_path, edit, message):
    import json
    import shutil

    root = shutil.copytree(datasets[("v2.1", "libsvtav1")], tmp_path / "ds")
    meta = root / "meta" / "episodes.jsonl"
    rows = [json.loads(line) for line in meta.read_text().splitlines()]
    edit(rows)
    meta.write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(InputError, match=message) as err:
        LeRobotDataset.open(root).episodes(CAMERA)
    assert "\n" not in str(err.value) and "meta/ folder" in str(err.value)


@pytest.mark.parametrize("layout", [LAYOUTS[0], LAYOUTS[2]], ids=lambda v: "-".join(v))
@pytest.mark.parametrize("factor", [0.5, 0.9, 1.2, 2.0])  # 0.9, 1.2: a drift over the frames
def test_video_of_another_rate_than_the_metadata_is_refused(datasets, tmp_path, layout, factor):
    """Frame i is read at from_timestamp + i / fps: with info.json's fps half the video's,
    every episode after the first began with the previous one's last frame, exit 0."""
    import json
    import shutil

    root = shutil.copytree(datasets[layout], tmp_path / "ds")
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["fps"] = info["fps"] * factor
    info_path.write_text(json.dumps(info))
    ds = LeRobotDataset.open(root)
    ep = ds.episodes(CAMERA)[1]
    for read in (lambda: list(iter_episode(ep, ds.fps)), lambda: read_episode_ends(ep, ds.fps, 5)):
        with pytest.raises(InputError, match="s apart as meta/info.json's fps .* disagree") as err:
            read()
        assert "\n" not in str(err.value)


@pytest.mark.parametrize("fps", [float("nan"), float("inf"), 0, -10, True, "10"])
def test_an_fps_that_is_not_a_rate_is_refused(datasets, tmp_path, fps):
    """NaN passed the `fps <= 0` test, and labels were read at the wrong frames."""
    import json
    import shutil

    root = shutil.copytree(datasets[LAYOUTS[0]], tmp_path / "ds")
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["fps"] = fps
    info_path.write_text(json.dumps(info))  # NaN and Infinity as Python's json writes them
    with pytest.raises(InputError, match=r"'fps' \(a finite number > 0\)"):
        LeRobotDataset.open(root)


def test_a_dataset_listed_twice_is_refused(datasets, tmp_path):
    # its episodes counted twice in the goal's mean and spread
    entry = {"lerobot": str(datasets[("v2.1", "libx264")]), "camera": CAMERA}
    with pytest.raises(InputError, match="'demonstrations.1.' lists the LeRobot dataset") as err:
        TaskConfig.load(_task(tmp_path, [entry, {**entry, "episodes": [1]}]))
    assert "'demonstrations[0]' lists already" in str(err.value)
