"""Motion masks: background, foreground, the object's part, the training targets."""

from __future__ import annotations

import numpy as np
import pytest

from lfd_nemo import motion as mo

TABLE = (150, 110, 80)


def _scene(n: int = 6, h: int = 20, w: int = 24) -> np.ndarray:
    rng = np.random.default_rng(0)
    base = np.empty((h, w, 3), np.float32)
    base[:] = TABLE
    frames = base + rng.normal(0, 2, (n, h, w, 3))
    return np.clip(frames, 0, 255).astype(np.uint8)


# ------------------------------------------------------------------------------ background


def test_background_prefers_negatives_of_the_same_view():
    pos = _scene()
    pos[:, 5:9, 5:9] = (20, 200, 20)  # the object never moves: it is in the positive's median
    neg = _scene()
    bg = mo.background(pos, [neg])
    assert np.abs(bg[6, 6] - TABLE).max() < 10  # the negatives' empty table


def test_background_ignores_negatives_of_another_view():
    pos = _scene()
    other = np.full_like(pos, 30)  # another camera: differs almost everywhere
    bg = mo.background(pos, [other])
    assert np.abs(bg - TABLE).max() < 10  # the positive's own median


# ------------------------------------------------------------------------------ foreground


def test_foreground_finds_the_object_not_its_shadow():
    frames = _scene(n=1)
    bg = mo.background(_scene(), [])
    frames[0, 2:6, 2:6] = (230, 40, 40)  # a red object
    frames[0, 10:14, 10:14] = (np.array(TABLE) * 0.6).astype(np.uint8)  # a darker copy: shadow
    fg = mo.foreground(frames, bg)[0]
    assert fg[2:6, 2:6].all()
    assert not fg[10:14, 10:14].any()
    assert fg.sum() == 16


def test_foreground_drops_frames_that_changed_everywhere():
    frames = np.full((1, 20, 24, 3), 250, np.uint8)  # the light went on
    assert not mo.foreground(frames, mo.background(_scene(), [])).any()


# ------------------------------------------------------------------------------ object masks


@pytest.mark.parametrize(
    ("blob", "peak", "ok"),
    [
        (np.s_[5:9, 5:10], (6, 6), True),  # alone, under the peak
        (np.s_[5:9, 5:10], (6, 8), True),
        (np.s_[5:9, 5:10], (4, 4), True),  # one cell off the peak still counts
        (np.s_[5:9, 5:10], (15, 20), False),  # the peak is elsewhere
        (np.s_[0:4, 5:10], (1, 6), False),  # touches the border: the arm may carry it
        (np.s_[2:18, 2:22], (8, 8), False),  # larger than MAX_AREA of the frame
        (np.s_[5:6, 5:7], (5, 5), False),  # smaller than MIN_CELLS
    ],
)
def test_object_masks_keep_a_whole_object_alone(blob, peak, ok):
    fg = np.zeros((1, 20, 24), bool)
    fg[0][blob] = True
    masks, good = mo.object_masks(fg, np.array([peak]))
    assert bool(good[0]) is ok
    if ok:
        np.testing.assert_array_equal(masks[0], fg[0])
    else:
        assert not masks[0].any()


def test_object_next_to_the_arm_is_not_alone():
    fg = np.zeros((1, 20, 24), bool)
    fg[0, 8:12, 4:8] = True  # the object
    fg[0, 9:11, 9:24] = True  # the arm, one cell away, entering from the right border
    _, good = mo.object_masks(fg, np.array([(9, 5)]))
    assert not good[0]


def test_motion_targets_mark_the_one_part_alone_and_leave_the_arm_unknown():
    frames = _scene(n=2)
    bg = _scene(n=8)
    frames[:, 8:12, 4:8] = (20, 200, 20)  # the object, alone
    frames[:, 2:5, 14:24] = (240, 200, 170)  # the arm, entering from the right border
    t = mo.motion_targets(frames, [bg])
    assert (t[:, 8:12, 4:8] == 1).all()
    assert (t[:, 2:5, 14:24] == mo.UNKNOWN).all()
    assert (t[:, 15:, :] == 0).all()  # the still table: not the object
    frames[:, 8:12, 14:18] = (20, 20, 200)  # a second part as large: neither is sure
    t = mo.motion_targets(frames, [bg])
    assert not (t == 1).any()


def test_fill_holes_fills_what_matches_the_background():
    mask = np.zeros((10, 10), bool)
    mask[2:8, 2:8] = True
    mask[4:6, 4:6] = False  # a grey shirt in front of a grey wall
    assert mo.fill_holes(mask)[2:8, 2:8].all()


def test_same_view_tells_a_moved_camera_from_things_at_rest():
    rng = np.random.default_rng(0)
    scene = rng.integers(0, 255, (40, 48, 3)).astype(np.float32)  # a textured scene
    person = scene.copy()
    person[10:25, 20:30] = 0  # someone stands still in one video: a blob
    assert mo.same_view(scene, person)
    moved = np.roll(scene, 1, axis=1)  # the camera moved by one pixel: every edge differs
    assert not mo.same_view(scene, moved)


def test_motion_targets_skip_a_stray_piece_far_smaller_than_the_object():
    frames = _scene(n=5)
    frames[:4, 8:12, 4:9] = (20, 200, 20)  # the object alone in four frames (20 cells)
    frames[4, 8:10, 4:6] = (20, 200, 20)  # a 4-cell piece alone in the fifth
    t = mo.motion_targets(frames, [_scene(n=8)])
    assert (t[:4] == 1).any(axis=(1, 2)).all()
    assert not (t[4] == 1).any()


def test_mask_box_is_the_first_and_last_row_and_column_of_the_mask():
    rng = np.random.default_rng(0)
    for _ in range(300):
        h, w = rng.integers(1, 30, 2)
        mask = rng.random((h, w)) < rng.uniform(0.01, 0.3)
        mask[rng.integers(h), rng.integers(w)] = True  # non-empty
        for m in (mask, mask[:, ::-1], mask.T, mask.astype(np.float32)):  # views, non-bool
            rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
            assert mo.mask_box(m) == (rows[0], cols[0], rows[-1], cols[-1])
