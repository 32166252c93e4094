"""The bundled demo data: ground truth is well-formed, the videos decode and show what the
task needs, and `lfd-nemo render-demos` reproduces the committed ground truth exactly."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from lfd_nemo.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
DEMOS = ROOT / "demos"
W, H = 320, 240

GT_FILES = sorted(DEMOS.rglob("*.json"))
needs_demos = pytest.mark.skipif(not GT_FILES, reason="no rendered demos/ in this checkout")


def _load(rel: str) -> dict:
    path = DEMOS / rel
    if not path.exists():
        pytest.skip(f"{rel} not rendered")
    return json.loads(path.read_text())


def _xy(gt: dict, name: str) -> np.ndarray:
    return np.asarray(gt["objects"][name]["xy"], float)


def _in_frame(xy: np.ndarray) -> np.ndarray:
    return (xy[..., 0] >= 0) & (xy[..., 0] < W) & (xy[..., 1] >= 0) & (xy[..., 1] < H)


@needs_demos
@pytest.mark.parametrize("path", GT_FILES, ids=lambda p: str(p.relative_to(DEMOS)))
def test_ground_truth_is_well_formed(path: Path) -> None:
    gt = json.loads(path.read_text())
    assert gt["schema"] == "lfd-nemo/ground-truth/1"
    assert gt["video"] == path.with_suffix(".mp4").name
    assert gt["frame_size"] == {"width": W, "height": H}
    assert gt["fps"] == 15.0
    n = gt["num_frames"]
    assert n > 0
    for name, obj in gt["objects"].items():
        assert len(obj["xy"]) == len(obj["visible"]) == len(obj["visible_fraction"]) == n, name
        assert len(obj["box"]) == n, name
        frac = np.asarray(obj["visible_fraction"])
        assert ((frac >= 0) & (frac <= 1)).all(), name
        for vis, box, xy in zip(obj["visible"], obj["box"], obj["xy"], strict=True):
            if vis:  # visible: it has pixels, and its centre is in the frame
                assert box is not None
                assert 0 <= xy[0] < W and 0 <= xy[1] < H
            if box is not None:
                x0, y0, x1, y1 = box
                assert 0 <= x0 <= x1 < W and 0 <= y0 <= y1 < H


@needs_demos
@pytest.mark.parametrize("path", GT_FILES, ids=lambda p: str(p.relative_to(DEMOS)))
def test_video_decodes_with_opencv(path: Path) -> None:
    gt = json.loads(path.read_text())
    cap = cv2.VideoCapture(str(path.with_suffix(".mp4")))
    try:
        assert cap.isOpened()
        assert int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) == W
        assert int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) == H
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == gt["num_frames"]
        ok, frame = cap.read()
        assert ok and frame.shape == (H, W, 3)
    finally:
        cap.release()


@needs_demos
def test_demos_fit_the_size_budget() -> None:
    total = sum(p.stat().st_size for p in DEMOS.rglob("*") if p.is_file())
    assert total < 40e6


@needs_demos
def test_every_frame_of_a_demo_decodes() -> None:
    gt = _load("cow_top/demo_01.json")
    cap = cv2.VideoCapture(str(DEMOS / "cow_top/demo_01.mp4"))
    n = 0
    while True:
        ok, _ = cap.read()
        if not ok:
            break
        n += 1
    cap.release()
    assert n == gt["num_frames"]


@needs_demos
@pytest.mark.parametrize("name", ["cable", "cow", "cube", "marker", "phone"])
def test_object_videos_move_the_object_and_show_the_empty_hand(name: str) -> None:
    gt = _load(f"objects/{name}.json")
    assert list(gt["objects"]) == [name]
    assert 60 * 15 <= gt["num_frames"] <= 90 * 15
    obj = gt["objects"][name]
    speed = np.linalg.norm(np.diff(_xy(gt, name), axis=0), axis=1)  # px / frame
    assert (speed > 0.3).mean() > 0.3  # moving a good part of the time
    assert np.mean(obj["visible"]) > 0.8
    hand_in_view = _in_frame(np.asarray(gt["hand"]["xy"]))
    empty = hand_in_view & ~np.asarray(obj["held"])
    assert empty.mean() > 0.15  # the hand also appears without the object


@needs_demos
def test_hand_only_video_has_no_objects() -> None:
    gt = _load("objects/hand_only.json")
    assert gt["objects"] == {}
    assert _in_frame(np.asarray(gt["hand"]["xy"])).mean() > 0.6


def _demo_files(task: str) -> list[dict]:
    files = sorted((DEMOS / task).glob("demo_*.json"))
    if not files:
        pytest.skip(f"{task} demos not rendered")
    assert len(files) >= 6
    return [json.loads(p.read_text()) for p in files]


def _assert_clean_ends(gt: dict, last_fraction: float = 0.95) -> None:
    for name, obj in gt["objects"].items():
        # first and last frame: hand withdrawn, (almost) nothing covered
        assert obj["visible"][0] and obj["visible"][-1], name
        assert obj["visible_fraction"][0] > 0.95, name
        assert obj["visible_fraction"][-1] > last_fraction, name
    assert not _in_frame(np.asarray(gt["hand"]["xy"])[[0, -1]]).any()
    assert 6 * 15 <= gt["num_frames"] <= 16 * 15


@needs_demos
def test_cow_top_demos_move_only_the_cow_to_the_top_centre() -> None:
    demos = _demo_files("cow_top")
    finals = []
    starts = []
    for gt in demos:
        _assert_clean_ends(gt)
        for name in gt["objects"]:
            xy = _xy(gt, name)
            motion = np.linalg.norm(xy[-1] - xy[0])
            if name == "cow":
                assert motion > 40
                finals.append(xy[-1])
                starts.append(xy[0])
            else:
                assert motion < 1.0, name
    finals = np.asarray(finals)
    assert np.abs(finals[:, 0] - W / 2).max() < 12  # top centre
    assert finals[:, 1].max() < 80
    assert finals.std(axis=0).max() < 4  # a human's small spread
    assert np.asarray(starts).std(axis=0).min() > 15  # different random layouts


@needs_demos
def test_all_top_left_demos_move_everything_to_the_top_left() -> None:
    demos = _demo_files("all_top_left")
    for gt in demos:
        _assert_clean_ends(gt, last_fraction=0.85)  # arranged next to each other: may touch
        for name in gt["objects"]:
            xy = _xy(gt, name)
            assert np.linalg.norm(xy[-1] - xy[0]) > 20, name
            assert xy[-1][0] < W / 2 and xy[-1][1] < H / 2, name


@needs_demos
def test_cow_right_of_cube_demos_put_the_cow_next_to_the_cube_wherever_it_stands() -> None:
    demos = _demo_files("cow_right_of_cube")
    assert len(demos) >= 8
    cubes, offsets = [], []
    for gt in demos:
        # the tall cow put down in front of another object may hide a strip of it (demo_05:
        # the phone 84 % visible); the cow and the cube are always whole
        _assert_clean_ends(gt, last_fraction=0.8)
        for name in ("cow", "cube"):
            assert gt["objects"][name]["visible_fraction"][-1] > 0.95, name
        for name in gt["objects"]:
            xy = _xy(gt, name)
            motion = np.linalg.norm(xy[-1] - xy[0])
            assert motion > 40 if name == "cow" else motion < 1.0, name
        rel = gt["relation"]
        assert (rel["object"], rel["relative_to"]) == ("cow", "cube")
        cow, cube = _xy(gt, "cow")[-1], _xy(gt, "cube")[-1]
        np.testing.assert_allclose(rel["last_offset_px"], cow - cube, atol=0.002)
        np.testing.assert_allclose(rel["last_offset_m"], rel["offset_m"], atol=0.012)
        cubes.append(cube)
        offsets.append(cow - cube)
    assert np.asarray(cubes).std(axis=0).min() > 15  # the cube stands somewhere else each time
    assert np.asarray(offsets).std(axis=0).max() < 5  # ... and the cow right of it (px)
    assert (np.asarray(offsets)[:, 0] > 30).all()


@needs_demos
def test_rearrange_moves_every_object() -> None:
    gt = _load("test/rearrange.json")
    assert len(gt["objects"]) == 5
    for name, obj in gt["objects"].items():
        assert np.asarray(obj["held"]).any(), name
        assert 0.5 < np.mean(obj["visible"]) < 1.0, name  # sometimes occluded


def test_unknown_video_name_is_an_input_error() -> None:
    from lfd_nemo.sim.dataset import select_jobs

    with pytest.raises(InputError, match="no bundled video named 'cow_top/demo_99'"):
        select_jobs(["cow_top/demo_99"])
    assert [j.name for j in select_jobs(["cow_top/demo_02"])] == ["cow_top/demo_02"]
    assert len(select_jobs(["cow_top"])) >= 6


def _differences(fresh, committed, path: str = "") -> list[str]:
    """Where two ground-truth files differ by more than another CPU's rounding.

    MuJoCo's floating point differs in the last digits between CPUs (FMA, vector width): on
    an AMD EPYC against the Intel machine that wrote the files, one cow position of 126 moved
    by 0.001 px and two visible fractions by 0.0015. Structure, flags and strings must match
    exactly; numbers within 0.01 (px, fraction) and box edges within 1 px.
    """
    if isinstance(committed, dict):
        if not isinstance(fresh, dict) or fresh.keys() != committed.keys():
            return [f"{path}: keys"]
        return [d for k in committed for d in _differences(fresh[k], committed[k], f"{path}/{k}")]
    if isinstance(committed, list):
        if not isinstance(fresh, list) or len(fresh) != len(committed):
            return [f"{path}: length"]
        return [
            d
            for i, (f, c) in enumerate(zip(fresh, committed, strict=True))
            for d in _differences(f, c, f"{path}[{i}]")
        ]
    if isinstance(committed, bool) or not isinstance(committed, (int, float)):
        return [] if fresh == committed else [f"{path}: {fresh!r} != {committed!r}"]
    tolerance = 1 if "/box" in path else 0.01
    return [] if abs(fresh - committed) <= tolerance else [f"{path}: {fresh} != {committed}"]


def test_ground_truth_comparison_catches_real_changes() -> None:
    committed = {"cow": {"xy": [[1.0, 2.0]], "visible": [True], "box": [[1, 2, 3, 4]]}}
    assert not _differences(
        {"cow": {"xy": [[1.001, 2.0]], "visible": [True], "box": [[1, 2, 3, 5]]}}, committed
    )
    assert _differences(
        {"cow": {"xy": [[1.5, 2.0]], "visible": [True], "box": [[1, 2, 3, 4]]}}, committed
    )
    assert _differences(
        {"cow": {"xy": [[1.0, 2.0]], "visible": [False], "box": [[1, 2, 3, 4]]}}, committed
    )
    assert _differences(
        {"cow": {"xy": [[1.0, 2.0]], "visible": [True], "box": [[1, 2, 3, 7]]}}, committed
    )
    assert _differences({"cow": {"xy": [], "visible": [True], "box": [[1, 2, 3, 4]]}}, committed)


def _scripted(gt: dict) -> dict:
    """What the script decides alone: the hand's path, the objects and the frame count."""
    lengths = {k: {f: len(v) for f, v in o.items()} for k, o in gt["objects"].items()}
    return {**gt, "objects": lengths}


