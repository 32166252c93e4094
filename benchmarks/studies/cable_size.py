"""Does a still larger input (the cable at 120x160, twice the configured 60x80) fix its misses
in `all_top_left`'s heap?

Answer (2026-12-23, seeds 0-4, one thread; records in ``cable_size/``): nearly, and adopted
(`lfd_nemo.sizing`: ``min_object_width: 4``, cap 2). The cable is present in 40 of 40 last
frames (37 with the 90x120 cables). Through the product's goal and reward code with the
seed's other default detectors (``full.jsonl``) the task succeeds on 8, 8, 8, 7 and 8 last
frames (8, 6, 8, 7 and 8 with the 90x120 cable; seed 3's miss moved to demo_07, the cable
read on the phone): 39 of 40. Tabletop cable error 1.14 % mean against 1.24 % (worse on
seeds 0 and 3), box IoU 0.78 against 0.70; the cable trains 1.88x as long (589 s against 313
s in a cold ``cow_top``). docs/method.md, "Input size", has the rest.

From 2026-12-18 to 2026-12-23 a thin object trained at up to 1.5 times the configured input
(`lfd_nemo.sizing`, ``min_object_width: 3``): the cable, 2.0 cells wide at 60x80, at 90x120.
That took `all_top_left` from 34 to 37-38 of 40 last frames over seeds 0-4; what is left is
the cable in the heap, found where it lies but scored under its presence threshold (seeds 1
and 3, demo_08; seed 1 also demo_06). This study trains the cable at 120x160 (4.0 cells
wide, what ``min_object_width: 4`` with a cap of 2 instead of 1.5 gives it), everything
else the default's, and scores it as the other cable studies do
(`benchmarks.studies.background_swap.train_scored`: tabletop error and box IoU, the
cable's presence and distance at both ends of every `all_top_left` and `cow_top` demo).
Training at a size the config sets is, bit for bit, the training of a sizing rule that picks
that size (tests/test_sizing.py), so the records are what such a rule would train. The
90x120 cables compared with are `benchmarks.studies.restart_choice`'s kept restarts (same
code, same seeds; ``restart_choice/cable.jsonl``), and ``full.jsonl``'s "default" rows are
the default of the day the records were made, the cable at 90x120 (since the adoption a
rerun's default is the study's size).

One-off (not in ``run_all``), one thread per process (about 16 minutes per seed with two
processes; ``--height 0`` trains the default config's cable instead, 120x160 since
2026-12-23, with three blocks at half size since 2026-12-24; ``--half-blocks N`` trains
the study's with N, `benchmarks.studies.half_blocks`)::

    python -m benchmarks.studies.cable_size --seeds 0 1 2 3 4 --height 120 --save DIR \\
        --out benchmarks/studies/cable_size/cable.jsonl
    python -m benchmarks.studies.cable_size --goals --seeds 0 1 2 3 4 --save DIR \\
        --out benchmarks/studies/cable_size/goals.jsonl
    python -m benchmarks.studies.cable_size --full CACHE --seeds 0 1 2 3 4 --save DIR \\
        --out benchmarks/studies/cable_size/full.jsonl  # trains the default's 5: 30-40 min a seed

The seed records of the new default (``benchmarks/results/seeds-2026-12-23-cable``) score
these detectors with nothing trained: ``--into-cache CACHE`` puts the study's cables in the
cache ``--full`` filled, then `benchmarks.studies.input_size` carries them over::

    python -m benchmarks.studies.cable_size --into-cache CACHE --seeds 0 1 2 3 4 --save DIR \\
        --out /dev/null
    python -m benchmarks.studies.input_size carry --from CACHE --before-min-width 3 0 -- \\
        --seeds 0 1 2 3 4 --settings tabletop demos --records benchmarks/results/seeds-NEW

The study's cables made their motion check at 120 px, the default's sizing makes it at the
configured 60 px; ``--agreement`` makes the second (``cable_size/agreement.jsonl``: 0.95-0.99
on every seed, each a first draw, so the default keeps the same draws)::

    python -m benchmarks.studies.cable_size --agreement --seeds 0 1 2 3 4 --save DIR \\
        --out benchmarks/studies/cable_size/agreement.jsonl
"""

from __future__ import annotations

from pathlib import Path

