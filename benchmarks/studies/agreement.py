"""The study behind rejecting bad draws (`lfd_nemo.agreement`): does motion agreement tell?

Takes the detectors of issue 13's seed records (``benchmarks/results/seeds-2026-12-17``:
the tabletop objects and the real clip's splits, each seed) from the detector cache they
were trained into, computes `lfd_nemo.agreement.motion_agreement` on each one's held-out
positive frames exactly as `lfd_nemo.train` does, and puts it beside the test result the
record holds (which used labels; the agreement uses none). A threshold that rejects the bad
draws and keeps every good one is what `AGREEMENT_MIN` must be.

The records were made before ``redraws`` existed, so the cache keys are those of the config
without it (`_fingerprint`). One-off (not in ``run_all``); its record is
``benchmarks/studies/agreement/records.jsonl`` (docs/method.md, "Rejecting a bad draw")::

    python -m benchmarks.studies.agreement --cache-dir CACHE
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import torch

from benchmarks.accuracy import _frames_digest
from benchmarks.real_clip import REAL_CLIP, label_clip
from benchmarks.real_study import SPLITS
from lfd_nemo.agreement import motion_agreement
from lfd_nemo.batches import TrainingData
from lfd_nemo.detector import Detector
from lfd_nemo.pipeline import fingerprint
from lfd_nemo.train import TrainConfig
from lfd_nemo.video import Video, file_digest, read_video

ROOT = Path(__file__).resolve().parents[2]
RECORDS = ROOT / "benchmarks/results/seeds-2026-12-17"
OUT = Path(__file__).with_suffix("") / "records.jsonl"
OBJECTS = ["cable", "cow", "cube", "marker", "phone"]


def _fingerprint(positive, negatives, seed: int) -> str:
    config = TrainConfig(seed=seed).to_dict()
    del config["redraws"]  # the records' detectors were trained before it existed

    def digest(v):
        return _frames_digest(v.frames) if isinstance(v, Video) else file_digest(v)

    return fingerprint(digest(positive), [digest(n) for n in negatives], config)


def _agreement(det: Detector, positive, negatives, seed: int) -> float | None:
    """`motion_agreement` on the held-out frames `train_detector` used."""
    cfg = TrainConfig(seed=seed)
    size = tuple(det.metadata["input_size"])
    pos = positive if isinstance(positive, Video) else read_video(positive, size)
    negs = [n if isinstance(n, Video) else read_video(n, size) for n in negatives]
    data = TrainingData(pos, negs, cfg)
    return motion_agreement(det, data.pos.numpy(), [n.numpy() for n in data.negs], data.val)


def _load(cache: Path, fp: str) -> Detector:
    path = cache / "detectors" / f"{fp}.pt"
    if not path.is_file():
        raise SystemExit(f"agreement: {path} is not in the cache: train the seed records first")
    return Detector.load(path)


def tabletop(cache: Path) -> list[dict]:
    demos = ROOT / "demos/objects"
    rows = []
    for rec in map(json.loads, (RECORDS / "tabletop.jsonl").open()):
        obj, seed = rec["object"], rec["seed"]
        pos = demos / f"{obj}.mp4"
        negs = [demos / f"{o}.mp4" for o in OBJECTS if o != obj] + [demos / "hand_only.mp4"]
        det = _load(cache, _fingerprint(pos, negs, seed))
        rows.append(
            {
                "setting": "tabletop",
                "what": obj,
                "seed": seed,
                "error": rec["error"],
                "agreement": _agreement(det, pos, negs, seed),
            }  # fmt: skip
        )
    return rows


def real(cache: Path) -> list[dict]:
    labels0 = label_clip(REAL_CLIP)
    rows, small = [], None
    for rec in map(json.loads, (RECORDS / "real.jsonl").open()):
        split, seed = rec["split"], rec["seed"]
        labels = dataclasses.replace(labels0, test_visitors=list(SPLITS[split]))
        pos_idx, neg_idx, _ = labels.split()
        if small is None:
            small = read_video(REAL_CLIP, TrainConfig().input_size((labels.width, labels.height)))
        pos = Video(small.frames[pos_idx], small.original_size, small.fps, small.path)
        neg = Video(small.frames[neg_idx], small.original_size, small.fps, small.path)
        det = _load(cache, _fingerprint(pos, [neg], seed))
        rows.append(
            {
                "setting": "real",
                "what": split,
                "seed": seed,
                "error": rec["error"],
                "inside": rec["inside"],
                "agreement": _agreement(det, pos, [neg], seed),
            }  # fmt: skip
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.studies.agreement")
    parser.add_argument("--cache-dir", type=Path, required=True)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rows = tabletop(args.cache_dir) + real(args.cache_dir)
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text("".join(json.dumps(r) + "\n" for r in rows))
    print("| setting | object / split | seed | error % | inside % | agreement |")
    print("|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: r["agreement"]):
        print(
            f"| {r['setting']} | {r['what']} | {r['seed']} | {r['error']:.2f} | "
            f"{r.get('inside', '')} | {r['agreement']:.3f} |"
        )
    good = [r["agreement"] for r in rows if r.get("inside", 100) >= 98]
    bad = [r["agreement"] for r in rows if r.get("inside", 100) < 98]
    worst_bad = max(bad, default=np.nan)
    print(f"\nlowest of the good draws: {min(good):.3f}; highest of the bad: {worst_bad:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
