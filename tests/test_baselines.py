"""Tests of benchmarks/baselines.py on a synthetic clip: a textured square over a textured floor."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from benchmarks import baselines as bl
from lfd_nemo.errors import InputError

H, W, SIDE, N = 96, 128, 16, 40


def _square_clip(n: int = N, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames (n, H, W, 3) uint8 of a square moving on a smooth path; its centres and boxes."""
    rng = np.random.default_rng(seed)
    floor = cv2.GaussianBlur(rng.integers(60, 200, (H, W, 3), dtype=np.uint8), (5, 5), 0)
    patch = rng.integers(0, 256, (SIDE, SIDE, 3), dtype=np.uint8)
    patch[:, :, 0] = 255  # strongly red, unlike the floor
    frames, xy, box = [], [], []
    for t in range(n):
        x0 = int(round(20 + 60 * t / (n - 1)))
        y0 = int(round(30 + 20 * np.sin(t / 8)))
        f = floor.copy()
        f[y0 : y0 + SIDE, x0 : x0 + SIDE] = patch
        frames.append(f)
        xy.append([x0 + (SIDE - 1) / 2, y0 + (SIDE - 1) / 2])
        box.append([x0, y0, x0 + SIDE - 1, y0 + SIDE - 1])
    return np.stack(frames), np.array(xy, float), np.array(box, float)


def _truth(xy: np.ndarray, box: np.ndarray, visible: np.ndarray | None = None) -> bl.ObjectTruth:
    vis = np.ones(len(xy), bool) if visible is None else visible
    return bl.ObjectTruth(xy=xy, visible=vis, box=box)


def test_available_baselines_lists_paper_methods_and_skips_with_reasons() -> None:
    specs, skipped = bl.available_baselines()
    names = [s.name for s in specs]
    assert names[:4] == ["TM_CCORR", "TM_CCORR_NORMED", "TM_CCOEFF_NORMED", "TM_SQDIFF"]
    assert "MIL" in names  # in every OpenCV build we support
    for dnn in ("DaSiamRPN", "Nano", "Vit"):
        assert "weights" in skipped[dnn]
    # every paper tracker is either runnable or skipped with a reason, never silently missing
    for name in ("MIL", "KCF", "TLD", "MedianFlow", "MOSSE", "Boosting", "CSRT"):
        assert (name in names) != (name in skipped)
    for s in specs:
        if s.kind == "tracker":
            assert s.factory is not None and s.factory() is not None


@pytest.mark.parametrize(
    ("box", "expected"),
    [
        ([10, 20, 29, 39], (10, 20, 20, 20)),  # inclusive bounds: 20 x 20 pixels
        ([10.4, 20.6, 12.2, 21.0], (10, 19, 4, 4)),  # rows 20-21 grown to MIN_BOX_SIDE
        ([0, 0, 1, 1], (0, 0, 4, 4)),  # at the corner: grown inwards
        ([126, 94, 127, 95], (124, 92, 4, 4)),  # at the far corner
        ([-5, -5, 200, 200], (0, 0, W, H)),  # clipped to the frame
    ],
)
def test_box_to_rect(box: list[float], expected: tuple[int, int, int, int]) -> None:
    assert bl.box_to_rect(np.array(box, float), W, H) == expected


@pytest.mark.parametrize("method", ["TM_CCORR_NORMED", "TM_CCOEFF_NORMED", "TM_SQDIFF"])
def test_template_matching_finds_the_square(method: str) -> None:
    frames, xy, box = _square_clip()
    rect = bl.box_to_rect(box[0], W, H)
    est = bl.template_match(frames, 0, rect, method)
    assert est.shape == (N, 2)
    np.testing.assert_allclose(est, xy, atol=1.0)


def test_tm_ccorr_is_biased_to_bright_regions() -> None:
    # unnormalised cross-correlation prefers a white wall to the template: why the paper
    # (and we) find it the worst score
    frames, xy, box = _square_clip()
    frames[:, :40, -40:] = 255
    est = bl.template_match(frames, 0, bl.box_to_rect(box[0], W, H), "TM_CCORR")
    assert np.linalg.norm(est[-1] - xy[-1]) > 20


