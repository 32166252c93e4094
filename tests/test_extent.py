"""The extent stage: background, motion masks, the head and the centre/box readout."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_motion import _scene

from lfd_nemo import extent as ex
from lfd_nemo import extent_readout as xr
from lfd_nemo.model import ExtentHead, SpatialEncoder, box_to_pixels, unmirror, z_to_pixels

# ------------------------------------------------------------------------------ readout


def _head_out(mask: torch.Tensor, box_cells: tuple, centroid: tuple) -> torch.Tensor:
    """``(N, 7, h, w)`` head outputs whose every cell predicts the same box and centroid.

    ``box_cells`` is ``(col0, row0, col1, row1)`` in cell edges, ``centroid`` ``(x, y)`` in
    cell units from the top-left edge (a cell's centre is at ``j + 0.5``).
    """
    n, h, w = mask.shape
    rows, cols = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
    x0, y0, x1, y1 = box_cells
    maps = [
        (cols - x0).log(),
        (rows - y0).log(),
        (x1 - cols).log(),
        (y1 - rows).log(),
        centroid[0] - cols,
        centroid[1] - rows,
    ]
    return torch.cat([mask[:, None], torch.stack(maps).expand(n, 6, h, w)], dim=1)


def test_read_extent_centre_and_box_by_hand():
    h, w = 10, 12
    logits = torch.zeros(1, h, w)
    logits[0, 3, 4] = 5.0  # the location map's peak, on the object's top-left part
    mask = torch.full((1, h, w), -10.0)
    mask[0, 3:6, 4:8] = 10.0  # the object: rows 3-5, cols 4-7
    mask[0, 8, 0:3] = 10.0  # another blob, not at the peak
    out = _head_out(mask, (-1.0, -2.0, 13.0, 12.0), (6.0, 4.5))  # regression: not read here
    centre, box, found = ex.read_extent(logits, out)
    assert found[0]
    # the part's centroid: cells 4-7 x 3-5, centres at col 6.0, row 4.5 (cell units)
    np.testing.assert_allclose(centre[0], [2 * 6 / 12 - 1, 2 * 4.5 / 10 - 1], atol=1e-5)
    # its box: through the centres of its outermost cells, cols 4.5 and 7.5, rows 3.5 and 5.5
    np.testing.assert_allclose(
        box[0], [2 * 4.5 / 12 - 1, 2 * 3.5 / 10 - 1, 2 * 7.5 / 12 - 1, 2 * 5.5 / 10 - 1]
    )
    # in a 120x100 frame (10 px per cell): centre pixel (59.5, 44.5), box pixels 45-74 x 35-54
    np.testing.assert_allclose(z_to_pixels(centre, (120, 100))[0], [59.5, 44.5], atol=1e-4)
    np.testing.assert_allclose(box_to_pixels(box, (120, 100))[0], [45, 35, 74, 54])


def test_a_box_narrower_than_a_pixel_is_that_pixel_not_inverted():
    """A 4x4 frame under a 12x10 grid: one cell is a third of a pixel wide, so the box's
    inner edges crossed (x0 > x1, x1 < 0 at the border); now it is the pixel at its centre,
    inside the frame. A box of several pixels is unchanged."""
    corner = np.array([[-1.0, -1.0, -1 + 2 / 12, -1 + 2 / 10]])  # the top-left cell
    np.testing.assert_allclose(box_to_pixels(corner, (4, 4))[0], [0, 0, 0, 0])
    middle = np.array([[-2 / 12, -0.2, 0.0, 0.0]])  # column 5, row 4: centre (1.33, 1.3) px
    np.testing.assert_allclose(
        box_to_pixels(middle, (4, 4))[0], [1.3333, 1.3, 1.3333, 1.3], atol=1e-4
    )
    np.testing.assert_allclose(box_to_pixels(corner, (120, 100))[0], [0, 0, 9, 9])


def test_part_edges_run_through_the_outermost_cells_centres():
    part = np.zeros((10, 12), bool)
    part[3:6, 4:8] = True  # rows 3-5, cols 4-7
    np.testing.assert_allclose(xr.part_edges(part), [4.5, 3.5, 7.5, 5.5])
    # one cell across: the middle half of it, never an empty or inverted box
    part[:] = False
    part[2, 5] = True
    np.testing.assert_allclose(xr.part_edges(part), [5.25, 2.25, 5.75, 2.75])
    part[2, 6] = True  # two cells wide: their centres
    np.testing.assert_allclose(xr.part_edges(part), [5.5, 2.25, 6.5, 2.75])


def test_read_extent_joins_cells_it_is_less_sure_of_above_the_weak_level():
    h, w = 10, 12
    logits = torch.zeros(1, h, w)
    logits[0, 2, 5] = 5.0
    mask = torch.full((1, h, w), -10.0)
    mask[0, 1:4, 4:7] = 10.0  # a head it is sure of
    mask[0, 4:7, 4:7] = 0.0  # a sweater it is not (p = 0.5 is not > 0.5)
    mask[0, 7:9, 4:7] = 10.0  # legs it is sure of
    out = _head_out(mask, (0.0, 0.0, 1.0, 1.0), (0.5, 0.5))
    _, strict, _ = ex.read_extent(logits, out)
    _, joined, _ = ex.read_extent(logits, out, weak_level=0.3)
    # 1 px per cell: edges through the outermost cells' centres, pixels inside them
    np.testing.assert_allclose(box_to_pixels(strict, (12, 10))[0], [4.5, 1.5, 5.5, 2.5])
    np.testing.assert_allclose(box_to_pixels(joined, (12, 10))[0], [4.5, 1.5, 5.5, 7.5])


def _pieces_prob() -> np.ndarray:
    """A person 10 cells high in pieces: head rows 1-3, legs rows 7-10 (a shirt between them
    the head cannot see), and a window far to the left that the head also marks."""
    prob = np.full((14, 24), 0.02)
    prob[1:4, 12:15] = 0.9  # head
    prob[7:11, 11:16] = 0.9  # legs
    prob[2:9, 0:3] = 0.9  # window
    return prob


def test_a_part_smaller_than_the_object_joins_its_other_pieces():
    prob = _pieces_prob()
    size = (10.0, 6.0)  # the person's typical (rows, cols) in the training video
    part = xr.object_part(prob, (2, 13), 0.3, size)
    # head and legs together (rows 1-10: within 1.5 x 10 rows), the window not (cols 0-15)
    expected = np.zeros_like(part)
    expected[1:4, 12:15] = expected[7:11, 11:16] = True
    np.testing.assert_array_equal(part, expected)
    # read at the legs, the head joins them all the same
    np.testing.assert_array_equal(xr.object_part(prob, (8, 13), 0.3, size), expected)
    # a head whose hysteresis spills along the wall (wider than the object ever is) falls
    # back to its cells above 0.5, which gather the legs the same way
    spill = prob.copy()
    spill[3, 15:24] = 0.4
    np.testing.assert_array_equal(xr.object_part(spill, (2, 13), 0.3, size), expected)
    # without the object's size (the head's calibration), or with a head piece so far away
    # that they would not fit in 1.5 x the size, the part stays alone
    head = np.zeros_like(part)
    head[1:4, 12:15] = True
    np.testing.assert_array_equal(xr.object_part(prob, (2, 13), 0.3), head)
    alone = xr.object_part(prob, (2, 13), 0.3, (6.0, 6.0))  # 10 rows > 1.5 x 6
    np.testing.assert_array_equal(alone, head)


def test_a_part_within_the_objects_sizes_joins_nothing():
    prob = _pieces_prob()
    prob[1:6, 12:15] = 0.9  # the head is sure of some of the shirt: the part is 5 x 3 cells
    # no smaller than the object is (7 / 1.5 rows, 4 / 1.5 cols): the whole object, although
    # the legs would fit with it (rows 1-10 within 1.5 x 7)
    part = xr.object_part(prob, (2, 13), 0.3, (7.0, 4.0))
    assert not part[7:11].any()
    part = xr.object_part(prob, (2, 13), 0.3, (8.0, 4.0))  # shorter than the object is: joins
    assert part[8:11].any() and not part[:, :3].any()


def test_legs_as_wide_as_the_person_join_the_head():
    # the legs alone (4 x 5 cells) are the person's width but less than 1 / 1.5 of the
    # height: a piece, which the head joins (split 2,5 of the real clip)
    part = xr.object_part(_pieces_prob(), (8, 13), 0.3, (10.0, 5.0))
    assert part[1:4, 12:15].all() and part[7:11, 11:16].all() and not part[:, :3].any()


def _held_prob() -> np.ndarray:
    """A 4 x 6 object (0.95) held by an arm (0.65) that reaches the frame's right edge."""
    prob = np.full((14, 24), 0.02)
    prob[5:9, 6:12] = 0.95
    prob[6:8, 12:24] = 0.65
    return prob


def test_a_seed_larger_than_the_object_is_split_from_the_arm_holding_it():
    # the seed above 0.5 is the object and the arm, 18 cells wide against the object's 6:
    # at 0.7 the object comes apart from the arm
    part = xr.object_part(_held_prob(), (7, 8), 0.3, (4.0, 6.0))
    assert part[5:9, 6:12].all() and not part[:, 12:].any()
    whole = xr.object_part(_held_prob(), (7, 8), 0.3, None)  # no typical size: no limit
    assert whole[6:8, 12:].all()


def test_a_seed_is_not_split_into_a_part_smaller_than_the_object():
    # what the peak holds at a higher level is 2 x 2 of a 4 x 6 object (a person's legs cut
    # from their shadow): not split there, but cut to the largest the object is (6 x 9
    # cells) around the peak, which keeps the whole object and 3 columns of the arm
    prob = _held_prob()
    prob[5:9, 6:12] = 0.65
    prob[6:8, 7:9] = 0.95
    part = xr.object_part(prob, (7, 8), 0.3, (4.0, 6.0))
    assert part[5:9, 6:12].all() and part[6:8, 12:15].all() and not part[:, 15:].any()


def _heap_prob() -> np.ndarray:
    """A 4 x 6 object and a 6 x 4 neighbour against its lower edge, the head as sure of both
    (0.97: no level of `SPLIT_LEVELS` parts them)."""
    prob = np.full((20, 24), 0.02)
    prob[4:8, 6:12] = 0.97
    prob[8:14, 8:12] = 0.97
    return prob


def test_a_seed_no_level_splits_is_cut_to_the_largest_the_object_is():
    # the seed is 10 rows against the object's 4 (at most 6): the window of 6 x 9 cells that
    # holds the peak and the most of the seed keeps the object and 2 rows of the neighbour
    size = (4.0, 6.0)
    part = xr.object_part(_heap_prob(), (5, 8), 0.3, size)
    assert part[4:8, 6:12].all() and part.sum() == 24 + 2 * 4
    assert xr._fits(xr.mask_box(part), size, xr.GROWTH_LIMIT)
    # read out: the centre is 0.75 rows below the object's (6.0 from the top edge), where
    # the whole seed's is 2.5 rows below it
    mask = torch.logit(torch.from_numpy(_heap_prob()).float())[None]
    out = _head_out(mask, (0.0, 0.0, 1.0, 1.0), (0.5, 0.5)).numpy()
    centre, _, found = xr.read_extent_at(np.array([5 * 24 + 8]), out, 0.3, size)
    row = (centre[0, 1] + 1) / 2 * 20  # from the top edge, in cells
    assert found[0] and abs(row - 6.75) < 1e-6


def test_a_turned_object_is_not_cut():
    # a 4 x 6 object seen on end, 9 x 4 cells: taller than 1.5 x 4 rows, but its box of 36
    # cells is within 1.5^2 x 24 = 54, so no larger than the object is: kept whole
    prob = np.full((20, 24), 0.02)
    prob[4:13, 8:12] = 0.97
    part = xr.object_part(prob, (5, 9), 0.3, (4.0, 6.0))
    assert part[4:13, 8:12].all() and part.sum() == 36


def test_crop_seed_keeps_a_seed_found_beside_the_peak():
    # a seed near the peak but not at it, which the window at the peak would empty
    prob = np.full((10, 10), 0.02)
    prob[2:4, 5:9] = 0.9
    seed = prob > 0.5
    np.testing.assert_array_equal(xr.crop_seed(prob, seed, (3, 3), (1.0, 1.0)), seed)


def test_read_extent_of_an_object_in_pieces_reads_both():
    h, w = 14, 24
    logits = torch.zeros(1, h, w)
    logits[0, 2, 13] = 5.0  # the map's peak on the head
    prob = torch.from_numpy(_pieces_prob()).float()
    out = _head_out(torch.logit(prob)[None], (0.0, 0.0, 1.0, 1.0), (0.5, 0.5))
    centre, box, found = ex.read_extent(logits, out, 0.3, (10.0, 5.0))
    assert found[0]
    # box over head and legs: edges at cols 11.5-15.5 and rows 1.5-10.5 (the outermost
    # cells' centres), so inclusive pixels 11.5-14.5 x 1.5-9.5 at 1 px per cell
    np.testing.assert_allclose(box_to_pixels(box, (w, h))[0], [11.5, 1.5, 14.5, 9.5])
    # centre: the probability-weighted centroid of the 9 head and 20 leg cells
    y = (9 * 2.5 + 20 * 9.0) / 29  # rows 1-3 and 7-10: cell centres 2.5 and 9.0 on average
    np.testing.assert_allclose(z_to_pixels(centre, (w, h))[0], [13.5 - 0.5, y - 0.5], atol=1e-4)


def test_choose_weak_level_matches_the_motion_masks():
    prob = np.zeros((1, 10, 12))
    prob[0, 1:4, 4:7] = 0.9
    prob[0, 4:9, 4:7] = 0.35
    masks = np.zeros((1, 10, 12), bool)
    masks[0, 1:9, 4:7] = True
    assert ex.choose_weak_level(prob, np.array([[2, 5]]), masks) == 0.3
    masks[0, 4:9] = False  # the object is only what the head is sure of: stay high
    assert ex.choose_weak_level(prob, np.array([[2, 5]]), masks) == 0.5


def test_read_extent_without_a_part_reads_the_regression_at_the_peak():
    logits = torch.zeros(2, 10, 12)
    logits[:, 2, 2] = 5.0
    mask = torch.full((2, 10, 12), -10.0)
    mask[0, 3:5, 3:5] = 10.0  # one cell diagonal from the peak: found
    mask[1, 8:10, 9:12] = 10.0  # far from the peak: not found, the 3x3 cells' regression
    out = _head_out(mask, (1.0, 1.0, 4.0, 4.0), (2.5, 2.5))
    centre, box, found = ex.read_extent(logits, out)
    assert found.tolist() == [True, False]
    np.testing.assert_allclose(centre[1], [2 * 2.5 / 12 - 1, 2 * 2.5 / 10 - 1], atol=1e-5)
    np.testing.assert_allclose(box[1], [2 / 12 - 1, 2 / 10 - 1, 8 / 12 - 1, 8 / 10 - 1], atol=1e-5)
    empty = ex.read_extent(torch.zeros(0, 10, 12), torch.zeros(0, 7, 10, 12))
    assert [a.shape for a in empty] == [(0, 2), (0, 4), (0,)]


def test_read_extent_keeps_the_regression_inside_the_frame():
    # a real-clip draw whose head found no part read a person 700 px above the frame
    logits = torch.zeros(1, 10, 12)
    logits[0, 1, 2] = 5.0
    out = torch.zeros(1, 7, 10, 12)
    out[:, 0] = -10.0  # no mask anywhere: the regression of the 3x3 cells at the peak
    out[:, 1:5] = torch.tensor([1.0, 20.0, 1.0, 1.0]).log()[None, :, None, None]
    out[:, 6] = -10.0  # centroid 10 cells above each cell
    centre, box, found = ex.read_extent(logits, out)
    assert not found[0]
    # cells of the window: centres x 1.5-3.5, y 0.5-2.5; the top edge and the centre clipped
    np.testing.assert_allclose(box[0], [2 * 1.5 / 12 - 1, -1, 2 * 3.5 / 12 - 1, 2 * 2.5 / 10 - 1])
    np.testing.assert_allclose(centre[0], [2 * 2.5 / 12 - 1, -1], atol=1e-6)


def test_box_to_pixels_of_whole_cells():
    # cells 4-7 x 3-5 of a 12x10 map in a 120x100 frame are pixels 40-79 x 30-59
    box = np.array([[2 * 4 / 12 - 1, 2 * 3 / 10 - 1, 2 * 8 / 12 - 1, 2 * 6 / 10 - 1]])
    np.testing.assert_allclose(box_to_pixels(box, (120, 100))[0], [40, 30, 79, 59])


def test_unmirror_swaps_sides_and_offsets():
    out = torch.randn(1, 7, 4, 5)
    mirrored = unmirror(unmirror(out, True, True), True, True)
    torch.testing.assert_close(mirrored, out)
    lr = unmirror(out, True, False)
    torch.testing.assert_close(lr[:, 1], out[:, 3].flip(-1))  # left <- right, mirrored
    torch.testing.assert_close(lr[:, 5], -out[:, 5].flip(-1))


# ------------------------------------------------------------------------------ the head


def test_head_cells_match_the_convolution():
    head = ExtentHead(4)
    f = torch.randn(2, 4, 5, 6)
    cells = head.cells(f.permute(0, 2, 3, 1).reshape(-1, 4)).reshape(2, 5, 6, 7).permute(0, 3, 1, 2)
    torch.testing.assert_close(cells, head(f), rtol=1e-5, atol=1e-5)


def test_fit_gives_up_without_usable_masks():
    model = SpatialEncoder(depth=1, channels=4).eval()
    still = torch.from_numpy(_scene(n=20))  # nothing moves: no foreground at all
    head, fit = ex.fit_extent_head(model, still, [still.clone()], np.ones(20, bool), "fp32")
    assert head is None and fit is None


# ------------------------------------------------------------------------------ selection


def test_validation_loss_sees_a_restart_whose_mask_is_wrong(synthetic_clip):
    """Restarts are ranked by the validation loss, which has the extent term: a restart whose
    mask calls everything the object ranks below one that does not."""
    import copy

    from lfd_nemo.batches import TrainingData
    from lfd_nemo.train import TrainConfig, _Run
    from lfd_nemo.video import read_video

    cfg = TrainConfig(height=24, depth=1, channels=4, batch_size=4, val_batches=2)
    size = cfg.input_size(synthetic_clip.size)
    data = TrainingData(
        read_video(synthetic_clip.positive, size), [read_video(synthetic_clip.negative, size)], cfg
    )
    assert data.targets is not None and (data.targets == 1).any()  # the square, alone
    gen = torch.Generator().manual_seed(0)
    val = [data.batch(data.valid, cfg.batch_size, gen) for _ in range(cfg.val_batches)]
    good = _Run(0, cfg, "fp32")
    for _ in range(20):
        good.step(data)
    bad = copy.deepcopy(good)
    with torch.no_grad():  # the same network, its mask on everything
        bad.average.extent.out.bias[0] = 10.0
    assert bad.validate(val) > good.validate(val) + 1.0


@pytest.mark.filterwarnings("error")  # numpy's overflow warning was a raw line on stderr
def test_a_map_of_very_negative_logits_reads_out_without_a_warning():
    out = np.full((1, 7, 5, 6), -1e4, dtype=np.float32)  # exp(1e4) overflows float32
    _, _, found = xr.read_extent_at(np.array([0]), out)
    assert not found[0]
