"""Would choosing another restart fix the cable's misses in `all_top_left`? Not seed 1's.

Answer (2026-12-23, records in ``cable.jsonl``): seed 1's kept restart is its only good
one (the others' centres agree with motion on 0.14 and 0.00 of held-out frames), so no
selection or consensus fixes its two misses. 7 of the 15 restarts over seeds 0-4 lock onto
something else (agreement 0.00-0.14, tabletop error 9-22 %), on three seeds two of three,
so a consensus would follow the wrong majority. The rung's validation loss kept a good
restart on every seed and the lowest-error one on four; at seed 3 restart 2 is better
(0.94 against 1.33 %, present in all 8 last frames against 7), which its validation loss
and its motion agreement after 120 steps both say.

The default trains three restarts to 80 steps and keeps the one with the lowest validation
loss for 40 more (`lfd_nemo.train._race_restarts`). Issue 13 asks whether a consensus of
restarts or another label-free selection score would serve better; this study asks it where
the one target left fails: the cable, whose seed-1 draw is under its presence threshold at
the end of demo_06 and demo_08.

For each seed, every restart of the default's cable (one thread, so a rerun trains the same
networks) is trained on to the default's 120 steps, as if it had been kept, and finished as
`lfd_nemo.train._train_draw` finishes the kept one (extent head, presence calibration,
motion agreement). Per restart it records the label-free scores a selection could use (the
rung's validation loss, the final one, the motion agreement, the calibration's balanced
accuracy) and, for measuring only, the tabletop test video's error and box IoU
(`benchmarks.seed_study.record_one`'s) and the cable's confidence, presence and distance to
the truth on the first and last frame of every `all_top_left` demo.

One-off (not in ``run_all``); records in ``benchmarks/studies/restart_choice/``
(docs/method.md, "What is left"); seeds 0, 1 and 4 were recorded by this file's first
version, a script outside the repository with the same training and scoring code (its
records lack ``seconds`` and ``redrawn_by_default``; their kept restarts reproduce the seed
records' cables: validation loss and tabletop error equal)::

    python -m benchmarks.studies.restart_choice --seeds 0 1 2 3 4 \\
        --out benchmarks/studies/restart_choice/cable.jsonl

About 12 minutes per seed on one thread (three restarts of the 90x120 cable, the default
until 2026-12-23, to 120 steps; a rerun now trains the default's 120x160 cable);
a restart whose loss is not finite stops the study (none did).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OBJECT = "cable"


def demo_ends(det, obj: str, task: str = "all_top_left") -> list[dict]:
    """`det`'s confidence, presence and distance to the truth (px) on the first and last
    frame of every demo of `task`."""
    from lfd_nemo.video import read_ends

    ends = []
    for demo in sorted((ROOT / "demos" / task).glob("*.mp4")):
        first_last = read_ends(demo, 1)
        xy = json.loads(demo.with_suffix(".json").read_text())["objects"][obj]["xy"]
        r = det.detect(np.concatenate([first_last.first, first_last.last]))
        ends.append(
            {
                "demo": demo.stem,
                "conf": [round(float(c), 2) for c in r.confidence],
                "present": [bool(p) for p in r.present],
                "px": [
                    round(float(np.hypot(*(r.xy[i] - np.array(xy[j])))), 1)
                    for i, j in ((0, 0), (1, -1))
                ],
            }
        )
    return ends


def score_detector(det, obj: str) -> dict:
    """For measuring only: `det`'s tabletop test error (% of the diagonal) and box IoU
    (`benchmarks.seed_study.record_one`'s), and its `demo_ends` in `all_top_left` with the
    count of first and last frames where it calls `obj` present."""
    from benchmarks.accuracy import _inits, demo_settings, eval_frames, normalised_errors
    from benchmarks.baselines import load_ground_truth
    from benchmarks.seed_study import mean_box_iou

    setting = demo_settings(ROOT)["tabletop"]
    truth = load_ground_truth(setting.ground_truth)
    scored = eval_frames(truth.objects[obj], truth.segments, _inits({"methods": {}}, obj, truth))
    found = det.detect_video(setting.test_video)
    err = normalised_errors(found.xy[scored], truth.objects[obj].xy[scored], truth.diagonal)
    ends = demo_ends(det, obj)
    return {
        "error": round(float(np.nanmean(err)) * 100, 3),
        "iou": mean_box_iou(found.box, truth.objects[obj].box, scored),
        "last_present": sum(e["present"][1] for e in ends),
        "first_present": sum(e["present"][0] for e in ends),
        "ends": ends,
    }


def restarts_of(obj: str, seed: int) -> list[dict]:
    """Every restart of `obj`'s default draw at `seed`, trained to the default's steps and
    scored (module docstring)."""
    import torch

    from benchmarks.accuracy import demo_settings
    from benchmarks.baselines import load_ground_truth
    from lfd_nemo import train
    from lfd_nemo.agreement import AGREEMENT_MIN, motion_agreement
    from lfd_nemo.batches import TrainingData
    from lfd_nemo.model import resolve_precision
    from lfd_nemo.sizing import choose_input_size
    from lfd_nemo.train_config import TrainConfig
    from lfd_nemo.video import video_size

    torch.set_num_threads(1)
    setting = demo_settings(ROOT)["tabletop"]
    truth = load_ground_truth(setting.ground_truth)
    positive, negatives = setting.training_videos(obj, list(truth.objects))
    cfg = TrainConfig.from_dict({"seed": seed})
    assert train.halving_rungs(cfg) == [cfg.rung_steps]  # one rung, as below
    # the input size and videos as `train.train_detector` chooses them
    original = video_size(positive)
    size = cfg.input_size(original)
    pos = train._load(positive, size, "positive video")
    negs = [train._load(v, size, "negative video") for v in negatives]
    checked = (pos.frames, [n.frames for n in negs])
    sizing = choose_input_size(*checked, cfg, original)
    cfg = dataclasses.replace(cfg, half_blocks=sizing.half_blocks)  # since 2026-12-24
    targets = sizing.targets
    if sizing.size != size:
        size, targets = sizing.size, None
        pos = train._load(positive, size, "positive video")
        negs = [train._load(v, size, "negative video") for v in negatives]
    # the race's data, validation batches and restarts as `train._train_draw` makes them
    precision = resolve_precision(cfg.precision)
    data = TrainingData(pos, negs, cfg, targets)
    gen = train.seed_everything(cfg.seed)
    val_batches = [data.batch(data.valid, cfg.batch_size, gen) for _ in range(cfg.val_batches)]
    runs = [train._Run(i, cfg, precision) for i in range(cfg.restarts)]
    t0 = time.perf_counter()
    rung = {}
    for run in runs:  # the rung: each to rung_steps, validated once
        while run.steps < cfg.rung_steps:
            run.step(data)
        run.validate(val_batches)
        rung[run.index] = run.best_val
    for run in runs:  # then every one on, as the kept one goes on
        while run.steps < cfg.steps:
            run.step(data)
            if run.steps % cfg.val_every == 0:
                run.validate(val_batches)
        if run.val_history[-1][0] != run.steps:
            run.validate(val_batches)
    kept = min(runs, key=lambda r: rung[r.index]).index
    records = []
    for run in runs:
        model, _, _, _ = train._finish_network(run, data, cfg, precision, False, False)
        det = train._uncalibrated_detector(model, size, cfg, precision)
        calibration = train._calibrate_presence(det, pos, negs)
        agreement = motion_agreement(det, *checked, data.val)
        score = score_detector(det, obj)
        records.append(
            {
                "object": obj,
                "seed": seed,
                "restart": run.index,
                "kept_by_default": run.index == kept,
                # the default would train another draw (seed + 1000) instead of this one
                "redrawn_by_default": run.index == kept
                and agreement is not None
                and agreement < AGREEMENT_MIN,
                "rung_val": round(rung[run.index], 5),
                "final_val": round(run.best_val, 5),
                "best_step": run.best_step,
                "threshold": round(det.threshold, 3),
                **calibration,
                "agreement": None if agreement is None else round(agreement, 4),
                **score,
                "seconds": round(time.perf_counter() - t0, 1),
            }
        )
    return records


def emit_record(record: dict, out: Path | None) -> None:
    """Append `record` to `out` (its folder made if missing) and print it; print only
    without `out`."""
    if out is None:
        print(json.dumps(record), flush=True)
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    append_record(out, record)


def append_record(out: Path, record: dict) -> None:
    """Append `record` to the JSON-lines file `out` and print it without its per-demo ends."""
    with out.open("a") as f:
        f.write(json.dumps(record) + "\n")
    print({k: v for k, v in record.items() if "ends" not in k}, flush=True)


def study_parser(doc: str) -> argparse.ArgumentParser:
    """The cable studies' command line: ``--seeds``, ``--object`` and ``--out`` (a JSON-lines
    file, appended to; `append_record`)."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--object", default=OBJECT)
    parser.add_argument("--out", type=Path, required=True)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = study_parser(__doc__).parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for seed in args.seeds:
        for record in restarts_of(args.object, seed):
            append_record(args.out, record)


if __name__ == "__main__":
    main()
