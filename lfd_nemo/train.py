"""Training a NEMO detector from a positive and negative videos (paper section III-C).

Minibatches are as in the paper: ``b`` consecutive pairs, ``b`` pairs ``d in [d_min, d_max]``
apart and ``b`` negatives, with the presence loss over all ``2 b^2`` positive-negative pairs.
Random restarts are selected by successive halving on the loss of held-out frames (chunks of
the videos no training pair touches); the surviving run keeps its best checkpoint by that
validation loss. Optionally (``distill_steps``, opt-in) the kept network is then fitted to
its own mirror-averaged logit maps (`distill_mirror_mean`). Then an extent head is fitted to
the positive video's motion masks (`lfd_nemo.extent`; ``extent``, on by default), so the
detector reports the object's centre and box. At the end a presence threshold is calibrated
from positive vs negative frames.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import logging
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from lfd_nemo import __version__
from lfd_nemo.agreement import AGREEMENT_MIN, motion_agreement, redraw_seed, self_check_note
from lfd_nemo.batches import TrainingData
from lfd_nemo.detector import Detector
from lfd_nemo.errors import InputError
from lfd_nemo.extent import ExtentFit, extent_loss, fit_extent_head
from lfd_nemo.losses import nemo_losses
from lfd_nemo.model import (
    SpatialEncoder,
    autocast,
    resolve_precision,
    soft_argmax,
    spatial_softmax,
    to_input,
)
from lfd_nemo.motion import evenly
from lfd_nemo.sizing import choose_input_size
from lfd_nemo.train_config import TrainConfig
from lfd_nemo.video import (
    Video,
    file_digest,
    read_video,
    require_frames,
    require_same_cameras,
    resize_frames,
    video_size,
)

__all__ = [
    "StepCallback",
    "TrainConfig",
    "calibrate_threshold",
    "seed_everything",
    "train_detector",
]

logger = logging.getLogger(__name__)

StepCallback = Callable[[int, int, dict[str, float]], None]


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch globally (initialisation); return a generator for minibatch sampling."""
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


# --------------------------------------------------------------------------------------------
# inputs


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


def _losses(
    model: SpatialEncoder,
    frames: torch.Tensor,
    b: int,
    cfg: TrainConfig,
    precision: str,
    gen: torch.Generator | None = None,
    augment: float = 0.0,
    flip: bool = False,
    rotate: bool = False,
) -> dict[str, torch.Tensor]:
    x = to_input(frames)  # (5b, 3, h, w) uint8, or (5b, 4, h, w) with extent targets
    if rotate and bool(torch.rand(1, generator=gen) < 0.5):
        # the whole minibatch turned by 90 degrees (a transpose; with the flips below, all
        # eight turns and mirrors): objects put down at any angle. The network has no
        # striding, so a (w, h) input is as good as an (h, w) one.
        x = x.transpose(-1, -2).contiguous(memory_format=torch.channels_last)
    if flip:
        x = _flip_pairs(x, b, gen)
    target = None
    if x.shape[1] == 4:  # the extent head's motion targets, turned and mirrored with the frames
        target = x[:, 3]  # (5b, h, w)
        x = x[:, :3].contiguous(memory_format=torch.channels_last)
    if augment > 0:
        # per-frame colour gain and brightness shift: the test scene's light is not the
        # training videos' light
        n = x.shape[0]
        gain = 1 + augment * (2 * torch.rand(n, 3, 1, 1, generator=gen) - 1)
        shift = 64 * augment * (2 * torch.rand(n, 1, 1, 1, generator=gen) - 1)
        x = (x.float() * gain + shift).clamp_(0, 255)
    with autocast(precision):
        features = model.features(x)  # (5b, C, h, w)
        logits = model.head(features)[:, 0].float()  # (5b, h, w)
        extent = None
        if target is not None and model.extent is not None:
            extent = extent_loss(model.extent(features), target)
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
        extent=extent,
        w_extent=cfg.w_extent,
    )