@needs_demos
@pytest.mark.parametrize(
    ("name", "physics"),
    [
        ("cow_top/demo_01", True),
        ("cow_right_of_cube/demo_01", True),
        pytest.param("all_top_left/demo_03", True, marks=pytest.mark.slow),
        # contact-rich physics: the objects fall into the bin and collide before the first
        # frame, and the last digits of a CPU's rounding grow through the collisions (on an
        # AMD EPYC against the Intel machine that wrote the file: the cup 67 px away at frame
        # 0, the ball 127 px later). Across CPUs only the scripted hand's path reproduces.
        pytest.param("bin/test/sweep", False, marks=pytest.mark.slow),
    ],
)
def test_render_demos_reproduces_the_committed_ground_truth(
    name: str, physics: bool, tmp_path: Path
) -> None:
    pytest.importorskip("mujoco")
    committed = _load(f"{name}.json")
    from lfd_nemo.cli import main

    rc = main(["-q", "render-demos", str(tmp_path), "--only", name, "--ground-truth-only"])
    assert rc == 0
    fresh = json.loads((tmp_path / f"{name}.json").read_text())
    if physics:
        assert not _differences(fresh, committed)
    else:
        assert not _differences(_scripted(fresh), _scripted(committed))
    assert not (tmp_path / f"{name}.mp4").exists()  # ground truth only


