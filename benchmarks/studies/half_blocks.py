"""Can the cable's larger input cost less? Its last residual blocks at half the input's size.

Answer (2026-12-24, seeds 0-4, one thread; records in ``half_blocks/``): yes, with the
first block at full size, and adopted (`lfd_nemo.sizing.half_blocks_of`: an input the sizing
doubles runs its last ``depth - 1`` blocks at half size). With 3 blocks at half size the
cable is right (present, within 15 px) in every last frame of `all_top_left` and at both
ends of every `cow_top` demo on every seed (the plain 120x160 cable: seed 3's demo_07 read
on the phone, 66 px off), its tabletop error is 1.00 % mean against 1.14 % and its box IoU
0.78 as before; through both tasks with the seed's other default detectors (the seed
records, ``benchmarks/results/seeds-2026-12-24-half``) `all_top_left` succeeds on 40 of 40
last frames. The cable trains in 0.61x the plain one's time in a cold ``cow_top`` (275 s
against 447 s, 2 threads, one session; ``benchmarks/results/speed/``). With all 4 at half
size the phone confusion is back (seed 1: demo_06 and demo_08 read on the phone, two
`cow_top` demos 114-141 px off; the cable under its threshold in three demos of seeds 0
and 4), box IoU 0.69.

The study checks a draw's motion agreement at the 120 px it trains at; the default checks
it at the configured 60 px. Where the study's first draw failed at 120 px (seeds 1 and 3 of
``half3.jsonl``), the cable was trained again with the default config itself
(``--height 0``, ``default.jsonl``; both kept their first draw at 60 px); the other seeds'
first draws agree at 60 px too (``agreement.jsonl``), so they are the default's; its seed-3
line checks the study's second draw, not the default's cable.

Since 2026-12-23 the cable trains at 120x160 (`lfd_nemo.sizing`), four times the network's
work per frame of the configured 60x80, and it takes 1.9 times as long as at 90x120 in a cold
``cow_top``. `lfd_nemo.model.SpatialEncoder` can run its last ``half_blocks`` residual blocks
at half the input's size, after a 3x3 stride-2 conv, and add their features, upsampled, to
the full-size ones before them (``TrainConfig.half_blocks``). This study trains the cable at
120x160 with 4 (every block: the trunk's work of 60x80 plus a full-size stem) and 3 (the first
block at full size), everything else the default's, and scores it as `cable_size` scores the
plain 120x160 cable (``cable_size/cable.jsonl``, the default's network): tabletop error and
box IoU, the cable's presence and distance at both ends of every `all_top_left` and
`cow_top` demo. ``--summary`` prints the comparison.

One-off (not in ``run_all``), one thread per process, two processes::

    python -m benchmarks.studies.cable_size --seeds 0 1 2 3 4 --height 120 --half-blocks 4 \\
        --save DIR --out benchmarks/studies/half_blocks/half4.jsonl
    python -m benchmarks.studies.cable_size --seeds 0 1 2 3 4 --height 120 --half-blocks 3 \\
        --save DIR --out benchmarks/studies/half_blocks/half3.jsonl
    python -m benchmarks.studies.cable_size --seeds 1 3 --height 0 --save DIR \
        --out benchmarks/studies/half_blocks/default.jsonl  # the default config itself
    python -m benchmarks.studies.cable_size --agreement --seeds 0 2 4 3 --save DIR \
        --out benchmarks/studies/half_blocks/agreement.jsonl

The seed records (``benchmarks/results/seeds-2026-12-24-half``) put the default's cables in
caches with nothing trained, then carry the seed's other detectors over::

    python -m benchmarks.studies.cable_size --into-cache CACHE_HALF --height 120 \
        --half-blocks 3 --seeds 0 2 4 --save DIR --out /dev/null
    python -m benchmarks.studies.cable_size --into-cache NEW_CACHE --height 0 --seeds 1 3 \
        --save DIR_DEFAULT --out /dev/null  # under the default's own key
    python -m benchmarks.studies.input_size carry --from CACHE_HALF EARLIER_CACHES... \
        --before-min-width 3 0 --before-half-blocks -- --seeds 0 1 2 3 4 \
        --settings tabletop demos --records benchmarks/results/seeds-NEW --cache-dir NEW_CACHE
    python -m benchmarks.studies.half_blocks --summary
    python -m benchmarks.studies.half_blocks --speed  # the bare networks, one run (speed.log)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RECORDS = ROOT / "benchmarks" / "studies" / "half_blocks"
PLAIN = ROOT / "benchmarks" / "studies" / "cable_size" / "cable.jsonl"
FAR_PX = 15.0  # a present cable read farther than this from the truth: flagged (px)


def _by_seed(path: Path) -> dict[int, dict]:
    return {r["seed"]: r for r in map(json.loads, path.read_text().splitlines())}


def misses(ends: list[dict]) -> list[str]:
    """The demos whose last frame has the cable absent, or read over `FAR_PX` off (with the
    distance: the goal's region may still hold it)."""
    out = []
    for e in ends:
        if not e["present"][1]:
            out.append(f"{e['demo']} absent")
        elif e["px"][1] > FAR_PX:
            out.append(f"{e['demo']} {e['px'][1]:.0f} px off")
    return out


def summary_rows(*paths: Path) -> list[dict]:
    """Per seed of the records at ``paths`` (a seed in a later file replaces an earlier
    one's): what the table of `main` shows."""
    records: dict[int, dict] = {}
    for path in paths:
        records.update(_by_seed(path))
    rows = []
    for seed, r in sorted(records.items()):
        cow_wrong = [e["demo"] for e in r["cow_top_ends"] if not all(e["present"])]
        cow_wrong += [e["demo"] for e in r["cow_top_ends"] if max(e["px"]) > FAR_PX]
        rows.append(
            {
                "seed": seed,
                "error": r["error"],
                "iou": r["iou"],
                "misses": misses(r["ends"]),
                "cow_top_wrong": sorted(set(cow_wrong)),
                "draws": len(r["draws"]),
                "seconds_per_draw": round(r["seconds"] / len(r["draws"])),
            }
        )
    return rows


def speed(steps: int, frames: int) -> list[dict]:
    """The default network's training s/step and inference frames/s (bare network,
    `benchmarks.train_speed`, fp32) at 60x80 and at 120x160 with 0, 3 and 4 blocks at half
    size, in one run."""
    from benchmarks.train_speed import _inference_fps, _train_step_seconds

    rows = []
    for size, half in (((60, 80), 0), ((120, 160), 0), ((120, 160), 3), ((120, 160), 4)):
        rows.append(
            {
                "size": f"{size[0]}x{size[1]}",
                "half_blocks": half,
                "s_per_step": _train_step_seconds(4, 16, size, "fp32", steps, half_blocks=half),
                "fps": _inference_fps(4, 16, size, "fp32", frames, half_blocks=half),
            }
        )
    return rows


def print_speed(steps: int, frames: int) -> None:
    import torch

    rows = speed(steps, frames)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, fp32, bare network")
    plain = rows[1]
    for r in rows:
        print(
            f"{r['size']:8s} half_blocks {r['half_blocks']}: {r['s_per_step']:.3f} s/step "
            f"({r['s_per_step'] / plain['s_per_step']:.2f}x the plain 120x160), "
            f"{r['fps']:.0f} frames/s ({r['fps'] / plain['fps']:.2f}x)"
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--summary", action="store_true", help="print the comparison")
    parser.add_argument("--speed", action="store_true", help="time the networks (one run)")
    parser.add_argument("--steps", type=int, default=5, help="--speed: timed training steps")
    parser.add_argument("--frames", type=int, default=1024, help="--speed: frames timed")
    args = parser.parse_args(argv)
    if args.speed:
        print_speed(args.steps, args.frames)
        return
    variants = {
        "plain (the default of 2026-12-23)": [PLAIN],
        "half_blocks 4": [RECORDS / "half4.jsonl"],
        "half_blocks 3": [RECORDS / "half3.jsonl"],
        "the default since 2026-12-24 (half_blocks 3, motion check at 60 px)": [
            RECORDS / "half3.jsonl",
            RECORDS / "default.jsonl",
        ],
    }
    for name, paths in variants.items():
        rows = summary_rows(*paths)
        n = len(rows)
        absent = sum(m.endswith("absent") for r in rows for m in r["misses"])
        far = sum(len(r["misses"]) for r in rows) - absent
        print(
            f"{name}: tabletop error {sum(r['error'] for r in rows) / n:.3f} % mean "
            f"(worst seed {max(r['error'] for r in rows):.3f}), box IoU "
            f"{sum(r['iou'] for r in rows) / n:.3f}; all_top_left last frames: cable absent in "
            f"{absent}, over {FAR_PX:.0f} px off in {far} of {8 * n}; cow_top ends wrong "
            f"{sum(len(r['cow_top_wrong']) for r in rows)}; draws {sum(r['draws'] for r in rows)}"
        )
        for r in rows:
            print(
                f"  seed {r['seed']}: {r['error']:.3f} %, IoU {r['iou']:.3f}, misses "
                f"{r['misses'] or '-'}, cow_top {r['cow_top_wrong'] or '-'}, {r['draws']} "
                f"draw(s), {r['seconds_per_draw']} s a draw"
            )


if __name__ == "__main__":
    main()
