"""The extent head: the object's centre and box, learned from motion (issue 13).

NEMO's location map peaks on whichever part of the object training locked onto (a person's
head, a marker's cap), so its soft-argmax is a part, not the object. The paper's conclusion
names the object's extent as the next representation; here it is learned with no label,
from the positive video's motion masks (`lfd_nemo.motion`):

1. **While training** (`extent_loss`, ``w_extent`` > 0): the network's `ExtentHead` learns
   the motion targets of every positive frame (a balanced BCE of the mask, FCOS-style
   regression of the box edges and centroid on object cells) beside the NEMO losses, and
   every cell of a negative frame is background: it learns what the object looks like.
2. **After training** (`fit_extent_head`): the head is fitted again on the trained, frozen
   trunk, to the motion masks under the trained map's peak, and its readout's hysteresis
   level is calibrated on held-out frames (`choose_weak_level`).
3. **Readout** (`read_extent`, its numpy half in `lfd_nemo.extent_readout`): the object is
   the connected part of the head's mask at the location map's peak (`object_part`); its
   probability-weighted centroid is the location (the centre) and its extent the box.

All maps are at the network's input size ``(h, w)``; `coords.z_to_pixels` /
`model.box_to_pixels` take the results to original pixels.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lfd_nemo.extent_readout import (  # noqa: F401 (re-exported: the readout lives there)
    GROWTH_LIMIT,
    MASK_LEVEL,
    SEARCH_RADIUS,
    object_part,
    read_extent_at,
)
from lfd_nemo.model import OUTPUTS, ExtentHead, autocast, to_input
from lfd_nemo.motion import background, evenly, foreground, mask_box, object_masks

logger = logging.getLogger(__name__)

WEAK_LEVEL = 0.3  # the mask level above which a cell joins the object's part (hysteresis;
# the part's seed is above extent_readout.MASK_LEVEL)
# candidates of the level that held-out frames prefer (`choose_weak_level`); the readout
# uses it where it is lower than WEAK_LEVEL (`readout_level`)
WEAK_LEVELS = (0.5, 0.4, 0.3, 0.2, 0.1)


# --------------------------------------------------------------------------------------------
# while training


def extent_loss(out: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The head's loss on whole frames: balanced BCE of the mask where the target is known,
    plus L1 of the box and centroid regression on the object's cells.

    Args:
        out: ``(B, 7, h, w)`` `ExtentHead` outputs.
        target: ``(B, h, w)`` uint8 from `motion_targets` (0 for negative frames), turned and
            mirrored with the frames.
    """
    obj = target == 1
    rest = target == 0
    # balanced: object cells and known background cells weigh the same in all (one pass,
    # no gather: this runs at every training step)
    n_obj, n_rest = obj.sum().clamp(min=1), rest.sum().clamp(min=1)
    weight = obj / n_obj + rest / n_rest  # (B, h, w)
    loss = F.binary_cross_entropy_with_logits(out[:, 0], obj.float(), weight, reduction="sum")
    cells = obj.nonzero(as_tuple=True)  # (K,) frame, row, col of every object cell
    if len(cells[0]):
        reg = _cell_targets(obj, cells)  # (K, 6)
        pred = out.permute(0, 2, 3, 1)[cells][:, 1:]  # (K, 6)
        diff = (pred - reg).abs()
        loss = loss + diff[:, :4].mean() + REGRESS_OFFSET * diff[:, 4:].mean()
    return loss


# --------------------------------------------------------------------------------------------
# after training: the head fitted to the trained trunk


@dataclass(frozen=True)
class ExtentFit:
    """What fitting the head found (JSON-able through `to_dict`).

    Attributes:
        masks: Share of the sampled positive frames with a usable motion mask.
        box_cells: Median ``(rows, cols)`` of those masks' boxes, cells: the object's
            typical size at the network's input size.
        val_iou: Mean IoU of the head's mask part (at the level those frames prefer) with
            the motion mask on held-out positive frames (None without any).
        loss: Last step's loss.
    """

    masks: float
    box_cells: tuple[float, float]
    val_iou: float | None
    loss: float

    def to_dict(self) -> dict:
        return {
            "masks": round(self.masks, 4),
            "box_cells": [round(v, 2) for v in self.box_cells],
            "val_iou": None if self.val_iou is None else round(self.val_iou, 4),
            "loss": round(self.loss, 5),
        }


