"""Does a trained draw agree with motion? The label-free check that rejects bad draws.

Training is a draw: on some seeds the location map locks onto something that is not the
object (the wall behind a person), and neither the validation loss nor the presence
calibration can tell (docs/method.md, "Rejecting a bad draw"). Motion can: in the positive
video the object is what differs from the negatives' background (`lfd_nemo.motion`), so the
centre a good detector reports lies on that foreground. `motion_agreement` is the share of
held-out positive frames with any foreground where the reported centre lies within
`TOLERANCE` cells of it. It is made at the configured input size (``height``) even where a
thin object trains at a larger one (`lfd_nemo.sizing`): at 90 px the bundled cable's good
draws agreed on only 0.84-0.88 of their frames, the same detectors at 60 px on 0.91-0.94
(2026-12-18; the 120x160 cables of 2026-12-23 agree on 0.95-0.99 at 60 px).

Measured on the 18 detectors of issue 13's seed records (tabletop objects and the real
clip's splits, seeds 0 and 1; `benchmarks/studies/agreement.py`): every good draw agrees on
at least 0.88 of its held-out frames, the one bad draw (the real clip's split 2,5, seed 1,
43 % of test detections inside the person) on 0.36. `train_detector` trains another draw
(`redraw_seed`) while a draw's agreement is below `AGREEMENT_MIN`, at most
``TrainConfig.redraws`` times, and keeps the draw that agrees best; a good first draw costs
one detection pass and is returned unchanged.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lfd_nemo.fileio import metadata_path
from lfd_nemo.motion import background, evenly, foreground

AGREEMENT_MIN = 0.8  # a draw agreeing on fewer held-out frames is redrawn
AGREEMENT_FRAMES = 600  # held-out positive frames checked (evenly spaced)
MIN_FRAMES = 20  # fewer held-out frames with any foreground: no verdict (None)
TOLERANCE = 1  # cells between the reported centre and the foreground
REDRAW_SEED_STEP = 1000  # draw k trains with seed + k * REDRAW_SEED_STEP


SELF_CHECK_FAILED = "self-check failed"  # how `self_check_note` begins


def self_check_note(metadata: Mapping[str, Any]) -> str | None:
    """What a user is told about a detector whose kept draw still disagrees with motion
    (``metadata["agreement"]`` below `AGREEMENT_MIN`), with the fix that fits how it was
    trained; None for one that agrees, has no verdict, predates the check, or whose
    metadata holds no number there (a hand-edited file is not worth a traceback)."""
    agreement = metadata.get("agreement")
    if (
        isinstance(agreement, bool)
        or not isinstance(agreement, int | float)
        or not 0 <= agreement < AGREEMENT_MIN  # NaN fails every comparison
    ):
        return None
    draws = metadata.get("draws")
    tried = len(draws) if isinstance(draws, list) and draws else 1
    config = metadata.get("config")
    config = config if isinstance(config, dict) else {}
    redraws = config.get("redraws")
    allowed = redraws + 1 if isinstance(redraws, int) and not isinstance(redraws, bool) else None
    if metadata.get("out_of_time") is True:
        fix = "its training was cut short by time_budget: give it more time"
    elif redraws == 0:
        fix = "no other draw was tried (redraws: 0): allow redraws, or film its video again"
    elif allowed is not None and tried < allowed:
        fix = f"time_budget left time for {tried} of its {allowed} draws: give it more time"
    elif config.get("time_budget") is not None:
        fix = "give it more time (time_budget), or film its video again"
    else:
        fix = "as the redraws did not help, its video is the likely cause: film it again"
    return (
        f"{SELF_CHECK_FAILED}: the centre lies on what moves in only {100 * agreement:.0f} % "
        f"of the positive video's held-out frames (kept draw of {tried}; good detectors: "
        f">= {100 * AGREEMENT_MIN:.0f} %), so its locations may be off the object; {fix} "
        "(tasks/README.md, 'Checking the result')"
    )


def detector_notes(spec_path: Path, detectors: Mapping[str, str]) -> dict[str, str]:
    """Object -> `self_check_note` of each of a reward spec's detectors that failed the
    check (``detectors``: object -> its ``.pt`` relative to the spec's folder), read from
    their ``.json``; a file that cannot be read is left to the code that loads it."""
    out = {}
    for name, rel in detectors.items():
        try:
            meta = json.loads(metadata_path(spec_path.parent / rel).read_text())
        except (OSError, ValueError):
            continue
        note = self_check_note(meta) if isinstance(meta, dict) else None
        if note is not None:
            out[name] = note
    return out


def redraw_seed(seed: int, k: int) -> int:
    """The seed of draw `k` (0: the configured seed), far from the seeds users try next."""
    return seed + k * REDRAW_SEED_STEP


def centre_on_foreground(xy: np.ndarray, fg: np.ndarray, tolerance: int = TOLERANCE) -> np.ndarray:
    """``(N,) bool``: each frame's centre ``xy`` (``(N, 2)`` network pixels, x = column)
    lies within `tolerance` cells of that frame's ``(N, h, w) bool`` foreground; a centre
    outside the frame or not finite is not on it."""
    n, h, w = fg.shape
    on = np.zeros(n, dtype=bool)
    for i in range(n):
        if not np.all(np.isfinite(xy[i])):
            continue
        c, r = int(np.floor(xy[i, 0])), int(np.floor(xy[i, 1]))
        if 0 <= r < h and 0 <= c < w:
            window = fg[i, max(0, r - tolerance) : r + tolerance + 1]
            on[i] = window[:, max(0, c - tolerance) : c + tolerance + 1].any()
    return on


def motion_agreement(
    detector, positive: np.ndarray, negatives: list[np.ndarray], held_out: np.ndarray
) -> float | None:
    """Share of held-out positive frames whose reported centre lies on the moving foreground.

    Args:
        detector: A `lfd_nemo.detector.Detector`.
        positive: ``(N, h, w, 3) uint8`` positive frames at the network's input size.
        negatives: Each negative video's frames at the same size.
        held_out: ``(N,) bool``, the frames no training pair touched.

    Returns:
        The share in [0, 1], or None where fewer than `MIN_FRAMES` checked frames show any
        foreground (a moving camera, no negative of the same view): no verdict.
    """
    frames = np.flatnonzero(held_out)
    if len(frames) < MIN_FRAMES:  # nothing held out (val_fraction 0, a short video)
        return None
    frames = frames[evenly(len(frames), AGREEMENT_FRAMES)]
    fg = foreground(positive[frames], background(positive, negatives))
    moving = fg.any(axis=(1, 2))
    if moving.sum() < MIN_FRAMES:
        return None
    h, w = fg.shape[1:]
    xy = detector.detect(positive[frames][moving], (w, h)).xy
    return float(centre_on_foreground(xy, fg[moving]).mean())
