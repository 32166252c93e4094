"""Tests of the real-clip labelling rule (benchmarks/real_clip.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks import real_clip as rc
from lfd_nemo.errors import InputError

h, w = 27, 48  # working resolution of the synthetic clips (scale 4 -> 192 x 108 original)
ORIGINAL = (w * 4, h * 4)


def _room(n: int, visits: list[tuple[int, int]], seed: int = 0) -> np.ndarray:
    """A static noisy room; during each visit a 'person' (8 x 6 dark rectangle) walks right."""
    rng = np.random.default_rng(seed)
    wall = rng.integers(150, 200, (h, w, 3)).astype(np.int16)
    frames = []
    for t in range(n):
        f = wall + rng.integers(-4, 5, (h, w, 3))
        for a, b in visits:
            if a <= t < b:
                x0 = 5 + (t - a) // 2
                f[10:18, x0 : x0 + 6] = [20, 40, 200]  # saturated colour: not a shadow
        frames.append(np.clip(f, 0, 255).astype(np.uint8))
    return np.stack(frames)


CFG = rc.RealClipConfig(background_frames=10, min_run=3, guard=2, test_every=2, test_offset=1)


def test_synthetic_room_is_labelled_empty_then_present_at_the_right_place() -> None:
    visits = [(15, 35), (45, 65), (75, 95)]
    labels = rc.label_frames(_room(110, visits), ORIGINAL, CFG)
    assert labels.empty[:15].all() and not labels.present[:15].any()
    assert labels.visitors == visits
    assert labels.test_visitors == [1]
    t = 20  # person at working columns 7..12, rows 10..17 -> centre (9.5, 13.5)
    expected = [(9.5 + 0.5) * 4 - 0.5, (13.5 + 0.5) * 4 - 0.5]
    np.testing.assert_allclose(labels.xy[t], expected, atol=0.01)
    np.testing.assert_allclose(labels.box[t], [28, 40, 51, 71])
    assert np.isnan(labels.xy[~labels.present]).all()
    assert rc.inside_box(labels.xy[labels.present], labels.box[labels.present]).all()


def test_split_is_disjoint_and_keeps_test_visitors_whole() -> None:
    visits = [(15, 35), (45, 65), (75, 95)]
    labels = rc.label_frames(_room(110, visits), ORIGINAL, CFG)
    pos, neg, test = labels.split()
    assert not set(pos) & set(test) and not set(neg) & set(test) and not set(pos) & set(neg)
    assert labels.present[pos].all() and labels.empty[neg].all()
    # test = visitor 1 (45..65) and the gap after it (65..75), minus the guard frames
    assert set(test) == set(range(47, 63)) | set(range(67, 73))
    # no training frame is within `guard` frames of a label change
    assert not set(pos) & {13, 14, 15, 16, 33, 34, 35, 36}


def test_a_shadow_alone_is_not_a_person() -> None:
    frames = _room(40, [])
    frames[20:] = frames[20:].copy()
    frames[20:, 5:20, 10:30] = (frames[20:, 5:20, 10:30] * 0.6).astype(np.uint8)  # darker floor
    labels = rc.label_frames(frames, ORIGINAL, CFG)
    assert not labels.present.any()
    assert labels.empty[:20].all() and not labels.empty[20:].any()  # ambiguous, not empty


def test_ground_truth_export_round_trips_through_the_baselines_loader(tmp_path: Path) -> None:
    from benchmarks.baselines import load_ground_truth

    visits = [(15, 35), (45, 65), (75, 95)]
    labels = rc.label_frames(_room(110, visits), ORIGINAL, CFG)
    path = rc.write_ground_truth(labels, tmp_path / "gt.json")
    gt = load_ground_truth(path)
    person = gt.objects["person"]
    _, _, test = labels.split()
    assert set(np.flatnonzero(person.visible)) == set(test) & set(np.flatnonzero(labels.present))
    assert gt.segments == [(45, 65)]
    assert (gt.width, gt.height) == ORIGINAL
    assert json.loads(path.read_text())["train_frames"][0] not in set(test)


def test_too_short_clip_and_bad_config_raise_input_error() -> None:
    with pytest.raises(InputError, match="background_frames"):
        rc.label_frames(_room(5, []), ORIGINAL, CFG)
    with pytest.raises(InputError, match="present_area"):
        rc.RealClipConfig(present_area=1.5)
    with pytest.raises(InputError, match="not found"):
        rc.label_clip("/nonexistent/clip.mp4")


@pytest.mark.skipif(not rc.REAL_CLIP.is_file(), reason="real clip not in ../shared/real_videos/")
def test_real_clip_labels() -> None:
    labels = rc.label_clip()
    assert labels.num_frames == 1394
    assert labels.empty[:40].all()  # the empty room at the start
    assert labels.empty[-20:].all()  # and at the end
    assert len(labels.visitors) == 6  # one person at a time, six visits
    pos, neg, test = labels.split()
    assert len(pos) > 400 and len(neg) > 100 and labels.present[test].sum() > 300
    # a person is tall: boxes of present frames are taller than wide most of the time
    b = labels.box[labels.present]
    assert np.median((b[:, 3] - b[:, 1]) / (b[:, 2] - b[:, 0])) > 1.0


def test_label_clip_from_a_video_file_and_contact_sheet(tmp_path: Path) -> None:
    import cv2

    frames = _room(60, [(15, 35), (40, 55)])
    big = np.stack([cv2.resize(f, ORIGINAL, interpolation=cv2.INTER_NEAREST) for f in frames])
    video = tmp_path / "room.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, ORIGINAL)
    for f in big:
        writer.write(f)
    writer.release()
    labels = rc.label_clip(video, CFG)
    assert labels.visitors == [(15, 35), (40, 55)]
    assert (labels.width, labels.height) == ORIGINAL
    det = np.full((60, 2), np.nan)
    det[20:30] = labels.xy[20:30]
    sheet = rc.contact_sheet(labels, tmp_path / "sheet.png", clip=video, count=8, detections=det)
    image = cv2.imread(str(sheet))
    assert image.shape == (2 * 162, 4 * 288, 3)  # 8 tiles of 288 x 162

    def blue(img):  # NEMO's dots: pure blue (BGR)
        return int(((img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] < 60)).sum())

    assert blue(image) > 0
    # where the detector says absent, its estimate is not drawn
    absent = rc.contact_sheet(
        labels,
        tmp_path / "absent.png",
        clip=video,
        count=8,
        detections=det,
        present=np.zeros(60, bool),
    )
    assert blue(cv2.imread(str(absent))) == 0