PEAK_FRAMES = 600  # positive frames searched for usable motion masks (evenly spaced)
FIT_FRAMES = 192  # of those, frames whose cells are fitted (and as many negative frames)
CELLS_PER_FRAME = 64  # background cells sampled per fitted frame (besides the object's ring)
FIT_STEPS = 300  # Adam steps of the head
FIT_BATCH = 4096  # cells per step
FIT_LR = 1e-2
MIN_MASKS = 8  # fewer usable motion masks than this: no head (the point readout only)
REGRESS_OFFSET = 0.25  # weight of the centroid offset's L1 (cells) against the log distances


def _mirror(frames: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """Each ``(h, w, ...)`` item of `frames` mirrored by its ``k`` (0-3: none, left-right,
    up-down, both)."""
    lr = (k & 1).bool().view(-1, *[1] * (frames.dim() - 1))
    ud = (k & 2).bool().view(-1, *[1] * (frames.dim() - 1))
    frames = torch.where(lr, frames.flip(2), frames)
    return torch.where(ud, frames.flip(1), frames)


@torch.no_grad()
def _pass(
    model: nn.Module, frames: torch.Tensor, precision: str
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(N, h, w, 3) uint8`` -> ``(logits (N, h, w) float32, features (N, C, h, w))``."""
    logits, feats = [], []
    for i in range(0, len(frames), 128):
        with autocast(precision):
            f = model.features(to_input(frames[i : i + 128].contiguous()))
            logits.append(model.head(f)[:, 0].float())
        feats.append(f.to(torch.bfloat16 if precision == "bf16" else torch.float32))
    return torch.cat(logits), torch.cat(feats)


def fit_extent_head(
    model: nn.Module,
    positive: torch.Tensor,
    negatives: list[torch.Tensor],
    train: np.ndarray,
    precision: str,
    seed: int = 0,
) -> tuple[ExtentHead | None, ExtentFit | None]:
    """Fit an `ExtentHead` to the positive video's motion masks (module docstring, 1-3).

    Frames are mirrored at random first (the trunk was trained on mirror images), and the
    peak, the motion mask and the features all come from the mirrored frame.

    Args:
        model: The trained `SpatialEncoder` (eval mode; not changed).
        positive: ``(N, h, w, 3) uint8`` positive frames at the network size.
        negatives: Each negative video's ``(M_k, h, w, 3) uint8`` frames.
        train: ``(N,) bool``, the positive frames fitting may use; the rest are held out and
            measure the head (`ExtentFit.val_iou`).
        precision: ``"bf16"`` or ``"fp32"``.
        seed: Seeds the frame and cell picks and the head's initialisation.

    Returns:
        ``(head, fit)``, or ``(None, None)`` when fewer than `MIN_MASKS` frames give a
        usable mask (a moving camera, an object never alone): the detector then reports the
        location map's point and no box.
    """
    gen = torch.Generator().manual_seed(seed)  # one stream, drawn from in the order below
    bg = background(positive.numpy(), [n.numpy() for n in negatives])
    seen = _masks_under_peaks(model, positive, bg, precision, gen)
    is_train = train[seen.index]
    usable = np.flatnonzero(seen.ok & is_train)
    if len(usable) < MIN_MASKS:
        logger.warning(
            "extent: only %d positive frames show the object whole and alone against the "
            "background; the detector reports the location map's point and no box",
            len(usable),
        )
        return None, None
    usable = usable[torch.randperm(len(usable), generator=gen)[:FIT_FRAMES].numpy()]
    x, y = _fitting_cells(model, seen, usable, negatives, bg, precision, gen)
    head, loss = _train_head(model.channels, x, y, seed, gen)
    val_iou = _held_out_level(head, seen, np.flatnonzero(seen.ok & ~is_train))
    boxes = np.array([mask_box(m) for m in seen.masks[seen.ok]], dtype=np.float64)  # cells
    rows_cols = np.median(boxes[:, 2:] - boxes[:, :2] + 1, axis=0)
    head.box_cells.copy_(torch.from_numpy(rows_cols))
    fit = ExtentFit(
        masks=float(seen.ok.mean()),
        box_cells=(float(rows_cols[0]), float(rows_cols[1])),
        val_iou=val_iou,
        loss=loss,
    )
    return head, fit


@dataclass(frozen=True)
class _MaskedFrames:
    """`PEAK_FRAMES` positive frames, mirrored at random, as the trained trunk sees them."""

    index: np.ndarray  # (K,) their frame numbers in the positive video
    fg: np.ndarray  # (K, h, w) bool: their foreground against the still background
    feats: torch.Tensor  # (K, C, h, w): the trunk's features
    peaks: np.ndarray  # (K, 2) row, col of the location map's peak
    masks: np.ndarray  # (K, h, w) bool: the motion mask under the peak (`object_masks`)
    ok: np.ndarray  # (K,) bool: the mask is usable (the object whole and alone)


def _masks_under_peaks(
    model: nn.Module, positive: torch.Tensor, bg: np.ndarray, precision: str, gen: torch.Generator
) -> _MaskedFrames:
    """Step 2's frames: the trained map's peak and the motion mask under it."""
    idx = torch.from_numpy(evenly(len(positive), PEAK_FRAMES))
    flips = torch.randint(4, (len(idx),), generator=gen)
    frames = _mirror(positive[idx], flips)  # (K, h, w, 3)
    fg = _mirror(torch.from_numpy(foreground(positive[idx].numpy(), bg)), flips).numpy()
    logits, feats = _pass(model, frames, precision)
    n, h, w = logits.shape
    peaks = np.stack(np.divmod(logits.reshape(n, -1).argmax(dim=1).numpy(), w), axis=1)
    masks, ok = object_masks(fg, peaks)
    return _MaskedFrames(idx.numpy(), fg, feats, peaks, masks, ok)


def _fitting_cells(
    model: nn.Module,
    seen: _MaskedFrames,
    usable: np.ndarray,
    negatives: list[torch.Tensor],
    bg: np.ndarray,
    precision: str,
    gen: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The head's training cells: `usable` positive frames' cells with their mask targets,
    and as many random negative frames' cells, all background (`_sample_cells`)."""
    everything = torch.cat(negatives)
    neg = everything[torch.randint(len(everything), (len(usable),), generator=gen)]
    neg_flips = torch.randint(4, (len(neg),), generator=gen)
    _, neg_feats = _pass(model, _mirror(neg, neg_flips), precision)
    neg_fg = _mirror(torch.from_numpy(foreground(neg.numpy(), bg)), neg_flips)
    return _sample_cells(
        seen.feats[usable],
        torch.from_numpy(seen.masks[usable]),
        torch.from_numpy(seen.fg[usable]),
        neg_feats,
        neg_fg,
        gen,
    )


def _train_head(
    channels: int, x: torch.Tensor, y: torch.Tensor, seed: int, gen: torch.Generator
) -> tuple[ExtentHead, float]:
    """`FIT_STEPS` Adam steps of a fresh head on the cells; the head (eval mode), last loss."""
    with torch.random.fork_rng():  # seeds the head, leaves the caller's generator alone
        torch.manual_seed(seed)
        head = ExtentHead(channels)
    opt = torch.optim.Adam(head.parameters(), lr=FIT_LR)
    loss = torch.zeros(())
    for _ in range(FIT_STEPS):
        i = torch.randint(len(x), (FIT_BATCH,), generator=gen)
        loss = _loss(head.cells(x[i]), y[i])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return head.eval(), float(loss.detach())


def _held_out_level(head: ExtentHead, seen: _MaskedFrames, held: np.ndarray) -> float | None:
    """Step 2's calibration: set the head's readout level (``weak_level``) to the one the
    `held` frames prefer (`choose_weak_level`); their mean IoU with the motion mask at it
    (None without held-out frames: the level stays as it is)."""
    if not len(held):
        return None
    with torch.no_grad():
        prob = torch.sigmoid(head(seen.feats[held].float())[:, 0]).numpy()
    head.weak_level.fill_(choose_weak_level(prob, seen.peaks[held], seen.masks[held]))
    parts = [
        object_part(p, tuple(k), float(head.weak_level))
        for p, k in zip(prob, seen.peaks[held], strict=True)
    ]
    shape = seen.masks.shape[1:]
    pred = np.stack([np.zeros(shape, bool) if q is None else q for q in parts])
    return float(np.mean(_iou(pred, seen.masks[held])))


def _cell_targets(masks: torch.Tensor, cells: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """Regression targets of object cells: ``(K, 6)`` log distances (l, t, r, b) from the
    cell's centre to its mask's box edges, and the mask centroid's offset (dx, dy), cells.

    Args:
        masks: ``(P, h, w) bool`` object masks.
        cells: ``(frame, row, col)`` index tensors of the K cells (on the masks).
    """
    p, h, w = masks.shape
    rows_any, cols_any = masks.any(dim=2), masks.any(dim=1)  # (P, h), (P, w)
    ar_h, ar_w = torch.arange(h), torch.arange(w)
    r0 = torch.where(rows_any, ar_h, h).amin(dim=1)  # (P,)
    r1 = torch.where(rows_any, ar_h, -1).amax(dim=1)
    c0 = torch.where(cols_any, ar_w, w).amin(dim=1)
    c1 = torch.where(cols_any, ar_w, -1).amax(dim=1)
    count = masks.sum(dim=(1, 2)).clamp(min=1).float()
    cy = (masks.sum(dim=2).float() * ar_h).sum(dim=1) / count
    cx = (masks.sum(dim=1).float() * ar_w).sum(dim=1) / count
    f, r, c = cells[0], cells[1].float(), cells[2].float()
    # from the cell's centre (c + 0.5) to the outer edge of the box's edge cells
    dist = torch.stack([c + 0.5 - c0[f], r + 0.5 - r0[f], c1[f] + 0.5 - c, r1[f] + 0.5 - r], 1)
    return torch.cat([dist.clamp(min=0.5).log(), torch.stack([cx[f] - c, cy[f] - r], 1)], 1)


def _sample_cells(
    pos_feats: torch.Tensor,
    masks: torch.Tensor,
    pos_fg: torch.Tensor,
    neg_feats: torch.Tensor,
    neg_fg: torch.Tensor,
    gen: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Cells to fit: every object cell, its ring (the 2 cells around it, where the box's
    edges are decided), every other moving cell (the hand or arm in the positive frames, the
    other objects and the hand in the negatives: what the mask must not take for the object,
    a few percent of a frame that random cells would rarely hit) and random cells.

    Args:
        pos_feats: ``(P, C, h, w)`` features of positive frames, ``masks`` ``(P, h, w) bool``
            their objects and ``pos_fg`` their foreground.
        neg_feats: ``(Q, C, h, w)`` features of negative frames, ``neg_fg`` their foreground.

    Returns:
        ``(features (K, C) float32, target (K, 7) float32)``: the mask target (0 or 1) and,
        on object cells, the regression targets of `_cell_targets` (NaN elsewhere).
    """
    share = CELLS_PER_FRAME / masks[0].numel()
    ring = F.max_pool2d(masks[:, None].float(), 5, stride=1, padding=2)[:, 0].bool() & ~masks
    pick_pos = masks | ring | pos_fg | (torch.rand(masks.shape, generator=gen) < share)
    pick_neg = neg_fg | (torch.rand(neg_fg.shape, generator=gen) < 4 * share)
    x = torch.cat(
        [pos_feats.permute(0, 2, 3, 1)[pick_pos], neg_feats.permute(0, 2, 3, 1)[pick_neg]]
    ).float()
    reg = torch.full((*masks.shape, 6), float("nan"))  # (P, h, w, 6): on object cells only
    cells = masks.nonzero(as_tuple=True)
    reg[cells] = _cell_targets(masks, cells)
    pos_y = torch.cat([masks[..., None].float(), reg], dim=-1)[pick_pos]  # (K_pos, 7)
    neg_y = torch.full((int(pick_neg.sum()), OUTPUTS), float("nan"))
    neg_y[:, 0] = 0.0
    return x, torch.cat([pos_y, neg_y])


def _loss(out: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """`extent_loss` on sampled cells: ``(K, 7)`` outputs and `_sample_cells` targets."""
    loss = _balanced_bce(out[:, 0], target[:, 0])
    obj = target[:, 0] > 0.5
    if obj.any():
        loss = loss + F.l1_loss(out[obj, 1:5], target[obj, 1:5])
        loss = loss + REGRESS_OFFSET * F.l1_loss(out[obj, 5:], target[obj, 5:])
    return loss


def _balanced_bce(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean BCE over object cells plus mean BCE over the other cells.

    The object covers ~1 % of a frame; weighting the two sets equally keeps the head from
    learning "never the object".
    """
    bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    obj = target > 0.5
    loss = bce[~obj].mean() if (~obj).any() else bce.sum() * 0
    if obj.any():
        loss = loss + bce[obj].mean()
    return loss


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    inter = (a & b).reshape(len(a), -1).sum(axis=1)
    union = (a | b).reshape(len(a), -1).sum(axis=1)
    return inter / np.maximum(union, 1)


# --------------------------------------------------------------------------------------------
# readout


def typical_size(head: ExtentHead) -> tuple[float, float] | None:
    """The object's typical ``(rows, cols)`` that the head was fitted with, or None."""
    rows, cols = (float(v) for v in head.box_cells)
    return (rows, cols) if rows > 0 else None


def readout_level(head: ExtentHead) -> float:
    """The hysteresis level a head reads out with: `WEAK_LEVEL`, or the lower level its
    held-out frames preferred (`choose_weak_level`; a head unsure of the whole object).

    Why not the calibrated level alone: it is calibrated on the training video's own
    frames, where the head is sure of the object; a new person's clothes or a new pose are
    less sure, and 0.3 joins them without spilling onto neighbours and shadows on the
    tabletop (docs/method.md, "Choosing the extent readout").
    """
    return min(WEAK_LEVEL, float(head.weak_level))


def choose_weak_level(prob: np.ndarray, peaks: np.ndarray, masks: np.ndarray) -> float:
    """The hysteresis level of `WEAK_LEVELS` whose parts best match the motion masks.

    A readout calibration on held-out positive frames, like the presence threshold's: a head
    that is unsure of some of the object (clothes that match the wall) needs a lower level to
    join them to what it is sure of; one that is sure of it all keeps a high level, which
    does not spill onto things next to the object.

    Args:
        prob: ``(K, h, w)`` the head's mask probabilities on held-out positive frames.
        peaks: ``(K, 2)`` ``(row, col)`` of their location maps' peaks.
        masks: ``(K, h, w) bool`` their motion masks (`object_masks`).

    Returns:
        The level with the best mean IoU (the highest of equals).
    """
    best, best_iou = WEAK_LEVELS[0], -1.0
    for level in WEAK_LEVELS:
        parts = [object_part(p, tuple(k), level) for p, k in zip(prob, peaks, strict=True)]
        pred = np.stack([np.zeros(masks.shape[1:], bool) if q is None else q for q in parts])
        iou = float(np.mean(_iou(pred, masks)))
        if iou > best_iou + 1e-9:
            best, best_iou = level, iou
    return best


def read_extent(
    logits: torch.Tensor,
    out: torch.Tensor,
    weak_level: float = MASK_LEVEL,
    size: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre and box of the object: its part of the head's mask at the location map's peak.

    The centre is the part's probability-weighted centroid and the box the part's extent
    (`object_part`). Where the head finds no part at the peak (a frame unlike the training
    video), the 3x3 cells around the peak say where the box and centroid are (the head's
    regression outputs, `ExtentHead`), clipped to the frame (the box) and to the box (the
    centre).

    Args:
        logits: ``(N, h, w)`` location logits.
        out: ``(N, 7, h, w)`` `ExtentHead` outputs.
        weak_level: The head's hysteresis level (`readout_level`).
        size: The object's typical ``(rows, cols)`` that the hysteresis may not outgrow
            (`object_part`).

    Returns:
        ``(centre (N, 2), box (N, 4), found (N,) bool)`` in z: the centre ``(u, v)``, the box
        edges ``(u0, v0, u1, v1)``, and whether a mask part was found at the peak.
    """
    n = logits.shape[0]
    peak = logits.reshape(n, -1).argmax(dim=1).numpy() if n else np.zeros(0, dtype=np.int64)
    return read_extent_at(peak, out.float().numpy(), weak_level, size)
