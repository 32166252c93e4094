"""Training data of a detector: held-out chunks and the minibatches of paper section III-C.

The frames of every video are one uint8 tensor (decoded and resized once). Validation frames
are contiguous chunks that no training pair touches, so a restart is judged on frames it never
trained on.

Clutter (``TrainConfig.clutter``, an extension of the paper): each training video shows one
object, but a task's demonstrations end with every object side by side. So a share of the
training samples get the small things of a random negative frame (another object at rest,
not the arm) pasted in: its connected parts of at most `MAX_BLOB` of the frame that differ
from that video's static background (the median frame), wherever the sample's own
foreground is not. A positive pair gets the same pastes in both frames, a still distractor
next to the moving object; a negative gets its own. No label is used: the masks come from
the videos alone. Off by default (``clutter: 0``; docs/method.md has the measurement).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch

from lfd_nemo.train_config import TrainConfig
from lfd_nemo.video import Video

logger = logging.getLogger(__name__)

FOREGROUND_LEVEL = 30  # a foreground pixel differs from the background by more (0-255, any channel)
MAX_FOREGROUND = 0.3  # frames with more foreground than this share are not used for clutter
MAX_BLOB = 0.04  # larger connected foreground parts (the arm, what it holds) are not pasted
BACKGROUND_FRAMES = 200  # frames whose median is the static background


def foreground_masks(frames: np.ndarray) -> np.ndarray:
    """Where each frame differs from its video's static background (the per-pixel median).

    Args:
        frames: ``(N, h, w, 3) uint8``, one video from a fixed camera.

    Returns:
        ``(N, h, w) bool``, dilated by one pixel so edges and shadows come along. A frame whose
        foreground covers more than `MAX_FOREGROUND` of it (a moving camera, a light change:
        the median is no background there) gets an empty mask.
    """
    n = frames.shape[0]
    idx = np.unique(np.linspace(0, n - 1, min(n, BACKGROUND_FRAMES)).round().astype(int))
    background = np.median(frames[idx], axis=0).astype(np.int16)  # (h, w, 3)
    masks = np.empty(frames.shape[:3], dtype=bool)
    for i in range(n):  # per frame: an int16 copy of the whole video would be large
        diff = np.abs(frames[i].astype(np.int16) - background).max(axis=-1) > FOREGROUND_LEVEL
        # opening drops compression speckle; dilation brings back the edges
        m = cv2.morphologyEx(diff.astype(np.uint8), cv2.MORPH_OPEN, np.ones((2, 2), np.uint8))
        masks[i] = cv2.dilate(m, np.ones((3, 3), np.uint8)) > 0
    masks[masks.reshape(n, -1).mean(axis=1) > MAX_FOREGROUND] = False
    return masks


def small_parts(masks: np.ndarray) -> np.ndarray:
    """The connected parts of each ``(N, h, w)`` mask up to `MAX_BLOB` of the frame.

    That keeps things at rest and drops the arm and what it carries: the demonstrations'
    first and last frames, where clutter matters, show no hand.
    """
    out = np.zeros_like(masks)
    for i in np.flatnonzero(masks.reshape(len(masks), -1).any(axis=1)):
        _, labels, stats, _ = cv2.connectedComponentsWithStats(
            masks[i].astype(np.uint8), connectivity=8
        )
        keep = stats[:, cv2.CC_STAT_AREA] <= MAX_BLOB * masks[i].size
        keep[0] = False  # label 0 is the background
        out[i] = keep[labels]
    return out


def val_mask(n: int, fraction: float, chunks: int = 10) -> np.ndarray:
    """``(n,)`` bool: evenly spaced contiguous chunks holding ~`fraction` of the frames."""
    mask = np.zeros(n, dtype=bool)
    k = round(fraction * chunks)
    if k == 0 or n < chunks:
        return mask
    bounds = np.linspace(0, n, chunks + 1).astype(int)
    for c in np.linspace(0, chunks - 1, k + 2)[1:-1].round().astype(int):
        mask[bounds[c] : bounds[c + 1]] = True
    return mask


def pairs(ok: np.ndarray, dists: range) -> np.ndarray:
    """``(M, 2)`` int64 ``(t, t + d)`` with both frames allowed by the ``(n,)`` mask `ok`."""
    n = ok.shape[0]
    out = []
    for d in dists:
        if d >= n:
            break
        t = np.nonzero(ok[: n - d] & ok[d:])[0]
        out.append(np.stack([t, t + d], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 2), dtype=np.int64)


@dataclass
class Split:
    """Index sets of one part (train or validation) of the data."""

    consecutive: np.ndarray  # (M, 2) positive frame pairs (t, t + 1)
    distant: np.ndarray  # (M, 2) positive frame pairs (t, t + d)
    negatives: list[np.ndarray]  # per negative video, allowed frame indices
    # (K, 2) (video, frame) of those negatives with something to paste (filled with clutter)
    clutter_pool: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))


class TrainingData:
    """Decoded frames as one uint8 tensor per video, and the train / validation index sets."""

    def __init__(
        self,
        pos: Video,
        negs: list[Video],
        cfg: TrainConfig,
        targets: np.ndarray | None = None,
    ) -> None:
        """``targets``: `pos`'s motion targets where already computed (`lfd_nemo.sizing`)."""
        self.pos = torch.from_numpy(np.ascontiguousarray(pos.frames))  # (N, h, w, 3) uint8
        self.negs = [torch.from_numpy(np.ascontiguousarray(v.frames)) for v in negs]
        self.cfg = cfg
        n = len(pos)
        val = val_mask(n, cfg.val_fraction)
        self.val = val  # (N,) bool: positive frames held out for validation
        train = Split(
            pairs(~val, range(1, 2)),
            pairs(~val, range(cfg.d_min, cfg.d_max + 1)),
            [np.nonzero(~val_mask(len(v), cfg.val_fraction))[0] for v in negs],
        )
        chunk = (
            int(np.diff(np.nonzero(np.diff(np.r_[0, val.astype(int), 0]))[0])[0])
            if val.any()
            else 0
        )
        d_hi = min(cfg.d_max, chunk - 1)
        d_lo = min(cfg.d_min, d_hi)
        valid = Split(
            pairs(val, range(1, 2)),
            pairs(val, range(max(d_lo, 1), d_hi + 1)) if d_hi >= 1 else np.zeros((0, 2), int),
            [np.nonzero(val_mask(len(v), cfg.val_fraction))[0] for v in negs],
        )
        if len(train.distant) == 0 or not val.any() or len(valid.distant) == 0:
            if val.any():
                logger.warning("video too short to hold out frames; validating on training frames")
            everything = np.ones(n, dtype=bool)
            train = Split(
                pairs(everything, range(1, 2)),
                pairs(everything, range(cfg.d_min, cfg.d_max + 1)),
                [np.arange(len(v)) for v in negs],
            )
            valid = train
            self.val = np.zeros(n, dtype=bool)
        train.negatives = [
            i if len(i) else np.arange(len(v)) for i, v in zip(train.negatives, negs, strict=True)
        ]
        valid.negatives = [
            i if len(i) else np.arange(len(v)) for i, v in zip(valid.negatives, negs, strict=True)
        ]
        self.train, self.valid = train, valid
        # (N, h, w) uint8 motion targets of the extent head (lfd_nemo.extent), when it trains
        # with the network: batches then carry them as a fourth channel of the frames
        self.targets: torch.Tensor | None = None
        if cfg.extent and cfg.w_extent > 0:
            if targets is None:
                from lfd_nemo.motion import motion_targets

                targets = motion_targets(pos.frames, [v.frames for v in negs])
            self.targets = torch.from_numpy(targets)
        self.pos_masks: torch.Tensor | None = None  # (N, h, w) foreground of each video
        self.neg_masks: list[torch.Tensor] = []
        self.neg_parts: list[torch.Tensor] = []  # ... its small parts, what gets pasted
        if cfg.clutter > 0:
            self._prepare_clutter()

    def _prepare_clutter(self) -> None:
        self.pos_masks = torch.from_numpy(foreground_masks(self.pos.numpy()))
        full = [foreground_masks(v.numpy()) for v in self.negs]
        self.neg_masks = [torch.from_numpy(m) for m in full]
        self.neg_parts = [torch.from_numpy(small_parts(m)) for m in full]
        for split in (self.train, self.valid):
            pool = [
                np.stack([np.full(len(idx), v), idx], axis=1)[
                    self.neg_parts[v][torch.from_numpy(idx)].flatten(1).any(dim=1).numpy()
                ]
                for v, idx in enumerate(split.negatives)
            ]
            if pool:
                split.clutter_pool = np.concatenate(pool)
        if len(self.train.clutter_pool) == 0:
            logger.warning("clutter: no negative frame has a usable foreground; training without")

    def _paste_clutter(
        self,
        frames: torch.Tensor,
        masks: torch.Tensor,
        b: int,
        gen: torch.Generator,
        pool: np.ndarray,
    ) -> torch.Tensor:
        """Paste random negatives' small foreground parts behind the batch's own foreground.

        A share ``cfg.clutter`` of the samples (positive pairs and negatives) gets 1 to
        ``cfg.clutter_max`` pastes; both frames of a positive pair get the same ones.
        """
        n_pairs = 2 * b
        samples = n_pairs + (frames.shape[0] - 4 * b)  # positive pairs, then negatives
        chosen = torch.rand(samples, generator=gen) < self.cfg.clutter
        count = torch.randint(1, self.cfg.clutter_max + 1, (samples,), generator=gen)
        src = pool[
            torch.randint(len(pool), (samples, self.cfg.clutter_max), generator=gen)
            .flatten()
            .numpy()
        ].reshape(samples, self.cfg.clutter_max, 2)
        # frames are [c0, c1, d0, d1, neg]: pair k of c is (k, b + k), of d is (2b + k, 3b + k)
        k = torch.arange(b)
        frame_sample = torch.cat([k, k, b + k, b + k, n_pairs + torch.arange(len(frames) - 4 * b)])
        out = frames.clone()
        for i in torch.nonzero(chosen[frame_sample]).flatten().tolist():
            sample = int(frame_sample[i])
            for v, t in src[sample, : int(count[sample])]:
                paste = self.neg_parts[v][t] & ~masks[i]
                out[i][paste, :3] = self.negs[v][t][paste]
                if out.shape[-1] == 4:  # a pasted thing is not the object
                    out[i][paste, 3] = 0
        return out

    def _negative_indices(self, split: Split, count: int, gen: torch.Generator) -> np.ndarray:
        if self.cfg.negative_sampling == "video":
            which = torch.randint(len(self.negs), (count,), generator=gen).tolist()
        else:
            sizes = torch.tensor([len(i) for i in split.negatives], dtype=torch.float64)
            which = torch.multinomial(sizes, count, replacement=True, generator=gen).tolist()
        out = []
        for v in which:
            idx = split.negatives[v]
            out.append((v, int(idx[torch.randint(len(idx), (1,), generator=gen)])))
        return np.array(out, dtype=np.int64).reshape(-1, 2)

    def negatives(self, split: Split, count: int, gen: torch.Generator) -> torch.Tensor:
        """``(count, h, w, 3 or 4) uint8`` negative frames, drawn as a batch draws its own
        (with a zero fourth channel when batches carry extent targets)."""
        idx = self._negative_indices(split, count, gen)
        return self._with_targets(torch.stack([self.negs[v][t] for v, t in idx]), None)

    def _with_targets(self, frames: torch.Tensor, pos_idx: torch.Tensor | None) -> torch.Tensor:
        """Frames with their extent targets as a fourth channel (0 for negatives), or as
        they are when the head does not train with the network."""
        if self.targets is None:
            return frames
        if pos_idx is None:
            target = torch.zeros(frames.shape[:3], dtype=torch.uint8)
        else:
            target = self.targets[pos_idx]
        return torch.cat([frames, target[..., None]], dim=-1)

    def batch(
        self, split: Split, b: int, gen: torch.Generator, clutter: bool = False
    ) -> torch.Tensor:
        """``(5 b, h, w, 3) uint8``: b consecutive pairs, b distant pairs, b negatives.

        When the extent head trains with the network, a fourth channel holds each frame's
        motion target (`lfd_nemo.extent.motion_targets`; 0 for negatives), so turns and
        mirrors move frames and targets alike.

        `clutter`: paste distractors into a share ``cfg.clutter`` of the samples (training
        batches only; a no-op when ``cfg.clutter`` is 0).
        """
        c = split.consecutive[torch.randint(len(split.consecutive), (b,), generator=gen).numpy()]
        d = split.distant[torch.randint(len(split.distant), (b,), generator=gen).numpy()]
        pos_idx = torch.from_numpy(np.concatenate([c[:, 0], c[:, 1], d[:, 0], d[:, 1]]))
        neg_idx = self._negative_indices(split, b, gen)
        negs = self._with_targets(torch.stack([self.negs[v][t] for v, t in neg_idx]), None)
        frames = torch.cat([self._with_targets(self.pos[pos_idx], pos_idx), negs])
        pool = split.clutter_pool
        if not clutter or self.pos_masks is None or len(pool) == 0:
            return frames
        masks = torch.cat(
            [self.pos_masks[pos_idx], torch.stack([self.neg_masks[v][t] for v, t in neg_idx])]
        )
        return self._paste_clutter(frames, masks, b, gen, pool)
