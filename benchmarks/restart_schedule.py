"""How to spend the training budget on restarts: the measurement behind the default schedule.

For every tabletop object and several random restarts, train one run to ``--steps`` and
record at each checkpoint (a) the validation loss on held-out frames, the only signal
training has, on 4 and on 16 minibatches, and (b) the test error on the rearrange video (all
visible frames, % of the diagonal), which training never sees. Successive-halving schedules
are then replayed on these records: each schedule picks runs by validation loss exactly as
`lfd_nemo.train` does, and we look up the test error of what it picked.

Not part of `run_all` (about 9 minutes per seed of 3 restarts on the 2-core machine)::

    python -m benchmarks.restart_schedule --seeds 2 --out benchmarks/results/restarts
    python -m benchmarks.restart_schedule --out benchmarks/results/restarts --analyse-only \\
        --plot docs/method_restarts.png

The committed records were made by earlier, ad-hoc versions of `record` on the same
internals: seed 1 with ``--restarts 4`` (this script reproduces its values exactly, checked
at step 40), seed 2 with the defaults above, and seed 0 with 4 restarts, ``--steps 200`` and
checkpoints every 40 steps to 200, before 16-batch validation existed (its ``val16`` is
null, and the replay skips it there). All of them, and `record`, train without mirror
augmentation (``flip=False``): the study predates it.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

from benchmarks.accuracy import demo_settings
from benchmarks.baselines import load_ground_truth
from lfd_nemo.train import schedule_steps

logger = logging.getLogger(__name__)

#: name -> (restarts, rungs, final steps) replayed on the records.
SCHEDULES: dict[str, tuple[int, list[int], int]] = {
    "3 restarts, rung 40 and 80, to 160": (3, [40, 80], 160),
    "3 restarts, rung 80, to 120 (default)": (3, [80], 120),
    "3 restarts, rung 80, to 160": (3, [80], 160),
    "2 restarts, rung 80, to 120": (2, [80], 120),
    "2 restarts, rung 40, to 120": (2, [40], 120),
    "1 run, 80 steps": (1, [], 80),
    "1 run, 120 steps": (1, [], 120),
    "1 run, 160 steps": (1, [], 160),
}


def record(seed: int, restarts: int, steps: int, checkpoints: list[int]) -> dict:
    """Train ``restarts`` runs per tabletop object; validation and test error per checkpoint."""
    import torch

    from lfd_nemo.batches import TrainingData
    from lfd_nemo.detector import Detector
    from lfd_nemo.model import SpatialEncoder, resolve_precision
    from lfd_nemo.train import TrainConfig, _losses, _Run, seed_everything
    from lfd_nemo.video import read_video

    setting = demo_settings()["tabletop"]
    truth = load_ground_truth(setting.ground_truth)
    # unmirrored, as the committed records (they predate `flip`; benchmarks/seed_study.py
    # measures it)
    cfg = TrainConfig(seed=seed, steps=steps, flip=False)
    size = cfg.input_size((truth.width, truth.height))
    test = read_video(setting.test_video, size)
    diagonal = float(np.hypot(truth.width, truth.height))

    def test_error(run: _Run, obj: str) -> float:
        model = SpatialEncoder(cfg.depth, cfg.channels)
        model.load_state_dict(run.average.state_dict())
        d = Detector(model, size, 0.0, precision=run.precision).detect(
            test.frames, test.original_size
        )
        t = truth.objects[obj]
        ok = t.visible & np.isfinite(t.xy).all(axis=1)
        return float(np.linalg.norm(d.xy[ok] - t.xy[ok], axis=1).mean() / diagonal * 100)

    @torch.no_grad()
    def val_loss(run: _Run, batches: list) -> float:
        run.average.eval()
        gen = torch.Generator().manual_seed(12345)
        return float(
            np.mean(
                [
                    float(_losses(run.average, f, cfg.batch_size, cfg, run.precision, gen)["total"])
                    for f in batches
                ]
            )
        )

    out: dict = {"seed": seed, "steps": steps, "objects": {}}
    for obj in truth.objects:
        positive, negatives = setting.training_videos(obj, list(truth.objects))
        data = TrainingData(
            read_video(positive, size), [read_video(n, size) for n in negatives], cfg
        )
        gen = seed_everything(cfg.seed)
        batches = [data.batch(data.valid, cfg.batch_size, gen) for _ in range(16)]
        rows = []
        for i in range(restarts):
            run = _Run(i, cfg, resolve_precision(cfg.precision))
            for c in checkpoints:
                while run.steps < c:
                    run.step(data)
                row = {
                    "restart": i,
                    "step": c,
                    "val4": val_loss(run, batches[:4]),
                    "val16": val_loss(run, batches),
                    "test": test_error(run, obj),
                }
                logger.info("%s %s", obj, row)
                rows.append(row)
        out["objects"][obj] = rows
    return out


def replay(rows: list[dict], restarts: int, rungs: list[int], final: int, key: str) -> float:
    """Test error of the checkpoint a schedule keeps, choosing by validation loss ``key``."""
    table = {(r["restart"], r["step"]): r for r in rows}
    alive = list(range(restarts))
    seen: dict[int, list[tuple[float, int]]] = {r: [] for r in alive}
    done = 0
    for rung in rungs:  # as lfd_nemo.train: rank by best validation so far, keep the better half
        for r in alive:
            seen[r].append((table[(r, rung)][key], rung))
        alive = sorted(alive, key=lambda r: min(seen[r])[0])[: (len(alive) + 1) // 2]
        done = rung
    best = alive[0]
    for step in sorted({s for _, s in table}):
        if done < step <= final:
            seen[best].append((table[(best, step)][key], step))
    return table[(best, min(seen[best])[1])]["test"]


def analyse(records: list[dict]) -> list[dict]:
    """Per schedule and validation size: mean test error over objects, per seed."""
    out = []
    for name, (n, rungs, final) in SCHEDULES.items():
        for key in ("val4", "val16"):
            per_seed = []
            for rec in records:
                objs = rec["objects"].values()
                if any(max(r["restart"] for r in rows) + 1 < n for rows in objs):
                    continue
                if any(final > max(r["step"] for r in rows) for rows in objs):
                    continue
                if any(r.get(key) is None for rows in objs for r in rows):
                    continue
                per_seed.append(
                    float(np.mean([replay(rows, n, rungs, final, key) for rows in objs]))
                )
            if per_seed:
                steps = schedule_steps(n, rungs, final)
                out.append(
                    {"schedule": name, "validation": key, "steps": steps, "per_seed": per_seed}
                )
    return out


def plot(records: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    colours: dict[str, str] = {}
    for rec in records:
        for obj, rows in rec["objects"].items():
            colour = colours.setdefault(obj, f"C{len(colours)}")
            for r in sorted({row["restart"] for row in rows}):
                mine = [row for row in rows if row["restart"] == r]
                steps, test = [m["step"] for m in mine], [m["test"] for m in mine]
                ax[0].plot(steps, test, "-", color=colour, alpha=0.4)
                val = [(m["val16"], m["test"]) for m in mine if m.get("val16") is not None]
                if val:
                    ax[1].scatter(*zip(*val, strict=True), s=10, color=colour)
    for obj, colour in colours.items():
        ax[1].scatter([], [], s=10, color=colour, label=obj)
    ax[1].legend(fontsize=8)
    ax[0].set(
        xlabel="training step",
        ylabel="test error, % of diagonal",
        yscale="log",
        title="every run (object x restart x seed)",
    )
    ax[1].set(
        xlabel="validation loss (16 batches)",
        ylabel="test error, % of diagonal",
        xscale="log",
        yscale="log",
        title="what selection sees vs what it gets",
    )
    for a in ax:
        a.yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    ax[1].xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    ax[1].xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--restarts", type=int, default=3)
    ap.add_argument("--steps", type=int, default=160)
    ap.add_argument("--checkpoints", type=int, nargs="+", default=[40, 80, 120, 160])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/restarts"))
    ap.add_argument("--analyse-only", action="store_true", help="replay the JSONs in --out")
    ap.add_argument("--plot", type=Path, help="PNG of every run's test error")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.analyse_only:
        for seed in args.seeds:
            rec = record(seed, args.restarts, args.steps, args.checkpoints)
            (args.out / f"seed{seed}.json").write_text(json.dumps(rec))
    records = [json.loads(p.read_text()) for p in sorted(args.out.glob("seed*.json"))]
    print(f"{'schedule':42s} {'val':5s} {'steps':>5s}  mean test error % per seed -> mean")
    for row in analyse(records):
        seeds = " ".join(f"{v:5.2f}" for v in row["per_seed"])
        print(
            f"{row['schedule']:42s} {row['validation']:5s} {row['steps']:5d}  {seeds}"
            f" -> {np.mean(row['per_seed']):.2f}"
        )
    if args.plot:
        plot(records, args.plot)


if __name__ == "__main__":
    main()
