"""What the readout studies share: score the seed records' cached detectors, training nothing.

A readout study (`box_edges`, `part_join`) changes only how the extent head's maps are read,
so it scores every detector of the seed records (`benchmarks.seeds`) once per variant from
the cache, with the network run once per detector and frames (`maps_once`), and refuses to
train a detector the cache lacks (`refuse_training`: that job is skipped, not trained).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
MAPS_BUDGET = 2 * 10**8  # floats of maps kept (800 MB): a real-clip detector's, or a draw's demos


class NotCached(RuntimeError):
    """The study scores trained detectors only."""


def _refuse(*args, **kwargs):
    raise NotCached("a detector of the study is not in the cache")


def refuse_training() -> None:
    """Make training raise `NotCached` (`train_cached` imports `train_detector` from
    `lfd_nemo.train` when it has to train) and `Detector._maps` reuse maps (`maps_once`)."""
    import lfd_nemo.train
    from lfd_nemo.detector import Detector

    lfd_nemo.train.train_detector = _refuse
    Detector._maps = maps_once(Detector._maps)


def maps_once(maps: Callable) -> Callable:
    """`Detector._maps` that reuses a detector's maps of the same frames: the variants only
    change the readout, so the network runs once per detector and frames, not per variant."""
    last: dict = {}

    def cached(self, frames, with_extent=True):
        if self.metadata.get("fingerprint") is None:  # no name to know it by: run it
            return maps(self, frames, with_extent)
        key = (
            self.metadata.get("fingerprint"),
            with_extent,
            frames.shape,
            hashlib.blake2b(np.ascontiguousarray(frames).data).hexdigest(),
        )
        if key not in last:
            kept = sum(t.numel() for v in last.values() for t in v if t is not None)
            if kept > MAPS_BUDGET:
                last.clear()
            last[key] = maps(self, frames, with_extent)
        return last[key]

    return cached


def items(settings: Sequence[str]) -> tuple[dict[str, list[str]], Any]:
    """Setting -> what it scores (objects, the real clip's splits, ``[""]`` for ``demos``),
    and the real clip's labels where ``real`` is among them (else None)."""
    from benchmarks.accuracy import demo_settings
    from benchmarks.baselines import load_ground_truth
    from benchmarks.real_clip import label_clip
    from benchmarks.real_study import SPLITS

    out: dict[str, list[str]] = {"real": list(SPLITS), "demos": [""]}
    for key in ("tabletop", "bin"):
        if key in settings:
            out[key] = list(load_ground_truth(demo_settings(ROOT)[key].ground_truth).objects)
    return out, (label_clip() if "real" in settings else None)


def score_all(
    settings: Sequence[str],
    seeds: Sequence[int],
    variants: Sequence[Any],
    score: Callable[..., dict | None],
    out: Path | None,
) -> list[dict]:
    """``score(setting, item, seed, variant, labels)`` for every combination, skipping (with
    a line on stderr) a detector the cache lacks; each row printed and appended to `out`."""
    import torch

    torch.set_num_threads(1)
    refuse_training()
    what, labels = items(settings)
    rows = []
    for setting in settings:
        for seed in seeds:
            for item in what[setting]:
                for variant in variants:
                    row = score(setting, item, seed, variant, labels)
                    if row is None:
                        print(f"# not cached: {setting} {item} seed {seed}", file=sys.stderr)
                        break
                    rows.append(row)
                    print(json.dumps(row), flush=True)
                    if out:
                        out.parent.mkdir(parents=True, exist_ok=True)
                        with out.open("a") as fh:
                            fh.write(json.dumps(row) + "\n")
    return rows


def add_arguments(parser: argparse.ArgumentParser, settings: Sequence[str], default: list) -> None:
    """The options every readout study takes: seeds, settings, cache, records out/in."""
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--settings", nargs="+", choices=tuple(settings), default=default)
    parser.add_argument("--cache-dir", type=Path, help="the seed records' detector cache")
    parser.add_argument("--out", type=Path, help="append JSON lines here")
    parser.add_argument("--summary", type=Path, help="only summarise these records")


def run(
    parser: argparse.ArgumentParser,
    args: argparse.Namespace,
    variants: Sequence[Any],
    score: Callable[..., dict | None],
    summary: Callable[[Sequence[dict]], list[dict]],
) -> int:
    """A study's main: summarise ``--summary``'s records, or score every cached detector with
    ``score(setting, item, seed, variant, cache_dir, labels)`` and summarise that."""
    if args.summary:
        rows = [json.loads(line) for line in args.summary.read_text().splitlines() if line]
    else:
        if args.cache_dir is None:
            parser.error("--cache-dir is required to score detectors")

        def one(setting, item, seed, variant, labels):
            return score(setting, item, seed, variant, args.cache_dir, labels)

        rows = score_all(args.settings, args.seeds, variants, one, args.out)
    for row in summary(rows):
        print(json.dumps(row))
    return 0