@pytest.mark.slow
def test_render_demos_writes_a_decodable_video(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    from lfd_nemo.cli import main

    assert main(["-q", "render-demos", str(tmp_path), "--only", "cow_top/demo_02"]) == 0
    gt = json.loads((tmp_path / "cow_top/demo_02.json").read_text())
    cap = cv2.VideoCapture(str(tmp_path / "cow_top/demo_02.mp4"))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    assert len(frames) == gt["num_frames"]
    # where the cow ends up, the last frame shows the cow and the first frame bare table
    x, y = (int(round(v)) for v in gt["objects"]["cow"]["xy"][-1])
    last = frames[-1][y - 1 : y + 2, x - 1 : x + 2].astype(int)
    first = frames[0][y - 1 : y + 2, x - 1 : x + 2].astype(int)
    assert np.abs(last - first).mean() > 40


@needs_demos
@pytest.mark.parametrize("name", ["ball", "bottle", "bowl", "cup", "big_bowl"])
def test_bin_object_videos_push_the_object_around(name: str) -> None:
    gt = _load(f"bin/objects/{name}.json")
    assert list(gt["objects"]) == [name]
    assert gt["scene"] == "bin"
    assert 60 * 15 <= gt["num_frames"] <= 95 * 15
    xy = _xy(gt, name)
    path_px = np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()
    assert path_px > 100  # pushed, not just sitting there
    vis = np.asarray(gt["objects"][name]["visible"])
    assert 0.5 < vis.mean() < 1.0  # occluded by the arm at times
    assert _in_frame(xy).all()  # never leaves the bin / the view


@needs_demos
def test_bin_test_video_has_all_objects() -> None:
    gt = _load("bin/test/sweep.json")
    assert sorted(gt["objects"]) == sorted(["ball", "bottle", "bowl", "cup", "big_bowl"])
    for name, obj in gt["objects"].items():
        assert _in_frame(_xy(gt, name)).all(), name
        assert np.mean(obj["visible"]) > 0.5, name


@needs_demos
@pytest.mark.parametrize(
    "rel", ["bin/objects/ball", "bin/objects/bowl", "bin/objects/big_bowl", "bin/test/sweep"]
)
def test_bin_objects_stay_inside_the_bin(rel: str) -> None:
    pytest.importorskip("mujoco")
    from lfd_nemo.sim.render import table_to_pixels
    from lfd_nemo.sim.scene import CAMERA_LOOKAT, CAMERA_POS, SceneSpec
    from lfd_nemo.sim.world import World

    gt = _load(f"{rel}.json")
    cam = gt["camera"]
    offset = np.concatenate(
        [np.subtract(cam["pos"], CAMERA_POS), np.subtract(cam["lookat"], CAMERA_LOOKAT)]
    )
    world = World(SceneSpec("bin", ()), camera_offset=offset)
    # the outer edge of the bin's walls: the near side on the table, the far side 8 cm up
    # (a tipped object leaning on the far wall has its centre higher than the wall's top)
    near = table_to_pixels(world, np.array([[-0.25, -0.16], [0.25, -0.16]]), z=0.0)
    far = table_to_pixels(world, np.array([[0.25, 0.24], [-0.25, 0.24]]), z=0.08)
    poly = np.concatenate([near, far]).astype(np.float32)
    for name in gt["objects"]:
        for x, y in _xy(gt, name):
            assert cv2.pointPolygonTest(poly, (float(x), float(y)), False) >= 0, name


def test_an_interrupted_render_keeps_the_previous_pair_and_no_temporary_file(tmp_path):
    pytest.importorskip("mujoco")
    from lfd_nemo.sim.dataset import render_video, select_jobs

    job = select_jobs(["cow_top/demo_02"])[0]
    mp4 = tmp_path / job.path
    mp4.parent.mkdir(parents=True)
    mp4.write_bytes(b"old video")
    mp4.with_suffix(".json").write_text("old truth")

    def stop(n: int) -> None:
        if n == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        render_video(job, tmp_path, on_frame=stop)
    assert sorted(p.name for p in mp4.parent.iterdir()) == ["demo_02.json", "demo_02.mp4"]
    assert mp4.read_bytes() == b"old video" and mp4.with_suffix(".json").read_text() == "old truth"
