"""The network input size of one object: larger for a thin object, from its motion masks.

The network sees every frame at a fixed height (``height``, 60 px by default), one network
cell per input pixel. An object only a cell or two wide at that size has no cell whose 3x3
neighbourhood is all object: every cell of it is mixed with what lies behind it, and a
thin dark cable looks like any dark edge (in the bundled tabletop scene the cable detector
took the phone's black screen for the cable). So before training, the object's width is
measured in the positive video's motion masks (`lfd_nemo.motion.motion_targets`, label-free)
and a thinner object than ``min_object_width`` cells gets a larger input, at most
`MAX_UPSCALE` times the configured size:

- width: the diameter of the largest disc inside the object's motion mask (twice the
  largest distance to its outline), the median over the frames where the object is whole
  and alone;
- scale: ``min_object_width / width``, between 1 and `MAX_UPSCALE`; the height is the
  configured one times the scale, the width follows the video's aspect ratio as before (or
  the configured width times the scale).

An input enlarged twice runs the network's last blocks at half its size (`half_blocks_of`):
at the configured size, after a full-size stem and first block, which see the object's fine
detail; the cable trains in 0.61x the time the plain network takes at twice the size.

In the bundled worlds only the cable is thinner: 2.0 cells, so it trains at twice the size
(120x160, where it is 4 cells wide), three of its four blocks at 60x80. The marker is 4.0
and keeps the configured size, every other object is 5.7 or more, the real clip's person
13-17. docs/method.md "Choosing the input size" has the measurements.
"""

from __future__ import annotations

import dataclasses
import logging

import cv2
import numpy as np

from lfd_nemo.errors import InputError
from lfd_nemo.motion import motion_targets
from lfd_nemo.train_config import MAX_SIZE, TrainConfig

logger = logging.getLogger(__name__)

MAX_UPSCALE = 2.0  # largest input scale for a thin object (4x the plain network's work)
HALVED_FROM = 2.0  # an input enlarged this much runs its last blocks at half size


def object_width(targets: np.ndarray) -> float | None:
    """The object's width in cells: the median over frames of the largest disc's diameter.

    Args:
        targets: ``(N, h, w) uint8`` from `motion_targets` (1 on the object).

    Returns:
        The median over frames with an object mask of twice the largest distance from a mask
        cell to the outside (L2), in cells; None when no frame has one.
    """
    widths = []
    for t in targets:
        obj = (t == 1).astype(np.uint8)
        if obj.any():  # padded: a mask at the frame's edge is bounded there too
            dist = cv2.distanceTransform(np.pad(obj, 1), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            widths.append(2.0 * float(dist.max()))
    return float(np.median(widths)) if widths else None


def input_scale(width: float | None, min_width: float) -> float:
    """How much to enlarge the input of an object `width` cells wide (1: not at all)."""
    if width is None or min_width <= 0 or width >= min_width:
        return 1.0
    return min(MAX_UPSCALE, min_width / width)  # a mask's width is at least 2


def half_blocks_of(cfg: TrainConfig, scale: float) -> int:
    """How many of the network's last residual blocks run at half the input size
    (`lfd_nemo.model.SpatialEncoder`): ``cfg.half_blocks`` where set, else all but the first
    for an input enlarged `HALVED_FROM` times or more (they then run at no less than the
    configured size), and none otherwise."""
    if cfg.half_blocks is not None:
        return cfg.half_blocks
    return cfg.depth - 1 if scale >= HALVED_FROM else 0


def scaled_config(cfg: TrainConfig, scale: float) -> TrainConfig:
    """The config that trains what the sizing picks at `scale` (1: `cfg` itself): its input
    height (and width, where set) times `scale`, at most `MAX_SIZE`, and `half_blocks_of`."""
    if scale == 1.0:
        return cfg
    height = min(MAX_SIZE, round(cfg.height * scale))
    width = None if cfg.width is None else min(MAX_SIZE, round(cfg.width * scale))
    half = half_blocks_of(cfg, scale)
    return dataclasses.replace(cfg, height=height, width=width, half_blocks=half)


@dataclasses.dataclass(frozen=True)
class Sizing:
    """The input size chosen for one object (`choose_input_size`)."""

    size: tuple[int, int]  # (height, width) of the network input, px
    object_width: float | None  # the object's width at the configured size, cells
    scale: float  # size / the configured size (1: unchanged)
    half_blocks: int  # residual blocks at half the input size (`half_blocks_of`)
    # the motion targets the width was measured on (configured size; None: not measured),
    # for training to reuse where the size is unchanged
    targets: np.ndarray | None = dataclasses.field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict[str, object]:
        width = None if self.object_width is None else round(self.object_width, 3)
        return {
            "object_width": width,
            "scale": round(self.scale, 4),
            "half_blocks": self.half_blocks,
        }


def choose_input_size(
    positive: np.ndarray,
    negatives: list[np.ndarray],
    cfg: TrainConfig,
    original_size: tuple[int, int],
) -> Sizing:
    """The network input size for the object that moves in `positive`.

    Args:
        positive: ``(N, h, w, 3) uint8`` positive frames at the configured input size.
        negatives: Each negative video's frames at that size.
        cfg: The training config (``height``, ``width``, ``min_object_width``).
        original_size: ``(width, height)`` of the videos, px.

    Returns:
        The `Sizing`: the configured size where the object is at least
        ``cfg.min_object_width`` cells wide (or that is 0), else up to `MAX_UPSCALE` times it,
        and the blocks at half size (`half_blocks_of`).
    """
    base = cfg.input_size(original_size)
    if cfg.min_object_width <= 0:
        return Sizing(base, None, 1.0, half_blocks_of(cfg, 1.0))
    targets = motion_targets(positive, negatives)
    width = object_width(targets)
    scale = input_scale(width, cfg.min_object_width)
    try:
        size = scaled_config(cfg, scale).input_size(original_size)
    except InputError:  # the larger input would be over MAX_SIZE wide: keep the configured one
        scale, size = 1.0, base
    if size != base:
        logger.info(
            "the object is %.1f cells wide at %dx%d px: training at %dx%d px",
            width,
            base[1],
            base[0],
            size[1],
            size[0],
        )
    return Sizing(size, width, scale, half_blocks_of(cfg, scale), targets)