def _flip_pairs(x: torch.Tensor, b: int, gen: torch.Generator | None) -> torch.Tensor:
    """Mirror frames left-right and/or upside down at random, both frames of a pair alike.

    A pair's two frames share one flip, so the distance between their locations, which the
    slowness and variation losses see, is the same as without it; negatives flip on their own.
    """
    per_pair = torch.rand(2, 2 * b, generator=gen) < 0.5  # (horizontal, vertical) per pair
    own = torch.rand(2, x.shape[0] - 4 * b, generator=gen) < 0.5
    # frames are [c0, c1, d0, d1, neg]: pair k of c is (k, b + k), of d is (2b + k, 3b + k)
    pick = torch.cat([per_pair[:, :b], per_pair[:, :b], per_pair[:, b:], per_pair[:, b:], own], 1)
    h = pick[0].view(-1, 1, 1, 1)
    v = pick[1].view(-1, 1, 1, 1)
    x = torch.where(h, x.flip(-1), x)
    return torch.where(v, x.flip(-2), x)


# --------------------------------------------------------------------------------------------
# runs


class _Run:
    """One random restart: a model, its optimiser, its loss history and best checkpoint."""

    def __init__(self, index: int, cfg: TrainConfig, precision: str) -> None:
        torch.manual_seed(cfg.seed * 1000 + index)
        self.index = index
        self.model = SpatialEncoder(
            cfg.depth,
            cfg.channels,
            extent=cfg.extent and cfg.w_extent > 0,
            half_blocks=cfg.half_blocks or 0,
        ).to(memory_format=torch.channels_last)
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
        if self.model.extent is not None:
            self.history["extent"] = []
        self.val_history: list[tuple[int, float]] = []
        self.best_val = math.inf
        self.best_state: dict[str, torch.Tensor] | None = None
        self.best_step = 0
        self.failed = False

    def step(self, data: TrainingData) -> dict[str, float]:
        self.model.train()
        frames = data.batch(data.train, self.cfg.batch_size, self.gen, clutter=True)
        if self.cfg.hard_negatives > 1:
            frames = self._hardest_negatives(data, frames)
        terms = _losses(
            self.model,
            frames,
            self.cfg.batch_size,
            self.cfg,
            self.precision,
            self.gen,
            augment=self.cfg.augment,
            flip=self.cfg.flip,
            rotate=self.cfg.rotate,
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
    def _hardest_negatives(self, data: TrainingData, frames: torch.Tensor) -> torch.Tensor:
        """Swap the batch's b negatives for the b most confident of ``hard_negatives * b``.

        Confidence is what the presence loss sees of a negative, the log-sum-exp of its
        logits, under the current weights in eval mode (batch-norm statistics untouched).
        """
        b = self.cfg.batch_size
        extra = data.negatives(data.train, (self.cfg.hard_negatives - 1) * b, self.gen)
        candidates = torch.cat([frames[4 * b :], extra])
        self.model.eval()
        with autocast(self.precision):
            logits = self.model(to_input(candidates[..., :3])).float()
        self.model.train()
        hardest = torch.topk(torch.logsumexp(logits.flatten(1), dim=1), b).indices
        return torch.cat([frames[: 4 * b], candidates[hardest]])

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
# self-distillation of the mirror-averaged map

DISTILL_FRAMES = 256  # frames whose teacher maps are computed once (half from the positive)
DISTILL_BATCH = 32  # frames per distillation step
DISTILL_LR = 3e-4  # Adam learning rate of the distillation steps


def distill_mirror_mean(
    model: SpatialEncoder, data: TrainingData, cfg: TrainConfig, precision: str
) -> tuple[SpatialEncoder, float]:
    """Fit the network to its own test-time-mirrored logits: tta's map at one pass per frame.

    The teacher is the trained network read out with ``tta`` (mean logits over the frame's
    four mirror images, `Detector`); its maps are computed once for `DISTILL_FRAMES` frames,
    half from the positive video and half from the negatives, and the student (a copy,
    batch-norm statistics frozen) takes ``cfg.distill_steps`` Adam steps on the mean squared
    difference between its logits and them.

    Returns:
        ``(student, loss)``: the fitted network (eval mode) and its last step's loss.
    """
    gen = torch.Generator().manual_seed(cfg.seed)
    half = DISTILL_FRAMES // 2
    pos = data.pos[torch.randint(len(data.pos), (half,), generator=gen)]
    everything = torch.cat(data.negs)
    neg = everything[torch.randint(len(everything), (DISTILL_FRAMES - half,), generator=gen)]
    frames = torch.cat([pos, neg]).numpy()  # (F, h, w, 3) uint8 at the network size
    teacher = Detector(model, frames.shape[1:3], precision=precision, tta=True)
    targets = teacher._logits(frames).clone()  # (F, h, w); clone: out of inference mode
    student = copy.deepcopy(model).eval()  # eval: batch norm keeps the trained statistics
    opt = torch.optim.Adam(student.parameters(), lr=DISTILL_LR)
    loss = torch.zeros(())
    for _ in range(cfg.distill_steps):
        i = torch.randint(len(frames), (DISTILL_BATCH,), generator=gen)
        with autocast(precision):
            pred = student(to_input(np.ascontiguousarray(frames[i.numpy()])))
        loss = torch.nn.functional.mse_loss(pred.float(), targets[i])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return student.eval(), float(loss.detach())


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


def halving_rungs(cfg: TrainConfig) -> list[int]:
    """Successive halving: rung r trains the survivors to ``rung_steps * 2^r`` steps each."""
    rungs: list[int] = []
    n, target = cfg.restarts, cfg.rung_steps
    while n > 1 and target < cfg.steps:
        rungs.append(target)
        n, target = (n + 1) // 2, target * 2
    return rungs


def schedule_steps(restarts: int, rungs: Sequence[int], final: int) -> int:
    """Optimiser steps of a schedule: every rung halves the runs, the last one goes to `final`."""
    total, alive, prev = 0, restarts, 0
    for rung in rungs:
        total, alive, prev = total + alive * (rung - prev), (alive + 1) // 2, rung
    return total + final - prev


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
        config: Training configuration; defaults to `TrainConfig()`. A thin object (in the
            positive video's motion masks) is trained at a larger input size
            (`lfd_nemo.sizing`; ``min_object_width``).
        on_step: Called after every optimiser step as ``on_step(step, total, losses)``.

    Returns:
        The trained `Detector`; its metadata holds the config, loss curves, validation
        losses, seconds, calibration, library version, the input sizing and the draws trained
        (`lfd_nemo.agreement`: a draw whose centre disagrees with motion is trained again
        with another seed, at most ``config.redraws`` times).

    Raises:
        InputError: Missing or undecodable videos, a positive video shorter than
            ``d_max + 1`` frames, a negative identical to the positive or of another aspect
            ratio (`require_same_cameras`), an input size whose training needs more memory
            than there is (`TrainConfig.check_memory`), or a config whose training diverged
            in every restart.
        KeyboardInterrupt: Interrupted before any model was validated (otherwise the best
            model so far is returned).
    """
    cfg = config or TrainConfig()
    cfg.validate()
    if not negatives:
        raise InputError("no negative video given: pass at least one video without the object")
    t0 = time.perf_counter()
    original = positive.original_size if isinstance(positive, Video) else video_size(positive)
    require_same_cameras(positive, original, negatives)
    size = cfg.input_size(original)
    cfg.check_memory(size)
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
    # the motion check is made at the configured size, where AGREEMENT_MIN was measured: at a
    # larger one the foreground is finer and a thin object's centre misses it more often
    checked = (pos.frames, [n.frames for n in negs])
    sizing = choose_input_size(*checked, cfg, original)
    given_half_blocks = cfg.half_blocks  # the config's, recorded as given
    cfg = dataclasses.replace(cfg, half_blocks=sizing.half_blocks)
    targets = sizing.targets  # the extent head's, where the size is unchanged
    if sizing.size != size:  # a thin object: decoded (a decoded Video resized) at the larger size
        size, targets = sizing.size, None
        pos = _load(positive, size, "positive video")
        negs = [_load(v, size, "negative video") for v in negatives]
    detector = _best_draw(pos, negs, size, original, cfg, on_step, t0, checked, targets)
    detector.metadata["config"]["half_blocks"] = given_half_blocks  # the sizing's is in "sizing"
    detector.metadata["sizing"] = sizing.to_dict()
    return detector


def _or(value: float | None, default: float) -> float:
    return default if value is None else value


def _best_draw(
    pos: Video,
    negs: list[Video],
    size: tuple[int, int],
    original: tuple[int, int],
    cfg: TrainConfig,
    on_step: StepCallback | None,
    t0: float,
    checked: tuple[np.ndarray, list[np.ndarray]],
    targets: np.ndarray | None = None,
) -> Detector:
    """Train draws (seeds, `redraw_seed`) until one agrees with motion (`motion_agreement`
    >= `AGREEMENT_MIN`) or ``cfg.redraws`` more were tried; the one that agrees best.
    ``t0``: when training began (`time.perf_counter`), for the time budget and seconds;
    ``checked``: the positive and negative frames of the motion check (configured size);
    ``targets``: the positive frames' motion targets where already computed."""
    draws: list[Detector] = []
    steps_before = 0
    interrupted = False  # Ctrl-C in any draw: the result is the best so far, not a finished one
    for k in range(cfg.redraws + 1):
        budget = cfg.time_budget
        if budget is not None:
            budget -= time.perf_counter() - t0
            if draws and budget < draws[-1].metadata["seconds"]:
                break  # too little left to train another draw as long as the last one took
            budget = max(budget, 1e-3)  # the first draw validates at least once
        draw_cfg = dataclasses.replace(cfg, seed=redraw_seed(cfg.seed, k), time_budget=budget)

        def offset(step: int, total: int, losses: dict[str, float], before=steps_before) -> None:
            if on_step is not None:
                on_step(before + step, before + total, losses)

        try:
            det = _train_draw(pos, negs, size, original, draw_cfg, offset, checked, targets)
        except KeyboardInterrupt:
            if not draws:
                raise
            logger.warning("interrupted: keeping the draws finished before (%d)", len(draws))
            interrupted = True
            break
        draws.append(det)
        steps_before += det.metadata.pop("schedule_steps")
        agreement = det.metadata["agreement"]
        if det.metadata["interrupted"] or det.metadata["out_of_time"]:
            interrupted = interrupted or det.metadata["interrupted"]
            break
        if agreement is None or agreement >= AGREEMENT_MIN or k == cfg.redraws:
            break
        logger.warning(
            "draw %d (seed %d): the detected centre lies on the moving object in only %.0f %% "
            "of held-out frames; training another draw",
            k,
            draw_cfg.seed,
            100 * agreement,
        )
    # a finished draw wins over one cut short (Ctrl-C, time budget); then the best agreement
    best = max(
        draws,
        key=lambda d: (
            not (d.metadata["interrupted"] or d.metadata["out_of_time"]),
            _or(d.metadata["agreement"], -1.0),
        ),
    )
    best.metadata.update(
        interrupted=interrupted,
        config=cfg.to_dict(),
        seconds=round(time.perf_counter() - t0, 3),
        draw=draws.index(best),
        draws=[
            {"seed": d.metadata["config"]["seed"], "agreement": d.metadata["agreement"]}
            for d in draws
        ],
    )
    if not interrupted and (note := self_check_note(best.metadata)) is not None:
        logger.warning("positive video %s: %s", pos.path, note)
    return best


def _train_draw(
    pos: Video,
    negs: list[Video],
    size: tuple[int, int],
    original: tuple[int, int],
    cfg: TrainConfig,
    on_step: StepCallback | None,
    checked: tuple[np.ndarray, list[np.ndarray]],
    targets: np.ndarray | None = None,
) -> Detector:
    """One draw: restarts by successive halving, then distillation, the extent head, the
    presence calibration and the motion check (on ``checked``'s frames), all seeded by
    ``cfg.seed`` (module docstring)."""
    t0 = time.perf_counter()
    precision = resolve_precision(cfg.precision)
    data = TrainingData(pos, negs, cfg, targets)
    gen = seed_everything(cfg.seed)
    val_batches = [data.batch(data.valid, cfg.batch_size, gen) for _ in range(cfg.val_batches)]
    race = _race_restarts(data, cfg, precision, val_batches, on_step, t0)
    train_seconds = time.perf_counter() - t0
    model, distill_loss, extent_fit, interrupted = _finish_network(
        race.best, data, cfg, precision, race.interrupted, race.out_of_time
    )
    detector = _uncalibrated_detector(model, size, cfg, precision)
    calibration = _calibrate_presence(detector, pos, negs)
    agreement = None
    if not interrupted:
        try:
            agreement = motion_agreement(detector, *checked, data.val)
        except KeyboardInterrupt:  # keep the trained detector, as Ctrl-C does during training
            interrupted = True
            logger.warning("interrupted: keeping the trained detector without the motion check")

    seconds = time.perf_counter() - t0
    best = race.best
    detector.metadata.update(
        config=cfg.to_dict(),
        version=__version__,
        seconds=round(seconds, 3),
        train_seconds=round(train_seconds, 3),
        precision=precision,
        interrupted=interrupted,  # Ctrl-C: the best model so far, not a finished one
        out_of_time=race.out_of_time,  # stopped by `time_budget`: finished, as configured
        losses={k: [round(x, 6) for x in v] for k, v in best.history.items()},
        val_losses=[[s, round(v, 6)] for s, v in best.val_history],
        best_step=best.best_step,
        best_restart=best.index,
        distill_loss=distill_loss,  # None: not distilled
        extent=extent_fit.to_dict() if extent_fit else None,  # None: no extent head
        restarts={
            str(r.index): {
                "steps": r.steps,
                "best_val": r.best_val if math.isfinite(r.best_val) else None,
            }
            for r in race.runs
        },
        calibration=calibration,
        input_size=list(size),
        original_size=list(original),
        # share of held-out positive frames whose centre lies on what moves (None: no verdict)
        agreement=None if agreement is None else round(agreement, 4),
        schedule_steps=race.steps,  # optimiser steps of this draw (`_best_draw`'s progress offset)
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


@dataclasses.dataclass
class _Race:
    """What racing a draw's restarts left (`_race_restarts`)."""

    runs: list[_Run]  # every restart, in the order they were made
    best: _Run  # the one kept: it holds a validated checkpoint (``best_state``)
    steps: int  # optimiser steps taken, over all restarts
    interrupted: bool  # Ctrl-C: ``best`` is the best restart so far
    out_of_time: bool  # ``time_budget`` ran out: ``best`` is where the race stopped


def _race_restarts(
    data: TrainingData,
    cfg: TrainConfig,
    precision: str,
    val_batches: list[torch.Tensor],
    on_step: StepCallback | None,
    t0: float,
) -> _Race:
    """``cfg.restarts`` runs raced by successive halving on the validation loss: every run
    alive trains to the next rung (`halving_rungs`) and is validated, the better half goes
    on; the last one left trains to ``cfg.steps``, validated every ``cfg.val_every`` steps.

    A restart whose loss is not finite stops there. Ctrl-C keeps the restart with the best
    validation loss so far; the time budget (from `t0`) stops the race where it is.

    Raises:
        KeyboardInterrupt: Ctrl-C before any restart was validated.
        InputError: Every restart diverged before it was validated (the config's fault).
    """
    runs = [_Run(i, cfg, precision) for i in range(cfg.restarts)]
    rungs = halving_rungs(cfg)
    total = schedule_steps(cfg.restarts, rungs, cfg.steps)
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
        raise InputError(
            "training diverged in every restart (a loss term was not finite): lower the "
            "detector config's 'lr' or the loss weights ('w_presence', 'w_slowness', "
            "'w_variation', 'beta')"
        )
    return _Race(runs, best, done, interrupted, out_of_time)


def _finish_network(
    best: _Run,
    data: TrainingData,
    cfg: TrainConfig,
    precision: str,
    interrupted: bool,
    out_of_time: bool,
) -> tuple[SpatialEncoder, float | None, ExtentFit | None, bool]:
    """The kept network: `best`'s checkpoint, distilled (``distill_steps``) and given its
    extent head (``extent``) unless the race was cut short.

    Returns:
        The network, the distillation loss (None: not distilled), the extent head's fit
        (None: no head), and whether Ctrl-C came (during the race or here: each stage it
        cuts short is skipped, the network kept).
    """
    model = SpatialEncoder(
        cfg.depth,
        cfg.channels,
        extent=best.model.extent is not None,
        half_blocks=cfg.half_blocks or 0,
    )
    model.load_state_dict(best.best_state)
    distill_loss = None
    if cfg.distill_steps and not (interrupted or out_of_time):
        try:
            model, distill_loss = distill_mirror_mean(model, data, cfg, precision)
        except KeyboardInterrupt:  # keep the trained network, as Ctrl-C does during training
            interrupted = True
            logger.warning("interrupted: keeping the trained network without distillation")
    extent_fit = None
    if cfg.extent and not (interrupted or out_of_time):
        # (re)fitted on the trained network: a head trained with it (w_extent) shaped the
        # features, but one fitted to them afterwards reads them out better
        try:
            model.extent, extent_fit = fit_extent_head(
                model.eval(), data.pos, data.negs, ~data.val, precision, cfg.seed
            )
        except KeyboardInterrupt:  # keep the trained network, as Ctrl-C does during training
            interrupted = True
            logger.warning("interrupted: keeping the trained network without an extent head")
    return model, distill_loss, extent_fit, interrupted


def _uncalibrated_detector(
    model: SpatialEncoder, size: tuple[int, int], cfg: TrainConfig, precision: str
) -> Detector:
    """The finished network as a `Detector` with the config's readout, before
    `_calibrate_presence` sets its threshold (which belongs to that readout, tta included)."""
    return Detector(
        model,
        size,
        0.0,
        readout=cfg.readout,
        readout_radius=cfg.readout_radius,
        precision=precision,
        tta=cfg.tta,
    )


def _calibrate_presence(detector: Detector, pos: Video, negs: list[Video]) -> dict[str, float]:
    """Set ``detector.threshold`` from its confidences on positive vs negative frames
    (evenly spaced, at most 300 of each; `calibrate_threshold`); the calibration's figures
    for the detector's metadata."""
    pos_conf = detector.detect(pos.frames[evenly(len(pos), 300)]).confidence
    neg_frames = np.concatenate([v.frames[evenly(len(v), max(1, 300 // len(negs)))] for v in negs])
    neg_conf = detector.detect(neg_frames).confidence
    detector.threshold, balanced = calibrate_threshold(pos_conf, neg_conf)
    return {
        "balanced_accuracy": round(balanced, 4),
        "positive_confidence_median": float(np.median(pos_conf)),
        "negative_confidence_median": float(np.median(neg_conf)),
    }
