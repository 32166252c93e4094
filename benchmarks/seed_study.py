"""Does a training change beat the default across seeds? The measurement behind `flip`,
`rotate`, `clutter` and `hard_negatives`.

One seed of one object says little: the same config gives 1-5 % on an object depending on
the seed, and the cow has reached 18 % on an unlucky draw (docs/method.md). This study
trains every object of a demo setting with each variant of the default config (written
out as overrides, e.g. ``rotate=false`` and ``rotate=true``) for several seeds, on one thread
(so a rerun trains the same detectors), and scores each detector on the setting's test
video (all visible frames after the baselines' init frame, % of the diagonal, as in the
benchmark tables). The analysis pairs runs of the same object and seed, so the seed's luck
cancels.

``python -m benchmarks.run_all --seeds 0 1 2 3 4`` records the default config over seeds
(`benchmarks.seeds`, two worker processes). To compare variants, run this study (about 90 s
per detector on one core; run two processes with different ``--seeds`` to use both cores)::

    python -m benchmarks.seed_study --seeds 0 1 2 --variant hard_negatives=1,rotate=false \\
        --variant hard_negatives=3,rotate=true --out benchmarks/results/seeds
    python -m benchmarks.seed_study --out benchmarks/results/seeds --analyse-only \\
        --reference clutter=0,flip=true,hard_negatives=1,rotate=false

Records are JSON lines in ``<out>/<setting>.jsonl``, one per detector: ``{"variant",
"object", "seed", "error", "under5", "iou", "val", "seconds"}`` (error and under5 in %;
``iou`` the mean box IoU with the ground truth's boxes, None for a detector without an
extent head, absent in records from before boxes); a detector already recorded is not
trained again. The analysis gives, per variant, the mean over seeds, the worst seed's mean,
the worst object's mean over seeds and the mean box IoU. A variant names its overrides of the
default *of its day*, so the committed records spell out every knob that has changed its
default since (``clutter=0,flip=true,hard_negatives=1,rotate=false`` is the default
before hard negatives and turns, 2026-12-15); with ``--analyse-only``, ``--variant`` picks
the rows to show.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = "default"


def variant_name(overrides: dict[str, Any]) -> str:
    """``{"flip": False}`` -> ``"flip=false"``; no overrides -> ``"default"``."""
    if not overrides:
        return DEFAULT
    return ",".join(f"{k}={json.dumps(v)}" for k, v in sorted(overrides.items()))


def parse_variant(text: str) -> dict[str, Any]:
    """``"flip=false,w_presence=1"`` -> ``{"flip": False, "w_presence": 1}`` (values are JSON)."""
    out: dict[str, Any] = {}
    for part in filter(None, text.split(",")):
        key, _, value = part.partition("=")
        out[key.strip()] = json.loads(value)
    return out


def record_one(setting_key: str, obj: str, seed: int, overrides: dict, cache: Path) -> dict:
    """Train (or load from ``cache``) one detector and score it on the test video."""
    import torch

    from benchmarks.accuracy import (
        _inits,
        demo_settings,
        eval_frames,
        normalised_errors,
        train_cached,
    )
    from benchmarks.baselines import load_ground_truth
    from lfd_nemo.train import TrainConfig

    torch.set_num_threads(1)
    setting = demo_settings(ROOT)[setting_key]
    truth = load_ground_truth(setting.ground_truth)
    # from_dict, as for a task file: "clutter=0" gives the float the default has, so the
    # detector has the same cache key as `lfd-nemo extract` with the same config
    cfg = TrainConfig.from_dict({"seed": seed, **overrides})
    positive, negatives = setting.training_videos(obj, list(truth.objects))
    det, _ = train_cached(positive, negatives, cfg, cache, obj)
    found = det.detect_video(setting.test_video)
    frames = eval_frames(truth.objects[obj], truth.segments, _inits({"methods": {}}, obj, truth))
    err = normalised_errors(found.xy[frames], truth.objects[obj].xy[frames], truth.diagonal)
    return {
        "variant": variant_name(overrides),
        "object": obj,
        "seed": seed,
        "error": round(float(np.nanmean(err)) * 100, 3),
        "under5": round(float(np.mean(err < 0.05)) * 100, 1),
        "iou": mean_box_iou(found.box, truth.objects[obj].box, frames),
        "val": min(v for _, v in det.metadata["val_losses"]),
        "seconds": det.metadata.get("seconds"),
    }


def mean_box_iou(found: np.ndarray | None, truth: np.ndarray, frames: np.ndarray) -> float | None:
    """Mean IoU of detected and true boxes over ``frames`` where the truth has a box.

    Args:
        found: ``(N, 4)`` detected inclusive boxes ``(x0, y0, x1, y1)``, px, or None for a
            detector without an extent head.
        truth: ``(N, 4)`` true boxes, NaN where the object has no segmentation.
        frames: ``(K,)`` int frame indices to score.

    Returns:
        The mean IoU in [0, 1], rounded to 4 digits (a missing detected box counts 0), or
        None when the detector reports no boxes or no scored frame has a true box.
    """
    from benchmarks.real_study import box_iou

    if found is None:
        return None
    frames = frames[np.isfinite(truth[frames]).all(axis=1)]
    if len(frames) == 0:
        return None
    with np.errstate(invalid="ignore"):
        iou = np.nan_to_num(box_iou(found[frames], truth[frames]), nan=0.0)
    return round(float(iou.mean()), 4)


def load_records(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def analyse(records: Sequence[dict], reference: str | None = None) -> list[dict]:
    """Per variant: means over seeds and objects, worst cases, box IoU and paired wins.

    Args:
        records: rows of `record_one` (rows without ``iou``, from before boxes, count as
            detectors without boxes).
        reference: the variant the others are compared with (default: the first recorded).

    Returns:
        One row per variant, the reference first: ``{"variant", "per_seed": {seed: mean},
        "mean", "seed_mean", "worst_seed", "worst_object", "worst_object_mean", "median",
        "worst", "under3", "runs", "iou", "better", "worse"}``. Errors are % of the
        diagonal: ``per_seed`` the mean over objects per seed, ``mean`` over every run,
        ``seed_mean`` over ``per_seed`` (the same when every seed has every object),
        ``worst_seed`` the largest of ``per_seed``, ``worst_object`` the object with the
        largest mean over seeds (``worst_object_mean``); ``iou`` the mean box IoU of the
        runs that report one (None when none does). ``better`` / ``worse`` count the (object,
        seed) pairs in which the variant's error is lower / higher than the reference's
        (None for the reference itself).
    """
    by: dict[str, dict[tuple[str, int], dict]] = {}
    for r in records:
        by.setdefault(r["variant"], {})[(r["object"], r["seed"])] = r
    if not by:
        return []
    ref = reference if reference in by else next(iter(by))
    base = {k: r["error"] for k, r in by[ref].items()}
    rows = []
    for name in sorted(by, key=lambda n: n != ref):
        runs = {k: r["error"] for k, r in by[name].items()}
        seeds = sorted({s for _, s in runs})
        per_seed = {s: float(np.mean([e for (o, t), e in runs.items() if t == s])) for s in seeds}
        objects = sorted({o for o, _ in runs})
        per_object = {
            o: float(np.mean([e for (p, _), e in runs.items() if p == o])) for o in objects
        }
        worst_object = max(per_object, key=per_object.__getitem__)
        ious = [r["iou"] for r in by[name].values() if r.get("iou") is not None]
        errors = np.array(list(runs.values()))
        paired = [(e, base[k]) for k, e in runs.items() if k in base]
        rows.append(
            {
                "variant": name,
                "per_seed": per_seed,
                "mean": float(errors.mean()),
                "seed_mean": float(np.mean(list(per_seed.values()))),
                "worst_seed": max(per_seed.values()),
                "worst_object": worst_object,
                "worst_object_mean": per_object[worst_object],
                "median": float(np.median(errors)),
                "worst": float(errors.max()),
                "under3": int((errors < 3).sum()),
                "runs": len(errors),
                "iou": float(np.mean(ious)) if ious else None,
                "better": None if name == ref else sum(e < b for e, b in paired),
                "worse": None if name == ref else sum(e > b for e, b in paired),
            }
        )
    return rows


def markdown(rows: Sequence[dict]) -> str:
    """One row per variant of `analyse`: per-seed means, then means and worst cases."""
    seeds = sorted({s for r in rows for s in r["per_seed"]})
    head = " | ".join(f"seed {s}" for s in seeds)
    lines = [
        f"| variant | {head} | mean | worst seed | worst object (its mean) | median run | "
        "worst run | runs < 3 % | box IoU | paired runs |",
        "|---|" + "---|" * (len(seeds) + 8),
    ]
    for r in rows:
        cells = " | ".join(f"{r['per_seed'][s]:.2f}" if s in r["per_seed"] else "" for s in seeds)
        vs = "reference" if r["better"] is None else f"better {r['better']}, worse {r['worse']}"
        iou = "-" if r.get("iou") is None else f"{r['iou']:.2f}"
        lines.append(
            f"| {r['variant']} | {cells} | {r['mean']:.2f} | {r['worst_seed']:.2f} | "
            f"{r['worst_object']} ({r['worst_object_mean']:.2f}) | {r['median']:.2f} | "
            f"{r['worst']:.2f} | {r['under3']}/{r['runs']} | {iou} | {vs} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.seed_study",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--setting", default="tabletop", choices=("tabletop", "bin"))
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    parser.add_argument("--objects", nargs="*", help="default: every object of the setting")
    parser.add_argument(
        "--variant",
        action="append",
        default=[],
        help="config overrides, e.g. flip=false (repeatable; none: the default config)",
    )
    parser.add_argument("--reference", help="variant to compare with (default: the first)")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "seed_study")
    parser.add_argument("--cache-dir", type=Path, help="detector cache (default <out>/cache)")
    parser.add_argument("--analyse-only", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    path = args.out / f"{args.setting}.jsonl"
    if not args.analyse_only:
        from benchmarks.accuracy import demo_settings
        from benchmarks.baselines import load_ground_truth

        truth = load_ground_truth(demo_settings(ROOT)[args.setting].ground_truth)
        objects = args.objects or list(truth.objects)
        variants = [parse_variant(v) for v in args.variant] or [{}]
        cache = args.cache_dir or args.out / "cache"
        done = {(r["variant"], r["object"], r["seed"]) for r in load_records(path)}
        path.parent.mkdir(parents=True, exist_ok=True)
        for seed in args.seeds:
            for overrides in variants:
                for obj in objects:
                    if (variant_name(overrides), obj, seed) in done:
                        continue
                    row = record_one(args.setting, obj, seed, overrides, cache)
                    logger.info("%s", row)
                    with path.open("a") as f:
                        f.write(json.dumps(row) + "\n")
                    done.add((row["variant"], obj, seed))
    records = load_records(path)
    if args.analyse_only and args.variant:
        keep = {variant_name(parse_variant(v)) for v in args.variant} | {args.reference}
        records = [r for r in records if r["variant"] in keep]
    rows = analyse(records, args.reference)
    if not rows:
        sys.stderr.write(f"seed_study: no records in {path}\n")
        return 2
    print(f"{args.setting}: test error, % of the diagonal (mean over objects per seed)")
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
