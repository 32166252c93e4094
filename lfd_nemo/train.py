"""Training a NEMO detector from a positive and negative videos (paper section III-C).

Minibatches are as in the paper: ``b`` consecutive pairs, ``b`` pairs ``d in [d_min, d_max]``
apart and ``b`` negatives, with the presence loss over all ``2 b^2`` positive-negative pairs.
Random restarts are selected by successive halving on the loss of held-out frames (chunks of
the videos no training pair touches); the surviving run keeps its best checkpoint by that
validation loss. At the end a presence threshold is calibrated from positive vs negative
frames.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lfd_nemo import __version__
from lfd_nemo.detector import READOUTS, Detector
from lfd_nemo.errors import InputError
from lfd_nemo.losses import nemo_losses
from lfd_nemo.model import (
    SpatialEncoder,
    autocast,
    resolve_precision,
    soft_argmax,
    spatial_softmax,
    to_input,
)
from lfd_nemo.video import Video, file_digest, read_video, require_frames, resize_frames, video_size

logger = logging.getLogger(__name__)

StepCallback = Callable[[int, int, dict[str, float]], None]


@dataclass
class TrainConfig:
    """Training configuration; its fields are the keys of a task YAML's ``detector:`` section."""

    height: int = 60  # network input height, px (frames are resized to it)
    width: int | None = None  # network input width, px; None: from the video's aspect ratio
    depth: int = 4  # residual blocks (paper: 8)
    channels: int = 16  # channels per block (paper: 32)
    batch_size: int = 10  # b: consecutive pairs, distant pairs and negatives per step
    d_min: int = 50  # shortest frame distance of a variation pair, frames
    d_max: int = 100  # longest frame distance of a variation pair, frames
    beta: float = 10.0  # variation scale, 1 / z units
    w_variation: float = 2.0  # weight of the variation loss (paper 2)
    w_slowness: float = 10.0  # weight of the slowness loss (paper 10)
    w_presence: float = 5.0  # weight of the presence loss (paper 1; 5 measured better)
    noise_std: float = 1e-5  # Gaussian noise added to z for stable gradients, z units
    lr: float = 1e-3  # Adam learning rate
    grad_clip: float = 1.0  # max global gradient norm; 0 disables clipping
    lr_schedule: str = "cosine"  # "constant", or "cosine" decay to lr / 10 over `steps`
    ema: float = 0.95  # decay of the weight average that is validated and kept; 0: off
    augment: float = 0.0  # photometric jitter of training frames: gain 1 +- a per channel
    steps: int = 200  # optimiser steps of the run that survives the restarts
    restarts: int = 4  # random restarts, halved every rung (1: no restarts)
    rung_steps: int = 40  # steps of the first halving rung; doubles every rung
    val_fraction: float = 0.2  # share of each video held out for validation (chunks)
    val_every: int = 25  # steps between validation checks of the surviving run
    time_budget: float | None = None  # wall-clock cap on training, s; None: no cap
    negative_sampling: str = "video"  # "video": each negative video equally likely; "frame"
    readout: str = "global"  # location readout: "global" (paper), "local" or "argmax"
    readout_radius: int = 2  # window half-size of the local readout, network cells
    precision: str = "auto"  # "auto" (bf16 where the CPU supports it), "bf16" or "fp32"
    seed: int = 0  # seeds initialisation and minibatch sampling

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise `InputError` naming the first field whose value is not allowed."""

        def bad(field: str, allowed: str) -> InputError:
            return InputError(
                f"detector config '{field}' = {getattr(self, field)!r} is invalid: {allowed}"
            )

        for f in ("height", "depth", "channels", "batch_size", "steps", "restarts", "rung_steps"):
            if not isinstance(getattr(self, f), int) or getattr(self, f) < 1:
                raise bad(f, "use a positive integer")
        if self.width is not None and (not isinstance(self.width, int) or self.width < 1):
            raise bad("width", "use a positive integer or null")
        if not isinstance(self.d_min, int) or self.d_min < 1:
            raise bad("d_min", "use a positive integer")
        if not isinstance(self.d_max, int) or self.d_max < self.d_min:
            raise bad("d_max", f"use an integer >= d_min ({self.d_min})")
        for f in ("beta", "w_variation", "w_slowness", "w_presence", "noise_std", "grad_clip"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0:
                raise bad(f, "use a number >= 0")
        if isinstance(self.lr, bool) or not isinstance(self.lr, int | float) or not self.lr > 0:
            raise bad("lr", "use a number > 0")
        if not isinstance(self.val_fraction, int | float) or not 0 <= self.val_fraction < 0.5:
            raise bad("val_fraction", "use a number in [0, 0.5)")
        if not isinstance(self.val_every, int) or self.val_every < 1:
            raise bad("val_every", "use a positive integer")
        if self.time_budget is not None and (
            not isinstance(self.time_budget, int | float) or not self.time_budget > 0
        ):
            raise bad("time_budget", "use seconds > 0 or null")
        if self.lr_schedule not in ("constant", "cosine"):
            raise bad("lr_schedule", "use 'constant' or 'cosine'")
        if (
            isinstance(self.ema, bool)
            or not isinstance(self.ema, int | float)
            or not (0 <= self.ema < 1)
        ):
            raise bad("ema", "use a number in [0, 1)")
        if (
            isinstance(self.augment, bool)
            or not isinstance(self.augment, int | float)
            or not (0 <= self.augment < 1)
        ):
            raise bad("augment", "use a number in [0, 1)")
        if self.negative_sampling not in ("video", "frame"):
            raise bad("negative_sampling", "use 'video' or 'frame'")
        if self.readout not in READOUTS:
            raise bad("readout", f"use one of {', '.join(READOUTS)}")
        if not isinstance(self.readout_radius, int) or self.readout_radius < 0:
            raise bad("readout_radius", "use an integer >= 0")
        if self.precision not in ("auto", "bf16", "fp32"):
            raise bad("precision", "use 'auto', 'bf16' or 'fp32'")
        if not isinstance(self.seed, int):
            raise bad("seed", "use an integer")

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> TrainConfig:
        """Build from a mapping (the YAML ``detector:`` section); unknown keys are errors."""
        d = dict(d or {})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise InputError(
                f"unknown detector config key(s) {', '.join(map(repr, unknown))}: "
                f"allowed keys are {', '.join(sorted(known))}"
            )
        for k in (
            "beta",
            "w_variation",
            "w_slowness",
            "w_presence",
            "noise_std",
            "lr",
            "ema",
            "augment",
        ):
            if isinstance(d.get(k), int) and not isinstance(d.get(k), bool):
                d[k] = float(d[k])
        return cls(**d)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict that `from_dict` turns back into an equal config."""
        return dataclasses.asdict(self)

    def input_size(self, original_size: tuple[int, int]) -> tuple[int, int]:
        """``(height, width)`` of the network input for frames of ``(width, height)``."""
        if self.width is not None:
            return self.height, self.width
        w, h = original_size
        return self.height, max(1, round(self.height * w / h))


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch globally (initialisation); return a generator for minibatch sampling."""
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


# --------------------------------------------------------------------------------------------
# data


def _load(video: str | Path | Video, size: tuple[int, int] | None, role: str) -> Video:
    if isinstance(video, Video):
        if size is not None and video.size != size:
            return Video(
                resize_frames(video.frames, size), video.original_size, video.fps, video.path
            )
        return video
    try:
        return read_video(video, size)
    except InputError as err:
        raise InputError(f"{role}: {err}") from err


def _content_hash(video: str | Path | Video) -> str:
    if isinstance(video, Video):
        h = hashlib.sha256(np.ascontiguousarray(video.frames).tobytes())
        return "frames:" + h.hexdigest()
    return "file:" + file_digest(video)


def _val_mask(n: int, fraction: float, chunks: int = 10) -> np.ndarray:
    """``(n,)`` bool: evenly spaced contiguous chunks holding ~`fraction` of the frames."""
    mask = np.zeros(n, dtype=bool)
    k = round(fraction * chunks)
    if k == 0 or n < chunks:
        return mask
    bounds = np.linspace(0, n, chunks + 1).astype(int)
    for c in np.linspace(0, chunks - 1, k + 2)[1:-1].round().astype(int):
        mask[bounds[c] : bounds[c + 1]] = True
    return mask


def _pairs(ok: np.ndarray, dists: range) -> np.ndarray:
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
class _Split:
    """Index sets of one part (train or validation) of the data."""

    consecutive: np.ndarray  # (M, 2) positive frame pairs (t, t + 1)
    distant: np.ndarray  # (M, 2) positive frame pairs (t, t + d)
    negatives: list[np.ndarray]  # per negative video, allowed frame indices


class _Data:
    """Decoded frames as one uint8 tensor per video, and the train / validation index sets."""

    def __init__(self, pos: Video, negs: list[Video], cfg: TrainConfig) -> None:
        self.pos = torch.from_numpy(np.ascontiguousarray(pos.frames))  # (N, h, w, 3) uint8
        self.negs = [torch.from_numpy(np.ascontiguousarray(v.frames)) for v in negs]
        self.cfg = cfg
        n = len(pos)
        val = _val_mask(n, cfg.val_fraction)
        train = _Split(
            _pairs(~val, range(1, 2)),
            _pairs(~val, range(cfg.d_min, cfg.d_max + 1)),
            [np.nonzero(~_val_mask(len(v), cfg.val_fraction))[0] for v in negs],
        )
        chunk = (
            int(np.diff(np.nonzero(np.diff(np.r_[0, val.astype(int), 0]))[0])[0])
            if val.any()
            else 0
        )
        d_hi = min(cfg.d_max, chunk - 1)
        d_lo = min(cfg.d_min, d_hi)
        valid = _Split(
            _pairs(val, range(1, 2)),
            _pairs(val, range(max(d_lo, 1), d_hi + 1)) if d_hi >= 1 else np.zeros((0, 2), int),
            [np.nonzero(_val_mask(len(v), cfg.val_fraction))[0] for v in negs],
        )
        if len(train.distant) == 0 or not val.any() or len(valid.distant) == 0:
            if val.any():
                logger.warning("video too short to hold out frames; validating on training frames")
            everything = np.ones(n, dtype=bool)
            train = _Split(
                _pairs(everything, range(1, 2)),
                _pairs(everything, range(cfg.d_min, cfg.d_max + 1)),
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

    def _negative_frames(self, split: _Split, count: int, gen: torch.Generator) -> torch.Tensor:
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

    def batch(self, split: _Split, b: int, gen: torch.Generator) -> torch.Tensor:
        """``(5 b, h, w, 3) uint8``: b consecutive pairs, b distant pairs, b negatives."""
        c = split.consecutive[torch.randint(len(split.consecutive), (b,), generator=gen).numpy()]
        d = split.distant[torch.randint(len(split.distant), (b,), generator=gen).numpy()]
        pos_idx = torch.from_numpy(np.concatenate([c[:, 0], c[:, 1], d[:, 0], d[:, 1]]))
        return torch.cat([self.pos[pos_idx], self._negative_frames(split, b, gen)])


def _losses(
    model: SpatialEncoder,
    frames: torch.Tensor,
    b: int,
    cfg: TrainConfig,
    precision: str,
    gen: torch.Generator | None = None,
    augment: float = 0.0,
) -> dict[str, torch.Tensor]:
    x = to_input(frames)  # (5b, 3, h, w) uint8
    if augment > 0:
        # per-frame colour gain and brightness shift: the test scene's light is not the
        # training videos' light
        n = x.shape[0]
        gain = 1 + augment * (2 * torch.rand(n, 3, 1, 1, generator=gen) - 1)
        shift = 64 * augment * (2 * torch.rand(n, 1, 1, 1, generator=gen) - 1)
        x = (x.float() * gain + shift).clamp_(0, 255)
    with autocast(precision):
        logits = model(x)  # (5b, h, w)
    z = soft_argmax(spatial_softmax(logits.float()))  # (5b, 2)
    if cfg.noise_std > 0:  # paper III-C: noise on z for a stable gradient of the norm
        z = z + cfg.noise_std * torch.randn(z.shape, generator=gen)
    return nemo_losses(
        (z[:b], z[b : 2 * b]),
        (z[2 * b : 3 * b], z[3 * b : 4 * b]),
        logits[2 * b : 4 * b],
        logits[4 * b :],
        beta=cfg.beta,
        w_variation=cfg.w_variation,
        w_slowness=cfg.w_slowness,
        w_presence=cfg.w_presence,
    )


# --------------------------------------------------------------------------------------------
# runs


class _Run:
    """One random restart: a model, its optimiser, its loss history and best checkpoint."""

    def __init__(self, index: int, cfg: TrainConfig, precision: str) -> None:
        torch.manual_seed(cfg.seed * 1000 + index)
        self.index = index
        self.model = SpatialEncoder(cfg.depth, cfg.channels).to(memory_format=torch.channels_last)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)
        # Polyak/EMA weights: the raw weights wander from step to step (issue 2), their
        # average is what gets validated and kept.
        self.average = copy.deepcopy(self.model) if cfg.ema > 0 else self.model
        self.gen = torch.Generator().manual_seed(cfg.seed * 1000 + index + 1)
        self.cfg = cfg
        self.precision = precision
        self.steps = 0
        self.history: dict[str, list[float]] = {
            "variation": [],
            "slowness": [],
            "presence": [],
            "total": [],
        }
        self.val_history: list[tuple[int, float]] = []
        self.best_val = math.inf
        self.best_state: dict[str, torch.Tensor] | None = None
        self.best_step = 0
        self.failed = False

    def step(self, data: _Data) -> dict[str, float]:
        self.model.train()
        frames = data.batch(data.train, self.cfg.batch_size, self.gen)
        terms = _losses(
            self.model,
            frames,
            self.cfg.batch_size,
            self.cfg,
            self.precision,
            self.gen,
            augment=self.cfg.augment,
        )
        self.opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        if self.cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
        if self.cfg.lr_schedule == "cosine":
            progress = min(1.0, self.steps / max(1, self.cfg.steps))
            scale = 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * progress))
            for group in self.opt.param_groups:
                group["lr"] = self.cfg.lr * scale
        self.opt.step()
        self.steps += 1
        if self.average is not self.model:
            # warm-up: average over the steps so far while they are fewer than 1 / (1 - ema)
            decay = min(self.cfg.ema, self.steps / (self.steps + 1))
            with torch.no_grad():
                for a, p in zip(self.average.parameters(), self.model.parameters(), strict=True):
                    a.lerp_(p, 1 - decay)
                for a, b in zip(self.average.buffers(), self.model.buffers(), strict=True):
                    a.copy_(b)
        values = {k: float(v.detach()) for k, v in terms.items()}
        for k, v in values.items():
            self.history[k].append(v)
        return values

    @torch.no_grad()
    def validate(self, val_batches: list[torch.Tensor]) -> float:
        """Mean total loss on fixed held-out batches (eval mode); keeps the best checkpoint."""
        self.average.eval()
        gen = torch.Generator().manual_seed(12345)
        try:
            loss = float(
                np.mean(
                    [
                        float(
                            _losses(
                                self.average, f, self.cfg.batch_size, self.cfg, self.precision, gen
                            )["total"]
                        )
                        for f in val_batches
                    ]
                )
            )
        except FloatingPointError:
            loss = math.inf
        self.val_history.append((self.steps, loss))
        if loss < self.best_val:
            self.best_val = loss
            self.best_step = self.steps
            self.best_state = copy.deepcopy(self.average.state_dict())
        return loss


# --------------------------------------------------------------------------------------------
# calibration


def calibrate_threshold(pos_conf: np.ndarray, neg_conf: np.ndarray) -> tuple[float, float]:
    """Threshold on confidence that best separates positive from negative frames.

    Maximises balanced accuracy ``(TPR + TNR) / 2`` over midpoints between sorted values.

    Args:
        pos_conf: ``(P,)`` confidences of positive-video frames.
        neg_conf: ``(Q,)`` confidences of negative frames.

    Returns:
        ``(threshold, balanced_accuracy)``.
    """
    values = np.unique(np.concatenate([pos_conf, neg_conf]).astype(np.float64))
    cands = np.concatenate([[values[0] - 1.0], (values[1:] + values[:-1]) / 2, [values[-1] + 1.0]])
    tpr = (pos_conf[None, :] >= cands[:, None]).mean(axis=1)
    tnr = (neg_conf[None, :] < cands[:, None]).mean(axis=1)
    bal = (tpr + tnr) / 2
    i = int(np.argmax(bal))
    return float(cands[i]), float(bal[i])


def _even(n: int, k: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, k)).round().astype(int))


# --------------------------------------------------------------------------------------------
# public API


def train_detector(
    positive: str | Path | Video,
    negatives: Sequence[str | Path | Video],
    config: TrainConfig | None = None,
    *,
    on_step: StepCallback | None = None,
) -> Detector:
    """Train a detector of the object that moves in `positive` and is absent from `negatives`.

    Args:
        positive: Video (path or decoded) of the object being moved around.
        negatives: Videos of the same scene without the object (at least one).
        config: Training configuration; defaults to `TrainConfig()`.
        on_step: Called after every optimiser step as ``on_step(step, total, losses)``.

    Returns:
        The trained `Detector`; its metadata holds the config, loss curves, validation
        losses, seconds, calibration and library version.

    Raises:
        InputError: Missing or undecodable videos, a positive video shorter than
            ``d_max + 1`` frames, or a negative identical to the positive.
        KeyboardInterrupt: Interrupted before any model was validated (otherwise the best
            model so far is returned).
    """
    cfg = config or TrainConfig()
    cfg.validate()
    if not negatives:
        raise InputError("no negative video given: pass at least one video without the object")
    t0 = time.perf_counter()
    precision = resolve_precision(cfg.precision)
    original = positive.original_size if isinstance(positive, Video) else video_size(positive)
    size = cfg.input_size(original)
    pos = _load(positive, size, "positive video")
    require_frames(pos, cfg.d_max + 1, "positive video")
    negs = [_load(v, size, "negative video") for v in negatives]
    pos_hash = _content_hash(positive)
    for v in negatives:
        if _content_hash(v) == pos_hash:
            name = v.path if isinstance(v, Video) else v
            raise InputError(
                f"negative video '{name}' has the same content as the positive video: "
                f"pass a video without the object"
            )
    data = _Data(pos, negs, cfg)
    gen = seed_everything(cfg.seed)
    val_batches = [data.batch(data.valid, cfg.batch_size, gen) for _ in range(4)]

    runs = [_Run(i, cfg, precision) for i in range(cfg.restarts)]
    # Successive halving: rung r trains the survivors to rung_steps * 2^r steps each.
    rungs: list[int] = []
    n, target = cfg.restarts, cfg.rung_steps
    while n > 1 and target < cfg.steps:
        rungs.append(target)
        n, target = (n + 1) // 2, target * 2
    total = 0
    n, prev = cfg.restarts, 0
    for target in rungs:
        total += n * (target - prev)
        n, prev = (n + 1) // 2, target
    total += cfg.steps - prev
    done = 0
    interrupted = False
    out_of_time = False

    def over_budget() -> bool:
        return cfg.time_budget is not None and time.perf_counter() - t0 > cfg.time_budget

    def advance(run: _Run, until: int, validate_every: int | None) -> None:
        nonlocal done, out_of_time
        while run.steps < until and not run.failed:
            try:
                values = run.step(data)
            except FloatingPointError as err:
                logger.warning("restart %d stopped at step %d: %s", run.index, run.steps, err)
                run.failed = True
                break
            done += 1
            if on_step is not None:
                on_step(done, total, values)
            if validate_every and run.steps % validate_every == 0:
                run.validate(val_batches)
            if over_budget():
                out_of_time = True
                break

    try:
        alive = runs
        for target in rungs:
            for run in alive:
                advance(run, target, None)
                if not run.failed:
                    run.validate(val_batches)
                if out_of_time:
                    break
            alive = sorted(
                alive, key=lambda r: (r.failed, r.best_val if r.val_history else math.inf)
            )
            logger.info(
                "rung %d steps: val %s",
                target,
                ", ".join(f"#{r.index}={r.best_val:.3f}" for r in alive if r.val_history),
            )
            if out_of_time:
                break
            alive = alive[: (len(alive) + 1) // 2]
        best = alive[0]
        if not out_of_time:
            advance(best, cfg.steps, cfg.val_every)
            if not best.failed and (not best.val_history or best.val_history[-1][0] != best.steps):
                best.validate(val_batches)
    except KeyboardInterrupt:
        interrupted = True
        candidates = [r for r in runs if r.best_state is not None]
        if not candidates:
            raise
        best = min(candidates, key=lambda r: r.best_val)
        logger.warning(
            "interrupted: keeping the best model so far (restart %d, step %d)",
            best.index,
            best.best_step,
        )

    if best.best_state is None:
        raise FloatingPointError("training diverged in every restart; lower lr or w_presence")
    train_seconds = time.perf_counter() - t0
    model = SpatialEncoder(cfg.depth, cfg.channels)
    model.load_state_dict(best.best_state)
    detector = Detector(
        model,
        size,
        0.0,
        readout=cfg.readout,
        readout_radius=cfg.readout_radius,
        precision=precision,
    )

    # Presence threshold from positive vs negative frames (evenly spaced, at most 300 each).
    pos_conf = detector.detect(pos.frames[_even(len(pos), 300)]).confidence
    neg_frames = np.concatenate([v.frames[_even(len(v), max(1, 300 // len(negs)))] for v in negs])
    neg_conf = detector.detect(neg_frames).confidence
    detector.threshold, balanced = calibrate_threshold(pos_conf, neg_conf)

    seconds = time.perf_counter() - t0
    detector.metadata.update(
        config=cfg.to_dict(),
        version=__version__,
        seconds=round(seconds, 3),
        train_seconds=round(train_seconds, 3),
        precision=precision,
        interrupted=interrupted,  # Ctrl-C: the best model so far, not a finished one
        out_of_time=out_of_time,  # stopped by `time_budget`: finished, as configured
        losses={k: [round(x, 6) for x in v] for k, v in best.history.items()},
        val_losses=[[s, round(v, 6)] for s, v in best.val_history],
        best_step=best.best_step,
        best_restart=best.index,
        restarts={
            str(r.index): {
                "steps": r.steps,
                "best_val": r.best_val if math.isfinite(r.best_val) else None,
            }
            for r in runs
        },
        calibration={
            "balanced_accuracy": round(balanced, 4),
            "positive_confidence_median": float(np.median(pos_conf)),
            "negative_confidence_median": float(np.median(neg_conf)),
        },
        input_size=list(size),
        original_size=list(original),
    )
    logger.info(
        "trained in %.1f s (best restart %d at step %d, val %.4f, threshold %.3f)",
        seconds,
        best.index,
        best.best_step,
        best.best_val,
        detector.threshold,
    )
    return detector
