from __future__ import annotations

import numpy as np
import pytest

from lfd_nemo.errors import InputError
from lfd_nemo.video import (
    Video,
    clear_cache,
    file_digest,
    frame_count,
    read_ends,
    read_frames,
    read_video,
    require_frames,
    resize_frames,
    video_size,
)


@pytest.fixture(params=["file", "folder"])
def positive(request, synthetic_clip):
    return synthetic_clip.positive if request.param == "file" else synthetic_clip.positive_dir


def test_read_video_shape_and_metadata(positive, synthetic_clip):
    v = read_video(positive)
    assert isinstance(v, Video)
    assert v.frames.dtype == np.uint8
    assert v.frames.shape == (240, 96, 128, 3)
    assert v.original_size == synthetic_clip.size == (128, 96)
    assert len(v) == 240 and v.size == (96, 128)


def test_frames_are_rgb(positive, synthetic_clip):
    # the square's checker cells are red (230, 40, 40) or yellow (250, 220, 30): R >> B
    v = read_video(positive)
    x, y = np.round(synthetic_clip.xy[0]).astype(int)
    patch = v.frames[0, y - 3 : y + 4, x - 3 : x + 4].reshape(-1, 3).astype(int)
    assert (patch[:, 0] - patch[:, 2]).mean() > 100


@pytest.mark.parametrize("size", [(48, 64), (30, 50), (96, 128)])
def test_read_video_resized(positive, size):
    v = read_video(positive, size)
    assert v.frames.shape == (240, *size, 3)
    assert v.original_size == (128, 96)


def test_decoded_once_per_process(synthetic_clip):
    clear_cache()
    a = read_video(synthetic_clip.positive, (48, 64))
    b = read_video(str(synthetic_clip.positive), (48, 64))
    assert a is b
    assert read_video(synthetic_clip.positive) is not a


def test_read_frames_match_read_video(positive):
    v = read_video(positive)
    got = read_frames(positive, [0, 5, -1])
    np.testing.assert_array_equal(got, v.frames[[0, 5, 239]])


def test_frame_count_and_size(positive):
    assert frame_count(positive) == 240
    assert video_size(positive) == (128, 96)


def test_file_digest(synthetic_clip, tmp_path):
    a = file_digest(synthetic_clip.positive)
    assert a == file_digest(synthetic_clip.positive) and len(a) == 64
    assert a != file_digest(synthetic_clip.negative)
    copy = tmp_path / "copy.mp4"
    copy.write_bytes(synthetic_clip.positive.read_bytes())
    assert file_digest(copy) == a
    assert file_digest(synthetic_clip.positive_dir) != file_digest(synthetic_clip.negative_dir)


def test_resize_frames_identity_and_shape():
    f = np.zeros((3, 10, 20, 3), np.uint8)
    assert resize_frames(f, (10, 20)) is f
    assert resize_frames(f, (5, 10)).shape == (3, 5, 10, 3)


def test_missing_video(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_video(tmp_path / "nope.mp4")


def test_undecodable_video(tmp_path):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"this is not a video" * 100)
    with pytest.raises(InputError, match="decoded"):
        read_video(bad)
    with pytest.raises(InputError, match="decoded"):
        frame_count(bad)