from lfd_nemo.batches import TrainingData

ROOT = Path(__file__).resolve().parents[2]


def goal_scores(det, obj: str) -> dict:
    """For measuring only: `obj`'s goal and success in each bundled task with `det` as the
    task's only detector (`benchmarks.demo_study.task_reward`, the product's goal and reward
    code), so success is `obj`'s own term: task -> relevant, the goal's distance to the true
    one (px) and the demos whose first or last frame succeeds."""
    import numpy as np

    from benchmarks.demo_study import TASKS, _truth, task_reward

    out = {}
    for task in TASKS:
        paths, demos, goal, rf = task_reward(task, {obj: det})
        first, last = [], []
        for path, demo in zip(paths, demos, strict=True):
            frames = np.concatenate([demo.first_frames[:1], demo.last_frames[:1]])
            ok = rf.evaluate(frames).success
            if ok[0]:
                first.append(path.stem)
            if ok[1]:
                last.append(path.stem)
        g = goal.objects[obj].goal
        true_goal = np.mean([_truth(p)[obj][1] for p in paths], axis=0)
        out[task] = {
            "relevant": obj in goal.relevant_objects,
            "goal_px": None if g is None else round(float(np.hypot(*(g.mean - true_goal))), 2),
            "success_first": first,
            "success_last": last,
        }
    return out


def full_scores(seed: int, obj: str, save: Path, cache: Path) -> list[dict]:
    """For measuring only: both bundled tasks scored as `benchmarks.seeds` scores a draw
    (`benchmarks.demo_study.score_draw`), once with the default's five detectors of `seed`
    and once with `obj`'s replaced by the study's (``save/<obj>_seed<seed>.pt``)."""
    from benchmarks.demo_study import draw_detectors, score_draw
    from lfd_nemo.detector import Detector

    detectors = draw_detectors(seed, {}, cache, 1)
    study = Detector.load(save / f"{obj}_seed{seed}.pt")
    records = []
    for name, det in (("default", detectors[obj]), ("study", study)):
        row = {"seed": seed, obj: name, "input_size": list(det.input_size)}
        records.append({**row, **score_draw({**detectors, obj: det})})
    return records


def _tabletop_videos(obj: str) -> tuple[Path, list[Path]]:
    """`obj`'s positive and negative training videos in the tabletop setting."""
    from benchmarks.accuracy import demo_settings
    from benchmarks.baselines import load_ground_truth

    setting = demo_settings(ROOT)["tabletop"]
    return setting.training_videos(obj, list(load_ground_truth(setting.ground_truth).objects))


def into_cache(
    seed: int, obj: str, height: int, save: Path, cache: Path, half_blocks: int = 0
) -> Path:
    """Put ``save/<obj>_seed<seed>.pt`` in `cache` under the key `train_cached` gives the
    config it was trained with (``height`` with ``min_object_width: 0``, or the default
    config where ``height`` is 0; ``half_blocks`` where not 0), so that
    `benchmarks.studies.input_size` ``carry`` (or `train_cached` itself, for the default
    config) finds it. Returns the cached path."""
    from benchmarks.accuracy import cache_key
    from lfd_nemo.detector import Detector
    from lfd_nemo.train_config import TrainConfig

    positive, negatives = _tabletop_videos(obj)
    fields: dict = {"seed": seed}
    if height:
        fields.update(height=height, min_object_width=0)
    if half_blocks:
        fields["half_blocks"] = half_blocks
    cfg = TrainConfig.from_dict(fields)
    fp = cache_key(positive, negatives, cfg.to_dict())
    det = Detector.load(save / f"{obj}_seed{seed}.pt")
    if det.metadata.get("config") != cfg.to_dict():
        raise RuntimeError(f"{obj}_seed{seed}.pt was not trained with {cfg.to_dict()}")
    det.name = obj  # as `train_cached` names what it trains
    det.metadata.update(fingerprint=fp)
    path = cache / "detectors" / f"{fp}.pt"
    det.save(path)
    return path


