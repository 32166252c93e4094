"""The training configuration: every knob of a NEMO detector's training, with its default.

Its fields are the keys of a task YAML's ``detector:`` section (docs/design.md); defaults follow
the paper (section IV-B) except where `benchmarks/` measured better (noted per field).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from lfd_nemo.detector import READOUTS
from lfd_nemo.errors import InputError
from lfd_nemo.model import MAX_CHANNELS, MAX_DEPTH, MAX_SIZE

__all__ = ["MAX_SIZE", "TrainConfig"]

# The number fields the training computes with in float32 (lr last), and float32's largest.
FLOAT32_FIELDS = (
    "beta",
    "w_variation",
    "w_slowness",
    "w_presence",
    "w_extent",
    "min_object_width",
    "noise_std",
    "grad_clip",
    "lr",
)
FLOAT32_MAX = 3.4028234663852886e38

# A training's peak memory (`TrainConfig.training_bytes`): a base, and per network input pixel
# at 16 channels, of which `TRAIN_CHANNEL_SHARE` grows with the channels.
TRAIN_BASE_BYTES = 0.3e9
TRAIN_PIXEL_BYTES = 268e3
TRAIN_CHANNEL_SHARE = 0.8

# Upper bounds of the integer fields: far above any useful value, below what overflows a seed
# (`seed * 1000 + restart` seeds torch, within +-2^63) or a detector file's sizes; what fits
# in memory depends on the machine (`TrainConfig.check_memory`).
LIMITS = {
    "height": MAX_SIZE,
    "width": MAX_SIZE,
    "depth": MAX_DEPTH,
    "channels": MAX_CHANNELS,
    "batch_size": 1000,
    "steps": 1_000_000,  # days of training: 0.4 s a step on 2 fp32 cores
    "rung_steps": 1_000_000,
    "distill_steps": 1_000_000,
    "val_every": 1_000_000,
    "d_min": 1_000_000,  # frames
    "d_max": 1_000_000,
    "restarts": 1000,
    "clutter_max": 100,
    "hard_negatives": 100,
    "val_batches": 10_000,
    "readout_radius": MAX_SIZE,
    "redraws": 100,
    "seed": 2**32 - 1,
}


@dataclass
class TrainConfig:
    """Training configuration; its fields are the keys of a task YAML's ``detector:`` section."""

    height: int = 60  # network input height, px (frames are resized to it)
    min_object_width: float = 4.0  # cells: a thinner object gets up to 2x the input (0: off)
    width: int | None = None  # network input width, px; None: from the video's aspect ratio
    depth: int = 4  # residual blocks (paper: 8)
    channels: int = 16  # channels per block (paper: 32)
    # residual blocks (the last) run at half the input size; None: the sizing's choice, 3 of 4
    # for an input it doubles, else 0 (lfd_nemo.sizing.half_blocks_of)
    half_blocks: int | None = None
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
    flip: bool = True  # mirror training frames at random, a pair's two frames alike (seed study)
    rotate: bool = True  # also train on minibatches turned by 90 degrees (demo study)
    clutter: float = 0.0  # share of training samples with negatives' still things pasted in
    clutter_max: int = 1  # most pastes per such sample (each gets 1 to clutter_max)
    steps: int = 120  # optimiser steps of the run that survives the restarts
    restarts: int = 3  # random restarts, halved every rung (1: no restarts)
    rung_steps: int = 80  # steps of the first halving rung; doubles every rung (40: ranked noise)
    val_fraction: float = 0.2  # share of each video held out for validation (chunks)
    val_every: int = 25  # steps between validation checks of the surviving run
    val_batches: int = 16  # held-out minibatches per validation (800 frames; 4 was noisier)
    time_budget: float | None = None  # wall-clock cap on training, s; None: no cap
    negative_sampling: str = "video"  # "video": each negative video equally likely; "frame"
    readout: str = "global"  # location readout: "global" (paper), "local" or "argmax"
    readout_radius: int = 2  # window half-size of the local readout, network cells
    precision: str = "auto"  # "auto" (bf16 where the CPU supports it), "bf16" or "fp32"
    tta: bool = False  # detect on the frame and its 3 mirror images, mean logits (4x the time)
    distill_steps: int = 0  # then fit the network to its tta maps: one pass per frame (opt-in)
    hard_negatives: int = 3  # negatives scored per one kept (the most confident); 1: paper
    extent: bool = True  # fit the extent head: report the object's centre and box (issue 13)
    w_extent: float = 1.0  # weight of the extent loss while training (0: head fitted after only)
    seed: int = 0  # seeds initialisation and minibatch sampling
    redraws: int = 2  # more draws (seeds) while a draw's centre disagrees with motion; 0: off

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise `InputError` naming the first field whose value is not allowed.

        Integers are integers (``true`` is not 1), numbers are finite (the training's are at
        most `FLOAT32_MAX`), sizes are at most `MAX_SIZE` pixels.
        """

        def bad(field: str, allowed: str) -> InputError:
            v = getattr(self, field)
            kind = f" (a {type(v).__name__})" if isinstance(v, str | bool | list | dict) else ""
            return InputError(f"detector config '{field}' = {v!r}{kind} is invalid: {allowed}")

        def is_int(v: Any) -> bool:
            return isinstance(v, int) and not isinstance(v, bool)

        def is_number(v: Any) -> bool:
            return is_int(v) or (isinstance(v, float) and math.isfinite(v))

        for f in (
            "height",
            "depth",
            "channels",
            "batch_size",
            "steps",
            "restarts",
            "rung_steps",
            "clutter_max",
            "hard_negatives",
        ):
            if not is_int(getattr(self, f)) or getattr(self, f) < 1:
                raise bad(f, "use a positive integer")
        if self.width is not None and (not is_int(self.width) or self.width < 1):
            raise bad("width", "use a positive integer or null")
        if not is_int(self.d_min) or self.d_min < 1:
            raise bad("d_min", "use a positive integer")
        if not is_int(self.d_max) or self.d_max < self.d_min:
            raise bad("d_max", f"use an integer >= d_min ({self.d_min})")
        for f in FLOAT32_FIELDS[:-1]:  # all but lr
            v = getattr(self, f)
            if not is_number(v) or not v >= 0:
                raise bad(f, "use a finite number >= 0")
        if not is_number(self.lr) or not self.lr > 0:
            raise bad("lr", "use a finite number > 0, e.g. 1e-3")
        for f in FLOAT32_FIELDS:
            if getattr(self, f) > FLOAT32_MAX:  # torch's optimiser and losses overflow
                raise bad(f, f"use a number float32 can hold (at most {FLOAT32_MAX:.3g})")
        if not is_number(self.val_fraction) or not 0 <= self.val_fraction < 0.5:
            raise bad("val_fraction", "use a number in [0, 0.5)")
        for f in ("val_every", "val_batches"):
            if not is_int(getattr(self, f)) or getattr(self, f) < 1:
                raise bad(f, "use a positive integer")
        if self.time_budget is not None and (
            not is_number(self.time_budget) or not self.time_budget > 0
        ):
            raise bad("time_budget", "use a finite number of seconds > 0, or null for no cap")
        if self.lr_schedule not in ("constant", "cosine"):
            raise bad("lr_schedule", "use 'constant' or 'cosine'")
        if not is_number(self.ema) or not (0 <= self.ema < 1):
            raise bad("ema", "use a number in [0, 1)")
        if not is_number(self.augment) or not (0 <= self.augment < 1):
            raise bad("augment", "use a number in [0, 1)")
        if not is_number(self.clutter) or not (0 <= self.clutter <= 1):
            raise bad("clutter", "use a number in [0, 1]")
        for f in ("flip", "rotate", "tta", "extent"):
            if not isinstance(getattr(self, f), bool):
                raise bad(f, "use true or false")
        steps = self.distill_steps
        if not is_int(steps) or steps < 0:
            raise bad("distill_steps", "use an integer >= 0")
        for f, off in (("tta", "false"), ("distill_steps", "0")):
            if getattr(self, f) and not self.flip:
                raise InputError(
                    f"detector config '{f}' = {getattr(self, f)!r} needs 'flip' = True: a "
                    f"detector trained without mirrored frames does not know the mirror "
                    f"images it averages over; set flip: true or {f}: {off}"
                )
        if self.negative_sampling not in ("video", "frame"):
            raise bad("negative_sampling", "use 'video' or 'frame'")
        if self.readout not in READOUTS:
            raise bad("readout", f"use one of {', '.join(READOUTS)}")
        if not is_int(self.readout_radius) or self.readout_radius < 0:
            raise bad("readout_radius", "use an integer >= 0")
        half = self.half_blocks
        if half is not None and (not is_int(half) or not 0 <= half <= self.depth):
            raise bad("half_blocks", f"use an integer from 0 to depth ({self.depth}), or null")
        if self.precision not in ("auto", "bf16", "fp32"):
            raise bad("precision", "use 'auto', 'bf16' or 'fp32'")
        if not is_int(self.seed) or self.seed < -LIMITS["seed"]:
            raise bad("seed", f"use an integer from -{LIMITS['seed']} to {LIMITS['seed']}")
        if not is_int(self.redraws) or self.redraws < 0:
            raise bad("redraws", "use an integer >= 0 (0: keep the first draw)")
        for f, most in LIMITS.items():  # every field's type is checked above
            v = getattr(self, f)
            if v is not None and v > most:
                if f == "seed":
                    raise bad(f, f"use an integer from -{most} to {most}")
                unit = " px (the network's input size)" if f in ("height", "width") else ""
                raise bad(f, f"use at most {most}{unit}")

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> TrainConfig:
        """Build from a mapping (the YAML ``detector:`` section); unknown keys are errors.

        Raises:
            InputError: `d` is not a mapping, has an unknown key or an invalid value.
        """
        if d is None:
            d = {}
        if not isinstance(d, dict):
            raise InputError(
                f"the detector config must be a mapping of keys to values, got "
                f"{type(d).__name__} {d!r}"
            )
        d = dict(d)
        bad_keys = [k for k in d if not isinstance(k, str)]
        if bad_keys:
            raise InputError(f"detector config key {bad_keys[0]!r} is not a name")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise InputError(
                f"unknown detector config key(s) {', '.join(map(repr, unknown))}: "
                f"allowed keys are {', '.join(sorted(known))}"
            )
        floats = [f.name for f in dataclasses.fields(cls) if f.type in ("float", float)]
        for k in floats:  # YAML's 2 for 2.0: the same config, the same fingerprint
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
        width = max(1, round(self.height * w / h))
        if width > MAX_SIZE:  # a detector file with it would not load (`detector.MAX_SIZE`)
            raise InputError(
                f"detector config 'height' = {self.height} makes the network input "
                f"{width} px wide for {w}x{h} frames, over {MAX_SIZE}: lower 'height' or set "
                f"'width'"
            )
        return self.height, width

    def check_memory(self, size: tuple[int, int]) -> None:
        """Refuse a training at input ``(height, width)`` `size` that needs more memory than
        the machine has available (`training_bytes`): Linux's out-of-memory killer would
        end it without a word, after minutes of work; unknown availability: no check."""
        need, have = self.training_bytes(size), available_memory()
        if have is not None and need > have:
            raise InputError(
                f"training a detector at {size[0]}x{size[1]} px needs about "
                f"{need / 2**30:.1f} GiB of memory, more than the {have / 2**30:.1f} GiB "
                f"available: lower the detector config's 'height' (or 'channels')"
            )

    def training_bytes(self, size: tuple[int, int]) -> float:
        """Peak memory of training at input ``(height, width)`` `size`, estimated.

        `TRAIN_BASE_BYTES` and, per input pixel, `TRAIN_PIXEL_BYTES` at 16 channels, of
        which `TRAIN_CHANNEL_SHARE` grows with the channels: fitted to the higher of the peaks
        measured at 60x80, 120x160 and 240x320 (1.6, 5.3 and 20.9 GB at the default; fp32;
        `benchmarks/studies/train_memory`). A config's peak scatters by up to a third from
        run to run, more than depth and batch size change it, so this is a central value
        (within 35 % of every recorded peak): enough to refuse a training well over the
        machine's memory, not to promise one near it.
        """
        channels = 1 - TRAIN_CHANNEL_SHARE + TRAIN_CHANNEL_SHARE * self.channels / 16
        return TRAIN_BASE_BYTES + size[0] * size[1] * TRAIN_PIXEL_BYTES * channels


def available_memory() -> int | None:
    """Bytes of memory available to a new job (Linux's ``MemAvailable``); None elsewhere."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None