def test_a_file_name_that_is_not_utf8_is_an_input_error(synthetic_clip, tmp_path):
    """OpenCV segfaults on such a name (a surrogate in the str): every reader refuses it first.

    Run in a child interpreter, so that a crash fails this test instead of the whole suite.
    """
    import os
    import shutil
    import subprocess
    import sys

    folder = tmp_path / os.fsdecode(b"fr\xe9mes")  # a frame folder whose name is not UTF-8
    shutil.copytree(synthetic_clip.positive_dir, folder)
    video = tmp_path / os.fsdecode(b"d\xe9mo.mp4")
    shutil.copy(synthetic_clip.positive, video)
    code = (
        "import os, sys\n"
        "from lfd_nemo.errors import InputError\n"
        "from lfd_nemo.video import frame_count, iter_video, read_ends, read_frames, read_video\n"
        "from lfd_nemo.video import video_size\n"
        "for name in sys.argv[1:]:\n"
        "    path = os.fsdecode(os.fsencode(name))\n"
        "    readers = [read_video, lambda p: next(iter_video(p)), lambda p: read_ends(p, 2),\n"
        "               lambda p: read_frames(p, [0]), video_size]\n"
        "    if not os.path.isdir(path):  # a folder's frames are counted, not opened\n"
        "        readers.append(frame_count)\n"
        "    for read in readers:\n"
        "        try:\n"
        "            read(path)\n"
        "        except InputError as err:\n"
        "            assert 'not valid UTF-8' in str(err), err\n"
        "        else:\n"
        "            raise SystemExit(f'no error for {name!r}')\n"
        "print('ok')\n"
    )
    env = {**os.environ, "PYTHONFAULTHANDLER": "1"}
    args = [sys.executable, "-c", code, os.fsencode(video), os.fsencode(folder)]
    run = subprocess.run(args, capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr[-2000:]


def test_unpadded_frame_numbers_are_read_in_numeric_order(tmp_path):
    """``ffmpeg -i x.mp4 frame_%d.png`` names frames 1, 2, ..., 12: frame_10 comes after
    frame_9, not after frame_1 (the last frame was frame_9, so a goal came out wrong)."""
    import cv2

    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(1, 13):  # frame i is grey level 20 i
        cv2.imwrite(str(folder / f"frame_{i}.png"), np.full((8, 8, 3), 20 * i, np.uint8))
    levels = read_video(folder).frames[:, 0, 0, 0]
    assert levels.tolist() == [20 * i for i in range(1, 13)]
    ends = read_ends(folder, 1)
    assert ends.first[0, 0, 0, 0] == 20 and ends.last[0, 0, 0, 0] == 240


def test_zero_padded_frame_folders_keep_their_order_and_fingerprint(tmp_path):
    """Sorting numbers by value changes nothing for zero-padded names: the frames come in
    plain name order and `file_digest` (the detector cache key) is the plain-sorted one."""
    import hashlib

    import cv2

    folder = tmp_path / "frames"
    folder.mkdir()
    for i in (0, 9, 10, 99, 100, 101):
        cv2.imwrite(str(folder / f"{i:06d}.png"), np.full((4, 4, 3), i, np.uint8))
    plain = sorted(folder.iterdir())
    h = hashlib.sha256()
    for f in plain:
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    assert file_digest(folder) == h.hexdigest()
    assert read_video(folder).frames[:, 0, 0, 0].tolist() == [0, 9, 10, 99, 100, 101]


def test_hidden_files_in_a_frame_folder_are_not_frames(tmp_path):
    """macOS copies a ``._name`` of metadata beside each image: it was read as a broken frame."""
    import cv2

    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"frame_{i}.png"), np.full((4, 4, 3), 10 * i, np.uint8))
        (folder / f"._frame_{i}.png").write_bytes(b"\x00\x05\x16\x07 AppleDouble")
    digest = file_digest(folder)
    assert read_video(folder).frames[:, 0, 0, 0].tolist() == [0, 10, 20]
    for f in folder.glob("._*"):
        f.unlink()
    assert file_digest(folder) == digest  # the detector cache key ignores them too


def test_two_frames_numbered_alike_are_named_not_interleaved(tmp_path):
    """``img1.png`` and ``img01.png`` (two exports in one folder) used to both count as frame 1,
    the two sequences read interleaved without a word."""
    import cv2

    folder = tmp_path / "frames"
    folder.mkdir()
    for name in ("img1.png", "img2.png", "img01.png"):
        cv2.imwrite(str(folder / name), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(InputError, match=r"numbered alike, 'img01.png' and 'img1.png'"):
        read_video(folder)
    with pytest.raises(InputError, match="keep one naming"):
        file_digest(folder)  # so extract's planning says it before anything trains
    (folder / "img01.png").unlink()
    assert read_video(folder).frames.shape[0] == 2


def test_empty_folder(tmp_path):
    with pytest.raises(InputError, match=r"no \.jpg/\.png frames"):
        read_video(tmp_path)


def test_read_frames_out_of_range(synthetic_clip):
    with pytest.raises(InputError, match="out of range"):
        read_frames(synthetic_clip.positive, [240])


def test_require_frames_message(synthetic_clip):
    v = read_video(synthetic_clip.positive, (24, 32))
    require_frames(v, 240)
    with pytest.raises(InputError, match="has 240 frames but at least 241 are needed") as e:
        require_frames(v, 241, "positive video")
    assert "\n" not in str(e.value)


def test_a_cut_off_video_is_warned_about(tmp_path, caplog):
    """An AVI cut at 40 % decodes 15 of the 40 frames its header declares: said, not silent
    (a demonstration's "last" frame would otherwise be frame 14 without a word)."""
    import cv2

    whole, cut = tmp_path / "whole.avi", tmp_path / "cut.avi"
    writer = cv2.VideoWriter(str(whole), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    rng = np.random.default_rng(0)
    for _ in range(40):
        writer.write(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    writer.release()
    data = whole.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 5])
    from lfd_nemo.video import read_ends

    assert frame_count(whole) == 40 and read_ends(whole, 2).num_frames == 40
    assert not [r for r in caplog.records if r.levelname == "WARNING"]
    n = frame_count(cut)
    assert 0 < n < 40 and read_ends(cut, 2).num_frames == n
    said = [r.getMessage() for r in caplog.records if "may be cut off" in r.getMessage()]
    assert len(said) == 2 and f"decodes {n} of the 40 frames" in said[0], said