def agreement_at_configured_size(seed: int, obj: str, save: Path) -> dict:
    """For measuring only: the motion check of ``save/<obj>_seed<seed>.pt`` made as the
    sizing makes it, at the configured 60 px (`lfd_nemo.train`; the study trained with
    ``height`` set, so its own check ran at that height). A draw agreeing on at least
    `lfd_nemo.agreement.AGREEMENT_MIN` is one the default keeps too."""
    from lfd_nemo.agreement import AGREEMENT_MIN, motion_agreement
    from lfd_nemo.batches import val_mask
    from lfd_nemo.detector import Detector
    from lfd_nemo.train import _load
    from lfd_nemo.train_config import TrainConfig
    from lfd_nemo.video import video_size

    positive, negatives = _tabletop_videos(obj)
    cfg = TrainConfig()
    size = cfg.input_size(video_size(positive))
    pos = _load(positive, size, "positive video").frames
    negs = [_load(n, size, "negative video").frames for n in negatives]
    det = Detector.load(save / f"{obj}_seed{seed}.pt")
    agreement = motion_agreement(det, pos, negs, val_mask(len(pos), cfg.val_fraction))
    return {
        "object": obj,
        "seed": seed,
        "input_size": list(det.input_size),
        "checked_at": list(size),
        "agreement": None if agreement is None else round(agreement, 4),
        "agreement_at_input_size": det.metadata["agreement"],
        "draws": len(det.metadata["draws"]),
        "kept_by_default": agreement is None or agreement >= AGREEMENT_MIN,
    }


def main(argv: list[str] | None = None) -> None:
    from benchmarks.studies.background_swap import train_scored
    from benchmarks.studies.restart_choice import append_record, study_parser

    parser = study_parser(__doc__)
    parser.add_argument(
        "--height",
        type=int,
        default=120,
        help="the cable's input height, px (0: the default config, whose sizing gives 120)",
    )
    parser.add_argument(
        "--half-blocks",
        type=int,
        default=0,
        help="residual blocks at half the input size (`TrainConfig.half_blocks`)",
    )
    parser.add_argument("--save", type=Path, help="a folder for the detectors (cable_seed<N>.pt)")
    parser.add_argument(
        "--goals",
        action="store_true",
        help="train nothing: score the detectors in --save with `goal_scores`",
    )
    parser.add_argument(
        "--full",
        type=Path,
        metavar="CACHE",
        help="train nothing of the study: score the detectors in --save with the seed's four "
        "other default detectors (trained into or loaded from CACHE, one thread), and the "
        "default's five, through the product's goal and reward code (`full_scores`)",
    )
    parser.add_argument(
        "--into-cache",
        type=Path,
        metavar="CACHE",
        help="train nothing: put the detectors in --save (trained at --height, 0: the default "
        "config) in CACHE, keyed by their config, for `benchmarks.studies.input_size` carry",
    )
    parser.add_argument(
        "--agreement",
        action="store_true",
        help="train nothing: the motion check of the detectors in --save at the configured "
        "size, where the default's sizing makes it (`agreement_at_configured_size`)",
    )
    args = parser.parse_args(argv)
    reads_save = args.agreement or args.goals or (args.full or args.into_cache) is not None
    if reads_save and args.save is None:
        parser.error("--goals, --full, --into-cache and --agreement read the detectors in --save")
    if args.agreement:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        for seed in args.seeds:
            append_record(args.out, agreement_at_configured_size(seed, args.object, args.save))
        return
    if args.into_cache is not None:
        for seed in args.seeds:
            print(
                into_cache(
                    seed, args.object, args.height, args.save, args.into_cache, args.half_blocks
                )
            )
        return
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.full is not None:
        for seed in args.seeds:
            for record in full_scores(seed, args.object, args.save, args.full):
                append_record(args.out, record)
        return
    if args.goals:
        from lfd_nemo.detector import Detector

        for seed in args.seeds:
            det = Detector.load(args.save / f"{args.object}_seed{seed}.pt")
            record = {"object": args.object, "seed": seed, "input_size": list(det.input_size)}
            append_record(args.out, {**record, "goals": goal_scores(det, args.object)})
        return
    config = {"height": args.height, "min_object_width": 0} if args.height else {}
    if args.half_blocks:
        config["half_blocks"] = args.half_blocks
    for seed in args.seeds:
        save = None if args.save is None else args.save / f"{args.object}_seed{seed}.pt"
        append_record(args.out, train_scored(TrainingData, seed, args.object, None, config, save))


if __name__ == "__main__":
    main()
