"""The real person clip on several splits and seeds: is the detector right on every draw?

One arrangement of visitors says little: a detector that wins when visitors 2 and 5 are held
out can lose when 5 and 6 are. This study trains the person detector as a new user would
(frames with a person as the positive video, the empty room as the negative, both from the
training visitors only, `benchmarks.real_clip`) for every split of `SPLITS` and every seed,
and scores it on the held-out visitors:

- ``inside``: share of test frames with a person where the detection lies in the person's box;
- ``error``: distance to the centroid of the person's silhouette, % of the image diagonal
  (mean over those frames), and ``worst_visitor``, the mean of the worse test visitor;
- ``iou``: mean box IoU with the silhouette's box (detectors with an extent head);
- ``presence``: share of all test frames (with and without a person) where ``present`` is
  right.

``python -m benchmarks.run_all --seeds 0 1 2 3 4`` runs every split for the default config
(`benchmarks.seeds`, two worker processes); the plain ``run_all`` does not. Alone (about 2
minutes per detector on one core; run two processes with different ``--seeds`` to use both
cores)::

    python -m benchmarks.real_study --seeds 0 1 2 3 4 --out benchmarks/results/real
    python -m benchmarks.real_study --out benchmarks/results/real --analyse-only

Records are JSON lines in ``<out>/real.jsonl``, one per detector; a detector already
recorded is not trained again.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.seed_study import load_records, parse_variant, variant_name

logger = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
# Held-out visitors of each split (0-based, the clip has six): every third visitor at each
# offset, and the last two (train on the first four, test on those that came later).
SPLITS: dict[str, tuple[int, ...]] = {"1,4": (1, 4), "0,3": (0, 3), "2,5": (2, 5), "4,5": (4, 5)}


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of ``(N, 4)`` inclusive pixel boxes ``(x0, y0, x1, y1)`` (a pixel is 1x1)."""
    lo = np.maximum(a[:, :2], b[:, :2])
    hi = np.minimum(a[:, 2:], b[:, 2:])
    inter = np.prod(np.clip(hi - lo + 1, 0, None), axis=1)
    area_a = np.prod(a[:, 2:] - a[:, :2] + 1, axis=1)
    area_b = np.prod(b[:, 2:] - b[:, :2] + 1, axis=1)
    return inter / (area_a + area_b - inter)


@functools.lru_cache(maxsize=2)
def _clip_at(size: tuple[int, int]) -> Any:
    """The real clip decoded at one network size, once per process: every split and seed of
    a config reads the same frames (about 27 MB at the default size)."""
    from benchmarks.real_clip import REAL_CLIP
    from lfd_nemo.video import read_video

    return read_video(REAL_CLIP, size)


def record_one(labels: Any, split: str, seed: int, overrides: dict, cache: Path) -> dict:
    """Train (or load) the person detector of one split and seed and score it."""
    import torch

    from benchmarks.accuracy import train_cached
    from benchmarks.real_clip import inside_box
    from lfd_nemo.train import TrainConfig
    from lfd_nemo.video import Video

    torch.set_num_threads(1)
    cfg = TrainConfig.from_dict({"seed": seed, **overrides})
    labels = dataclasses.replace(labels, test_visitors=list(SPLITS[split]))
    pos_idx, neg_idx, test_idx = labels.split()
    small = _clip_at(tuple(cfg.input_size((labels.width, labels.height))))
    pos = Video(small.frames[pos_idx], small.original_size, small.fps, small.path)
    neg = Video(small.frames[neg_idx], small.original_size, small.fps, small.path)
    det, _ = train_cached(pos, [neg], cfg, cache, "person")
    found = det.detect(small.frames[test_idx], small.original_size)
    person = labels.present[test_idx]
    xy, truth, box = found.xy[person], labels.xy[test_idx][person], labels.box[test_idx][person]
    diagonal = math.hypot(labels.width, labels.height)
    err = np.linalg.norm(xy - truth, axis=1) / diagonal
    visitor = np.searchsorted([a for a, _ in labels.visitors], test_idx[person], side="right")
    per_visitor = [float(err[visitor == v].mean()) for v in np.unique(visitor)]
    return {
        "variant": variant_name(overrides),
        "split": split,
        "seed": seed,
        "inside": round(float(inside_box(xy, box).mean()) * 100, 2),
        "error": round(float(err.mean()) * 100, 3),
        "worst_visitor": round(max(per_visitor) * 100, 3),
        "iou": None
        if found.box is None
        else round(float(box_iou(found.box[person], box).mean()), 4),
        "presence": round(float((found.present == person).mean()) * 100, 2),
        "val": min(v for _, v in det.metadata["val_losses"]),
        "seconds": det.metadata.get("seconds"),
    }