def test_mil_tracker_follows_the_square() -> None:
    frames, xy, box = _square_clip()
    factory = dict((s.name, s.factory) for s in bl.available_baselines()[0])["MIL"]
    est, ok = bl.track(frames, 5, bl.box_to_rect(box[5], W, H), factory)
    assert np.isnan(est[:5]).all() and not ok[:5].any()
    assert ok[5] and np.allclose(est[5], xy[5])
    err = np.linalg.norm(est[6:] - xy[6:], axis=1)
    assert np.median(err) < 4.0, err


def test_run_baseline_offsets_to_the_true_point_and_reinitialises_per_segment() -> None:
    frames, xy, box = _square_clip()
    point = xy + [3.0, -2.0]  # the true point is not the box centre
    visible = np.ones(N, bool)
    visible[20:24] = False  # second segment starts invisible: init at frame 24
    truth = _truth(point, box, visible)
    segments = [(0, 15), (20, N)]
    spec = bl.BaselineSpec("TM_SQDIFF", "template")
    est, inits = bl.run_baseline(spec, [frames[a:b] for a, b in segments], truth, segments)
    assert inits == [0, 24]
    assert np.isnan(est[15:20]).all()
    np.testing.assert_allclose(est[:15], point[:15], atol=1.0)
    np.testing.assert_allclose(est[24:], point[24:], atol=1.0)


def _write_clip(tmp_path: Path, frames: np.ndarray, xy: np.ndarray, box: np.ndarray) -> tuple:
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 15, (W, H))
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()
    gt = tmp_path / "clip.json"
    gt.write_text(
        json.dumps(
            {
                "schema": bl.GT_SCHEMA,
                "video": video.name,
                "fps": 15.0,
                "frame_size": {"width": W, "height": H},
                "num_frames": len(frames),
                "objects": {
                    "square": {
                        "xy": xy.tolist(),
                        "visible": [True] * len(frames),
                        "visible_fraction": [1.0] * len(frames),
                        "box": box.tolist(),
                    }
                },
            }
        )
    )
    return video, gt


def test_cli_runs_every_baseline_and_writes_json(tmp_path: Path) -> None:
    frames, xy, box = _square_clip(n=20)
    video, gt = _write_clip(tmp_path, frames, xy, box)
    out = tmp_path / "pred.json"
    rc = bl.main([str(video), str(gt), "-o", str(out), "--methods", "TM_SQDIFF", "MIL"])
    assert rc == 0
    pred = json.loads(out.read_text())
    assert pred["schema"] == bl.PREDICTIONS_SCHEMA
    assert set(pred["methods"]) == {"TM_SQDIFF", "MIL"}
    est = bl.predictions_xy(pred, "TM_SQDIFF", "square")
    assert np.median(np.linalg.norm(est - xy, axis=1)) < 2.0  # MJPG is lossy, not exact


def test_cli_missing_video_exits_2_with_one_line(tmp_path: Path, capsys) -> None:
    frames, xy, box = _square_clip(n=5)
    _, gt = _write_clip(tmp_path, frames, xy, box)
    rc = bl.main([str(tmp_path / "nope.mp4"), str(gt), "-o", str(tmp_path / "o.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "nope.mp4" in err and "not found" in err and err.count("\n") == 1


def test_load_ground_truth_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not found"):
        bl.load_ground_truth(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema": "something/else"}))
    with pytest.raises(InputError, match="schema"):
        bl.load_ground_truth(bad)
    bad.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        bl.load_ground_truth(bad)


def test_load_ground_truth_reads_nulls_as_nan(tmp_path: Path) -> None:
    frames, xy, box = _square_clip(n=3)
    _, gt = _write_clip(tmp_path, frames, xy, box)
    data = json.loads(gt.read_text())
    data["objects"]["square"]["box"][1] = None
    data["objects"]["square"]["visible"][1] = False
    gt.write_text(json.dumps(data))
    truth = bl.load_ground_truth(gt)
    obj = truth.objects["square"]
    assert np.isnan(obj.box[1]).all() and not obj.visible[1]
    assert truth.segments == [(0, 3)] and truth.diagonal == pytest.approx(160.0)
    assert bl.first_visible_frame(obj, 1) == 2
