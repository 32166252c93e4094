"""Input sizing: a thin object's width from its motion masks, and the larger input it gets."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import write_video

import lfd_nemo.train as tr
from lfd_nemo import sizing
from lfd_nemo.errors import InputError
from lfd_nemo.train import TrainConfig, train_detector
from lfd_nemo.train_config import MAX_SIZE

TABLE = (150, 110, 80)


def _target(h: int, w: int, rows: slice, cols: slice) -> np.ndarray:
    t = np.zeros((h, w), np.uint8)
    t[rows, cols] = 1
    return t


@pytest.mark.parametrize(
    ("rows", "cols", "width"),
    [
        (slice(5, 6), slice(2, 18), 2.0),  # a line one cell thick: no cell inside it
        (slice(5, 7), slice(2, 18), 2.0),  # two cells thick: still none
        (slice(5, 8), slice(2, 18), 4.0),  # three: the middle row is inside
        (slice(4, 9), slice(4, 9), 6.0),  # a 5x5 square
    ],
)
def test_object_width_is_the_largest_disc_inside_the_mask(rows, cols, width):
    assert sizing.object_width(_target(12, 20, rows, cols)[None]) == pytest.approx(width)


def test_object_width_is_the_median_over_frames_with_a_mask():
    thin = _target(12, 20, slice(5, 6), slice(2, 18))
    square = _target(12, 20, slice(4, 9), slice(4, 9))
    unknown = np.full((12, 20), 2, np.uint8)  # moving, but maybe the hand: not the object
    targets = np.stack([thin, thin, square, np.zeros_like(thin), unknown])
    assert sizing.object_width(targets) == pytest.approx(2.0)
    assert sizing.object_width(np.zeros((3, 12, 20), np.uint8)) is None


@pytest.mark.parametrize(
    ("width", "min_width", "scale"),
    [
        (None, 3.0, 1.0),  # no frame to measure: the configured size
        (3.8, 3.0, 1.0),  # wide enough
        (4.0, 4.0, 1.0),  # exactly as wide: kept (the bundled marker, at the default)
        (2.8, 3.0, 3.0 / 2.8),
        (2.5, 4.0, 4.0 / 2.5),
        (1.9, 5.0, sizing.MAX_UPSCALE),  # at most MAX_UPSCALE
        (1.9, 0.0, 1.0),  # off
    ],
)
def test_input_scale(width, min_width, scale):
    assert sizing.input_scale(width, min_width) == pytest.approx(scale)


def test_the_default_enlarges_an_object_without_an_inner_cell_to_four_cells_wide():
    # the bundled cable: 2.0 cells at 60x80, so 120x160; the marker (4.0) keeps 60x80
    assert TrainConfig().min_object_width == 4.0
    assert sizing.input_scale(2.0, TrainConfig().min_object_width) == 2.0 == sizing.MAX_UPSCALE
    assert sizing.input_scale(4.0, TrainConfig().min_object_width) == 1.0


def test_scaled_config_scales_height_and_a_set_width_within_max_size():
    cfg = TrainConfig(height=60)
    assert sizing.scaled_config(cfg, 1.5).input_size((640, 480)) == (90, 120)
    assert sizing.scaled_config(TrainConfig(height=60, width=100), 1.5).width == 150
    assert sizing.scaled_config(TrainConfig(height=MAX_SIZE), 1.5).height == MAX_SIZE
    assert sizing.scaled_config(cfg, 1.0) is cfg


def test_a_doubled_input_runs_all_blocks_but_the_first_at_half_size():
    # so those blocks run at the configured size; an input enlarged less keeps every block
    # at full size, and a config that sets half_blocks is obeyed
    cfg = TrainConfig()
    assert sizing.half_blocks_of(cfg, 1.0) == sizing.half_blocks_of(cfg, 1.9) == 0
    assert sizing.half_blocks_of(cfg, sizing.MAX_UPSCALE) == cfg.depth - 1 == 3
    assert sizing.half_blocks_of(TrainConfig(depth=2), 2.0) == 1
    assert sizing.half_blocks_of(TrainConfig(half_blocks=0), 2.0) == 0
    assert sizing.half_blocks_of(TrainConfig(half_blocks=2), 1.0) == 2
    assert sizing.scaled_config(cfg, 2.0).half_blocks == 3
    assert sizing.scaled_config(cfg, 1.5).half_blocks == 0


def _moving(thickness: int, n: int = 40, h: int = 30, w: int = 40) -> tuple:
    """A dark bar ``thickness`` px thick and 12 long moving over a table, and the table."""
    rng = np.random.default_rng(0)
    table = np.clip(np.asarray(TABLE, np.float32) + rng.normal(0, 2, (n, h, w, 3)), 0, 255)
    table = table.astype(np.uint8)
    pos = table.copy()
    for i in range(n):
        r, c = 6 + (i % 12), 6 + (i % 18)
        pos[i, r : r + thickness, c : c + 12] = (20, 20, 20)
    return pos, table


@pytest.mark.parametrize(("thickness", "size"), [(1, (60, 80)), (6, (30, 40))])
def test_choose_input_size_enlarges_a_thin_object_only(thickness, size):
    pos, table = _moving(thickness)
    cfg = TrainConfig(height=30)
    chosen = sizing.choose_input_size(pos, [table], cfg, (40, 30))
    assert chosen.size == size
    assert chosen.object_width is not None and (chosen.object_width < 3) == (thickness == 1)
    off = TrainConfig(height=30, min_object_width=0.0)
    assert sizing.choose_input_size(pos, [table], off, (40, 30)).size == (30, 40)


def test_min_object_width_must_be_a_number_at_least_zero():
    with pytest.raises(InputError, match="'min_object_width' = -1.0 is invalid"):
        TrainConfig(min_object_width=-1.0)


def test_a_thin_object_trains_as_if_the_larger_height_were_configured(tmp_path, monkeypatch):
    """The sizing only picks the input size and, for a doubled one, the blocks at half size:
    training at them is the same as configuring them. The motion check alone stays at the
    configured size, where its threshold was measured."""
    pos, table = _moving(1, n=120, h=40, w=48)
    p = write_video(tmp_path / "pos.mp4", pos)
    n = write_video(tmp_path / "neg.mp4", table)
    checked = []
    real_check = tr.motion_agreement

    def check(det, positive, negatives, held_out):
        checked.append(positive.shape[1:3])
        return real_check(det, positive, negatives, held_out)

    monkeypatch.setattr(tr, "motion_agreement", check)
    small = dict(steps=4, restarts=1, val_every=2, val_batches=1, redraws=0, d_min=5, d_max=10)
    auto = train_detector(p, [n], TrainConfig(height=40, precision="fp32", **small))
    fixed = TrainConfig(height=80, min_object_width=0.0, half_blocks=3, precision="fp32", **small)
    manual = train_detector(p, [n], fixed)
    assert auto.input_size == manual.input_size == (80, 96)
    assert auto.metadata["sizing"]["scale"] == sizing.MAX_UPSCALE
    assert auto.metadata["sizing"]["half_blocks"] == auto.model.half_blocks == 3
    assert manual.metadata["sizing"] == {"object_width": None, "scale": 1.0, "half_blocks": 3}
    a, b = auto.model.state_dict(), manual.model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert auto.threshold == manual.threshold
    assert checked == [(40, 48), (80, 96)]  # each at its configured size


def test_an_object_wide_enough_reuses_the_sizings_motion_targets(tmp_path, monkeypatch):
    """Where the size is unchanged, training reuses the motion targets the sizing measured
    the width on (computed once per detector, not twice) and trains the same network."""
    import lfd_nemo.motion as motion

    pos, table = _moving(6, n=120, h=40, w=48)
    p = write_video(tmp_path / "pos.mp4", pos)
    n = write_video(tmp_path / "neg.mp4", table)
    calls = []
    real = motion.motion_targets

    def counted(positive, negatives):
        calls.append(positive.shape)
        return real(positive, negatives)

    monkeypatch.setattr(motion, "motion_targets", counted)  # what TrainingData imports
    monkeypatch.setattr(sizing, "motion_targets", counted)
    small = dict(steps=4, restarts=1, val_every=2, val_batches=1, redraws=0, d_min=5, d_max=10)
    sized = train_detector(p, [n], TrainConfig(height=40, precision="fp32", **small))
    assert sized.metadata["sizing"]["scale"] == 1.0 and len(calls) == 1
    off = TrainConfig(height=40, min_object_width=0.0, precision="fp32", **small)
    plain = train_detector(p, [n], off)
    assert len(calls) == 2  # no sizing: training computes its own
    a, b = sized.model.state_dict(), plain.model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert sized.threshold == plain.threshold