def analyse(records: Sequence[dict]) -> list[dict]:
    """Per variant: means and worst cases over every split and seed."""
    by: dict[str, list[dict]] = {}
    for r in records:
        by.setdefault(r["variant"], []).append(r)
    rows = []
    for name, rs in by.items():
        ious = [r["iou"] for r in rs if r["iou"] is not None]
        rows.append(
            {
                "variant": name,
                "runs": len(rs),
                "inside_min": min(r["inside"] for r in rs),
                "inside_mean": float(np.mean([r["inside"] for r in rs])),
                "error_mean": float(np.mean([r["error"] for r in rs])),
                "error_worst": max(r["error"] for r in rs),
                "iou_mean": float(np.mean(ious)) if ious else None,
                "presence_min": min(r["presence"] for r in rs),
            }
        )
    return rows


def markdown_runs(records: Sequence[dict]) -> str:
    """One row per split and seed."""
    lines = [
        "| variant | split (test visitors) | seed | inside box % | error % | worse visitor % | "
        "box IoU | presence right % |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(records, key=lambda r: (r["variant"], r["split"], r["seed"])):
        iou = "-" if r["iou"] is None else f"{r['iou']:.2f}"
        lines.append(
            f"| {r['variant']} | {r['split']} | {r['seed']} | {r['inside']:.1f} | "
            f"{r['error']:.2f} | {r['worst_visitor']:.2f} | {iou} | {r['presence']:.1f} |"
        )
    return "\n".join(lines)


def markdown_summary(rows: Sequence[dict]) -> str:
    lines = [
        "| variant | runs | inside box %, worst run | inside box %, mean | error %, mean | "
        "error %, worst run | box IoU, mean | presence right %, worst run |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        iou = "-" if r["iou_mean"] is None else f"{r['iou_mean']:.2f}"
        lines.append(
            f"| {r['variant']} | {r['runs']} | {r['inside_min']:.1f} | {r['inside_mean']:.1f} | "
            f"{r['error_mean']:.2f} | {r['error_worst']:.2f} | {iou} | {r['presence_min']:.1f} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.real_study",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--splits", nargs="*", default=list(SPLITS), choices=list(SPLITS))
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2, 3, 4])
    parser.add_argument("--variant", action="append", default=[], help="config overrides")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "real_study")
    parser.add_argument("--cache-dir", type=Path, help="detector cache (default <out>/cache)")
    parser.add_argument("--analyse-only", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    path = args.out / "real.jsonl"
    if not args.analyse_only:
        from benchmarks.real_clip import label_clip

        labels = label_clip()
        cache = args.cache_dir or args.out / "cache"
        done = {(r["variant"], r["split"], r["seed"]) for r in load_records(path)}
        path.parent.mkdir(parents=True, exist_ok=True)
        for seed in args.seeds:
            for overrides in [parse_variant(v) for v in args.variant] or [{}]:
                for split in args.splits:
                    if (variant_name(overrides), split, seed) in done:
                        continue
                    row = record_one(labels, split, seed, overrides, cache)
                    logger.info("%s", row)
                    with path.open("a") as f:
                        f.write(json.dumps(row) + "\n")
    records = load_records(path)
    if args.analyse_only and args.variant:
        keep = {variant_name(parse_variant(v)) for v in args.variant}
        records = [r for r in records if r["variant"] in keep]
    if not records:
        sys.stderr.write(f"real_study: no records in {path}\n")
        return 2
    print(markdown_summary(analyse(records)))
    print()
    print(markdown_runs(records))
    return 0


if __name__ == "__main__":
    sys.exit(main())
