"""The study behind ``min_object_width``: which objects are thin, and what a larger input does.

Two parts:

- ``widths``: every object's width in its positive video's motion masks at the default
  60 px input (`lfd_nemo.sizing.object_width`, label-free), and the input size the rule
  gives it: the tabletop and bin objects and the real clip's person on every split. Records
  in ``benchmarks/studies/input_size/widths.jsonl``.
- ``carry``: the seed records of the new default (`benchmarks.seeds`) without retraining
  what the rule leaves as it was. The sizing only picks the input size; training at that
  size is bit for bit the training of a config that sets the size (tests/test_sizing.py).
  So a detector of the previous records whose size the rule keeps is the detector the new
  default trains, and a thin object's detector trained before with ``height`` set to its
  new size is too: both are loaded from the earlier caches (``--from``) under the config
  they were trained with, and put in the new cache under the new one. A detector no earlier
  cache holds is trained. Its records with the seed kept whole (before
  `lfd_nemo.extent_readout.split_seed`) are in ``benchmarks/studies/input_size/seeds_whole_seed``.

::

    python -m benchmarks.studies.input_size widths
    python -m benchmarks.studies.input_size carry --from /work/cache-all /work/cache-probe \\
        -- --seeds 0 1 2 3 4 --records benchmarks/results/seeds-NEW --cache-dir /work/cache-new
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
RECORDS = ROOT / "benchmarks" / "studies" / "input_size"
logger = logging.getLogger(__name__)


def _sizing_of(positive: Any, negatives: Sequence[Any], cfg: Any) -> Any:
    """`lfd_nemo.sizing.choose_input_size` of training inputs as `train_detector` takes them."""
    from lfd_nemo.sizing import choose_input_size
    from lfd_nemo.train import _load
    from lfd_nemo.video import Video, video_size

    original = positive.original_size if isinstance(positive, Video) else video_size(positive)
    base = cfg.input_size(original)
    pos = _load(positive, base, "positive video")
    negs = [_load(n, base, "negative video").frames for n in negatives]
    return choose_input_size(pos.frames, negs, cfg, original)


def widths() -> list[dict]:
    """One record per object (tabletop, bin) and real-clip split: its width and size."""
    from benchmarks.accuracy import demo_settings
    from benchmarks.baselines import load_ground_truth
    from benchmarks.real_clip import REAL_CLIP, label_clip
    from benchmarks.real_study import SPLITS, _clip_at
    from lfd_nemo.train import TrainConfig
    from lfd_nemo.video import Video

    cfg = TrainConfig()
    out = []
    for key in ("tabletop", "bin"):
        setting = demo_settings(ROOT)[key]
        objects = list(load_ground_truth(setting.ground_truth).objects)
        for obj in objects:
            pos, negs = setting.training_videos(obj, objects)
            s = _sizing_of(pos, negs, cfg)
            out.append({"setting": key, "object": obj, **s.to_dict(), "size": list(s.size)})
            logger.info("%s", out[-1])
    if REAL_CLIP.is_file():
        labels = label_clip()
        small = _clip_at(tuple(cfg.input_size((labels.width, labels.height))))
        for split, visitors in SPLITS.items():
            pos_idx, neg_idx, _ = dataclasses.replace(labels, test_visitors=list(visitors)).split()
            pos = Video(small.frames[pos_idx], small.original_size, small.fps, small.path)
            neg = Video(small.frames[neg_idx], small.original_size, small.fps, small.path)
            s = _sizing_of(pos, [neg], cfg)
            out.append({"setting": "real", "split": split, **s.to_dict(), "size": list(s.size)})
            logger.info("%s", out[-1])
    return out


class NotCarried(RuntimeError):
    """No earlier cache holds the detector (``carry --train-missing`` trains it)."""


def carry_from(
    caches: Sequence[Path],
    train_missing: bool,
    before_min_widths: Sequence[float] = (),
    new_fields: dict[str, Any] | None = None,
) -> None:
    """Make `benchmarks.accuracy.train_cached` load an earlier detector trained as the new
    default would train it (module docstring), or train it (``train_missing``).

    ``before_min_widths``: the ``min_object_width`` values the earlier detectors' configs may
    hold, tried in turn (none: they had no such field, the code before the sizing). Not
    checked here: the caller vouches that each leaves the earlier config's size unscaled
    (then it trains the same network as the new default, tests/test_sizing.py).
    ``new_fields``: config fields the earlier code did not have, each with the value that
    trains as it did (``half_blocks``: None for an unscaled input); a config holding that
    value is also looked up without the field."""
    import lfd_nemo.train
    from benchmarks.accuracy import cache_key
    from lfd_nemo.detector import Detector
    from lfd_nemo.sizing import scaled_config

    train = lfd_nemo.train.train_detector

    def carried(positive: Any, negatives: Sequence[Any], config: Any, **kwargs: Any) -> Any:
        sizing = _sizing_of(positive, negatives, config)
        before = scaled_config(config, sizing.scale).to_dict()
        befores = [{**before, "min_object_width": w} for w in before_min_widths]
        if not befores:
            before.pop("min_object_width")  # the field the earlier detectors' code did not have
            befores = [before]
        for field, value in (new_fields or {}).items():
            befores += [
                {k: v for k, v in b.items() if k != field} for b in befores if b.get(field) == value
            ]
        fps = [cache_key(positive, negatives, b) for b in befores]
        for fp, cache in itertools.product(fps, caches):
            path = cache / "detectors" / f"{fp}.pt"
            if path.is_file() and path.with_suffix(".json").is_file():
                det = Detector.load(path)
                if tuple(det.input_size) != sizing.size:  # cannot happen: the size is keyed
                    raise RuntimeError(f"{path}: input size {det.input_size} != {sizing.size}")
                det.metadata.update(sizing=sizing.to_dict(), carried_from=str(path))
                logger.info("carried %s (%dx%d px)", path.name, *sizing.size[::-1])
                return det
        if not train_missing:
            held = ", ".join(fps)
            raise NotCarried(f"no earlier cache holds {held} ({sizing.size[1]}x{sizing.size[0]})")
        return train(positive, negatives, config, **kwargs)

    lfd_nemo.train.train_detector = carried


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.studies.input_size")
    sub = parser.add_subparsers(dest="part", required=True)
    sub.add_parser("widths", help="write widths.jsonl")
    carry = sub.add_parser("carry", help="benchmarks.seeds with earlier detectors carried over")
    carry.add_argument("--from", dest="caches", type=Path, nargs="+", required=True)
    carry.add_argument("--train-missing", action="store_true", help="train what no cache has")
    carry.add_argument(
        "--before-min-width",
        type=float,
        nargs="+",
        default=[],
        help="min_object_width values the earlier detectors' configs may hold, tried in turn "
        "(default: they had no such field)",
    )
    carry.add_argument(
        "--before-half-blocks",
        action="store_true",
        help="the earlier detectors' code had no 'half_blocks' (None trains as it did)",
    )
    carry.add_argument("seeds_args", nargs=argparse.REMAINDER, help="-- then benchmarks.seeds'")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    if args.part == "widths":
        RECORDS.mkdir(parents=True, exist_ok=True)
        rows = widths()
        (RECORDS / "widths.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        return 0
    from benchmarks import seeds

    new_fields = {"half_blocks": None} if args.before_half_blocks else {}
    carry_from(args.caches, args.train_missing, args.before_min_width, new_fields)
    rest = [a for a in args.seeds_args if a != "--"]
    return seeds.main([*rest, "--workers", "0"])  # in this process, where the carry is set


if __name__ == "__main__":
    sys.exit(main())
