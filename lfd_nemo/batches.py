"""Training data of a detector: held-out chunks and the minibatches of paper section III-C.

The frames of every video are one uint8 tensor (decoded and resized once). Validation frames
are contiguous chunks that no training pair touches, so a restart is judged on frames it never
trained on.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch

from lfd_nemo.train_config import TrainConfig
from lfd_nemo.video import Video

logger = logging.getLogger(__name__)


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


class TrainingData:
    """Decoded frames as one uint8 tensor per video, and the train / validation index sets."""

    def __init__(self, pos: Video, negs: list[Video], cfg: TrainConfig) -> None:
        self.pos = torch.from_numpy(np.ascontiguousarray(pos.frames))  # (N, h, w, 3) uint8
        self.negs = [torch.from_numpy(np.ascontiguousarray(v.frames)) for v in negs]
        self.cfg = cfg
        n = len(pos)
        val = val_mask(n, cfg.val_fraction)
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
        train.negatives = [
            i if len(i) else np.arange(len(v)) for i, v in zip(train.negatives, negs, strict=True)
        ]
        valid.negatives = [
            i if len(i) else np.arange(len(v)) for i, v in zip(valid.negatives, negs, strict=True)
        ]
        self.train, self.valid = train, valid

    def _negative_frames(self, split: Split, count: int, gen: torch.Generator) -> torch.Tensor:
        if self.cfg.negative_sampling == "video":
            which = torch.randint(len(self.negs), (count,), generator=gen).tolist()
        else:
            sizes = torch.tensor([len(i) for i in split.negatives], dtype=torch.float64)
            which = torch.multinomial(sizes, count, replacement=True, generator=gen).tolist()
        frames = []
        for v in which:
            idx = split.negatives[v]
            frames.append(self.negs[v][int(idx[torch.randint(len(idx), (1,), generator=gen)])])
        return torch.stack(frames)

    def batch(self, split: Split, b: int, gen: torch.Generator) -> torch.Tensor:
        """``(5 b, h, w, 3) uint8``: b consecutive pairs, b distant pairs, b negatives."""
        c = split.consecutive[torch.randint(len(split.consecutive), (b,), generator=gen).numpy()]
        d = split.distant[torch.randint(len(split.distant), (b,), generator=gen).numpy()]
        pos_idx = torch.from_numpy(np.concatenate([c[:, 0], c[:, 1], d[:, 0], d[:, 1]]))
        return torch.cat([self.pos[pos_idx], self._negative_frames(split, b, gen)])
