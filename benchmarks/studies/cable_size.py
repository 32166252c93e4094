"""Does a still larger input (the cable at 120x160, twice the configured 60x80) fix its misses
in `all_top_left`'s heap?

Answer (2026-12-23, seeds 0-4, one thread; records in ``cable_size/``): nearly. The cable is
present in 40 of 40 last frames (37 with the default's cables). Through the product's goal
and reward code with the seed's other default detectors (``full.jsonl``, seeds 1-4) the
task succeeds on 8, 8, 7 and 8 last frames (6, 8, 7 and 8 with the default's cable; seed
3's miss moved to demo_07, the cable read on the phone); seed 0 on 8 of 8 with the cable as
the only detector (``goals.jsonl``): 39 of 40. Tabletop
cable error 1.14 % mean against 1.24 % (worse on seeds 0 and 3), box IoU 0.78 against
0.70; a training step costs about 1.8x as much. Not adopted yet (docs/method.md, "What is left").

Since 2026-12-18 a thin object trains at up to 1.5 times the configured input
(`lfd_nemo.sizing`, ``min_object_width: 3``): the cable, 2.0 cells wide at 60x80, at 90x120.
That took `all_top_left` from 34 to 37-38 of 40 last frames over seeds 0-4; what is left is
the cable in the heap, found where it lies but scored under its presence threshold (seeds 1
and 3, demo_08; seed 1 also demo_06). This study trains the cable at 120x160 (4.0 cells
wide, what ``min_object_width: 4`` with a cap of 2 instead of 1.5 would give it), everything
else the default's, and scores it as the other cable studies do
(`benchmarks.studies.background_swap.train_scored`: tabletop error and box IoU, the
cable's presence and distance at both ends of every `all_top_left` and `cow_top` demo).
Training at a size the config sets is, bit for bit, the training of a sizing rule that picks
that size (tests/test_sizing.py), so the records are what such a rule would train. The
default's cables are `benchmarks.studies.restart_choice`'s kept restarts (same code, same
seeds; ``restart_choice/cable.jsonl``).

One-off (not in ``run_all``), one thread per process (about 16 minutes per seed with two
processes; ``--height 0`` trains the default's cable instead)::

    python -m benchmarks.studies.cable_size --seeds 0 1 2 3 4 --height 120 --save DIR \\
        --out benchmarks/studies/cable_size/cable.jsonl
    python -m benchmarks.studies.cable_size --goals --seeds 0 1 2 3 4 --save DIR \\
        --out benchmarks/studies/cable_size/goals.jsonl
    python -m benchmarks.studies.cable_size --full CACHE --seeds 1 2 3 4 --save DIR \\
        --out benchmarks/studies/cable_size/full.jsonl  # trains the default's 5: 30-40 min a seed
"""

from __future__ import annotations

from pathlib import Path

from lfd_nemo.batches import TrainingData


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


def main(argv: list[str] | None = None) -> None:
    from benchmarks.studies.background_swap import train_scored
    from benchmarks.studies.restart_choice import append_record, study_parser

    parser = study_parser(__doc__)
    parser.add_argument(
        "--height",
        type=int,
        default=120,
        help="the cable's input height, px (0: the default config, whose sizing gives 90)",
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
    args = parser.parse_args(argv)
    if (args.goals or args.full is not None) and args.save is None:
        parser.error("--goals and --full score the detectors in --save: give it")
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
    for seed in args.seeds:
        save = None if args.save is None else args.save / f"{args.object}_seed{seed}.pt"
        append_record(args.out, train_scored(TrainingData, seed, args.object, None, config, save))


if __name__ == "__main__":
    main()
