"""The ``seeds`` step of `benchmarks.run_all`: issue 13's targets over seeds and splits.

``python -m benchmarks.run_all --seeds 0 1 2 3 4`` trains and scores, for every seed, with
the run's config (the default `TrainConfig`; ``--quick``: its smoke-test budget):

- ``tabletop`` and ``bin``: every object's detector on the setting's test video
  (`benchmarks.seed_study.record_one`: error, box IoU);
- ``demos``: that seed's tabletop draw through the product's goal and reward code on both
  bundled tasks (`benchmarks.demo_study.record_draw`). It reads the tabletop jobs' cache and
  waits for them, so it trains nothing twice;
- ``real``: the person detector of the real clip on every split of
  `benchmarks.real_study.SPLITS` (`benchmarks.real_study.record_one`).

Each job (one detector; one draw for ``demos``) runs on one torch thread in a worker process,
`WORKERS` at a time, so a rerun trains the same detectors and both cores are busy. Only the
parent process writes records: one JSON line per job, appended to
``<records>/<setting>.jsonl`` when the job ends, in the format of the study it comes from,
under the variant name of the config (``default`` for the default config). A job whose
record exists is skipped, so an interrupted run resumes where it stopped.
``<records>/run.json`` pins the config the records were made with (``{"variant", "config",
"seeds", "sessions": [{"commit", "started", "finished", "jobs", "workers", "threads"}],
"machine"}``); resuming with another config is an error: give it another folder. Detectors
are cached in their own folder: run_all's cache holds the two-thread detectors of the timed
``lfd-nemo extract``, and these are all one-thread.

Cost of seeds 0-4: 5 x (5 tabletop + 5 bin + 4 real) = 70 detectors (the bundled-task draws
train nothing). Estimated at ~90 s each on one bf16 core (~55 min on two); on the fp32 AMD
EPYC of the committed records (one thread, a shared machine, before freed memory was reused)
their medians were 336-512 s per detector, 10.7 CPU-hours in all: about 5.4 h on two
workers.

`benchmarks.targets` renders the ``seeds`` section of docs/benchmarks.md from a records
folder: issue 13's targets with pass/fail computed from the records, then per-seed tables.
Standalone, without `run_all`'s other steps (``--variant`` for another config than the
default, each config in its own ``--records`` folder)::

    python -m benchmarks.seeds --seeds 0 1 2 3 4 --records out/seeds  # train and score
    python -m benchmarks.seeds --seeds 1 --settings real --records out/seeds  # a part of it
    python -m benchmarks.seeds --records benchmarks/results/seeds-2026-12-24-half \\
        --docs docs/benchmarks.md  # only rewrite the section from committed records
"""

from __future__ import annotations

import argparse
import datetime
import functools
import json
import logging
import multiprocessing
import os
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmarks.seed_study import load_records, parse_variant, variant_name

logger = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = ("tabletop", "bin", "demos", "real")  # record files <records>/<setting>.jsonl
RUN_FILE = "run.json"
THREADS = 1  # torch threads per job
WORKERS = 2  # jobs at a time, one process each
#: Committed records that docs/benchmarks.md shows when a run has none of its own and no
#: ``--seeds-from``; None: the section says how to make them. Set it with a run of record.
OF_RECORD: Path | None = ROOT / "benchmarks" / "results" / "seeds-2026-12-24-half"

# ------------------------------------------------------------------------------ the jobs


@dataclass(frozen=True)
class Job:
    """One record to make: a detector (a seed's tabletop draw for ``demos``).

    Attributes:
        setting: one of `SETTINGS`.
        item: the object (``tabletop``, ``bin``), the split (``real``), "" (``demos``).
        seed: the config's seed.
    """

    setting: str
    item: str
    seed: int

    def __str__(self) -> str:
        return " ".join(filter(None, (self.setting, self.item, f"seed {self.seed}")))


def job_of(setting: str, record: Mapping[str, Any]) -> Job:
    """The job that made ``record`` (a row of ``<setting>.jsonl``)."""
    item = {"tabletop": "object", "bin": "object", "real": "split"}.get(setting)
    return Job(setting, "" if item is None else str(record[item]), int(record["seed"]))


def done_jobs(records: Path, variant: str) -> set[Job]:
    """Jobs of ``variant`` with a record in the folder ``records`` (one-thread draws only)."""
    done = set()
    for setting in SETTINGS:
        for r in load_records(records / f"{setting}.jsonl"):
            if r["variant"] == variant and (setting != "demos" or r["threads"] == THREADS):
                done.add(job_of(setting, r))
    return done


def plan(seeds: Sequence[int], items: Mapping[str, Sequence[str]], done: set[Job]) -> list[Job]:
    """The jobs still to run, seed by seed (a seed's records complete before the next's).

    Args:
        seeds: config seeds.
        items: setting -> its objects or splits (``[""]`` for ``demos``); a setting left
            out is not run.
        done: jobs already recorded (`done_jobs`), skipped.
    """
    jobs = [Job(s, i, seed) for seed in seeds for s in SETTINGS for i in items.get(s, ())]
    return [j for j in jobs if j not in done]


def _waits_for(job: Job, other: Job) -> bool:
    """A seed's draw reads its tabletop detectors from the cache: it runs after them."""
    return job.setting == "demos" and other.setting == "tabletop" and other.seed == job.seed


@dataclass(frozen=True)
class Context:
    """What the jobs share (sent to the worker processes).

    Attributes:
        overrides: `TrainConfig` overrides of the default (without the seed).
        cache: detector cache folder.
        labels: `benchmarks.real_clip.RealClipLabels`, needed by ``real`` jobs only.
    """

    overrides: dict[str, Any]
    cache: Path
    labels: Any = None


def run_job(job: Job, ctx: Context) -> dict:
    """Train (or load) and score one job; returns its record."""
    from benchmarks import demo_study, real_study, seed_study

    if job.setting in ("tabletop", "bin"):
        return seed_study.record_one(job.setting, job.item, job.seed, ctx.overrides, ctx.cache)
    if job.setting == "demos":
        return demo_study.record_draw(job.seed, ctx.overrides, ctx.cache, THREADS)
    if job.setting == "real":
        return real_study.record_one(ctx.labels, job.item, job.seed, ctx.overrides, ctx.cache)
    raise ValueError(f"unknown setting {job.setting!r}, expected one of {SETTINGS}")


def _one_thread() -> None:
    # before the job imports torch: its OpenMP pool then starts with one thread
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(THREADS)


def execute(
    jobs: Sequence[Job],
    work: Callable[[Job], dict],
    on_record: Callable[[Job, dict], None],
    workers: int = WORKERS,
) -> None:
    """Run ``jobs``, at most ``workers`` at a time, each in its own worker process.

    ``on_record`` runs in this process, once per finished job, in the order they finish, so
    only this process writes records. A job starts when every job it waits for is done (a
    seed's draw waits for that seed's tabletop jobs). When a job fails, no new job starts,
    the running ones are finished and recorded, then the first error is raised.

    Args:
        jobs: in the order to start them.
        work: job -> record; run in the workers, so picklable (a module-level function or
            a `functools.partial` of one).
        on_record: called with each job and its record.
        workers: worker processes; 0 runs every job in this process (tests, debugging).
    """
    waiting = list(jobs)

    def ready(running: Sequence[Job]) -> list[Job]:
        busy = [*waiting, *running]
        return [j for j in waiting if not any(_waits_for(j, k) for k in busy)]

    if workers <= 0:
        while waiting:
            job = ready(())[0]  # a tabletop job never waits, so one is always ready
            waiting.remove(job)
            on_record(job, work(job))
        return
    errors: list[BaseException] = []
    # spawn, not fork: a fork of a process whose OpenMP pool has started can hang
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=spawn, initializer=_one_thread) as pool:
        running: dict[Future, Job] = {}
        while running or (waiting and not errors):
            for job in [] if errors else ready(list(running.values())):
                if len(running) >= workers:
                    break
                waiting.remove(job)
                running[pool.submit(work, job)] = job
            if not running:  # cannot happen: a tabletop job never waits
                raise RuntimeError(f"no job can start: {', '.join(map(str, waiting))}")
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                job = running.pop(future)
                try:
                    record = future.result()
                except Exception as err:
                    logger.error("[seeds] %s failed: %s", job, err)
                    errors.append(err)
                    continue
                on_record(job, record)
    if errors:
        raise errors[0]


# ---------------------------------------------------------------------------- the run


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def _commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--abbrev=7"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        )
    except (OSError, subprocess.CalledProcessError):
        return None
    return out.stdout.strip() or None


def config_of(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The full `TrainConfig` of ``overrides`` (without its seed), as `run.json` holds it."""
    from lfd_nemo.train import TrainConfig

    cfg = TrainConfig.from_dict(dict(overrides)).to_dict()
    cfg.pop("seed")
    return cfg


def overrides_of(config: Any) -> dict[str, Any]:
    """A `TrainConfig`'s differences from the default, without the seed (its variant)."""
    from lfd_nemo.train import TrainConfig

    default = TrainConfig().to_dict()
    return {k: v for k, v in config.to_dict().items() if k != "seed" and v != default[k]}


def load_meta(records: Path) -> dict | None:
    path = records / RUN_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def _write_meta(records: Path, meta: dict) -> None:
    records.mkdir(parents=True, exist_ok=True)
    tmp = records / f".{RUN_FILE}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(meta, indent=1) + "\n")
    os.replace(tmp, records / RUN_FILE)


def _pin_config(records: Path, variant: str, config: dict) -> dict:
    """`run.json`'s contents, new or checked against this run's config."""
    from lfd_nemo.errors import InputError

    meta = load_meta(records)
    if meta is None:
        return {"variant": variant, "config": config, "seeds": [], "sessions": []}
    old = meta.get("config", {})
    if meta.get("variant") != variant or old != config:
        changed = sorted(k for k in set(old) | set(config) if old.get(k) != config.get(k))
        raise InputError(
            f"{records} holds records of config {meta.get('variant')!r} that differs from this "
            f"run's {variant!r} in {', '.join(changed) or 'its name'}: give this run another "
            "folder (run_all --out, seeds --records), or move the old records away"
        )
    return meta


def run(
    records: Path,
    cache: Path,
    seeds: Sequence[int],
    items: Mapping[str, Sequence[str]],
    overrides: Mapping[str, Any],
    labels: Callable[[], Any] | None = None,
    workers: int = WORKERS,
) -> dict:
    """Make the records of every job not yet recorded (module docstring).

    Args:
        records: folder of the ``<setting>.jsonl`` files and `RUN_FILE`.
        cache: detector cache folder.
        seeds: config seeds.
        items: setting -> objects or splits (see `plan`).
        overrides: `TrainConfig` overrides of the default, without the seed.
        labels: makes the real clip's labels (called once, only when a ``real`` job runs).
        workers: worker processes (0: in this process).

    Returns:
        ``{"records", "ran", "skipped"}``: the folder, jobs run and jobs found recorded.

    Raises:
        lfd_nemo.errors.InputError: ``records`` holds records of another config.
    """
    variant = variant_name(dict(overrides))
    meta = _pin_config(records, variant, config_of(overrides))
    done = done_jobs(records, variant)
    jobs = plan(seeds, items, done)
    skipped = len(plan(seeds, items, set())) - len(jobs)
    logger.info("[seeds] %d jobs to run, %d recorded before, in %s", len(jobs), skipped, records)
    if not jobs:
        return {"records": str(records), "ran": 0, "skipped": skipped}
    from benchmarks.run_all import _machine

    session = {"commit": _commit(), "started": _now(), "finished": None, "jobs": len(jobs)}
    session |= {"workers": workers, "threads": THREADS}
    meta["seeds"] = sorted(set(meta["seeds"]) | set(seeds))
    meta["sessions"].append(session)
    meta["machine"] = _machine()
    _write_meta(records, meta)
    need_labels = labels is not None and any(j.setting == "real" for j in jobs)
    ctx = Context(dict(overrides), cache, labels() if need_labels else None)
    count = [0]

    def on_record(job: Job, record: dict) -> None:
        path = records / f"{job.setting}.jsonl"
        with path.open("a") as f:
            f.write(json.dumps(record) + "\n")  # one write per line: a Ctrl-C leaves whole lines
        count[0] += 1
        logger.info("[seeds] %d/%d %s: %s", count[0], len(jobs), job, _brief(job, record))

    execute(jobs, functools.partial(run_job, ctx=ctx), on_record, workers)
    session["finished"] = _now()
    _write_meta(records, meta)
    return {"records": str(records), "ran": len(jobs), "skipped": skipped}


def _brief(job: Job, r: dict) -> str:
    if job.setting == "demos":
        return ", ".join(
            f"{t}: exact {v['exact']}, goal {v['goal_px_max']} px, success "
            f"{v['success_last']}/{v['demos']} last, {v['success_first']} first"
            for t, v in r["tasks"].items()
        )
    text = f"error {r['error']} %, IoU {r['iou']}"
    return f"inside {r['inside']} %, " + text if job.setting == "real" else text


def items(
    settings: Sequence[str] = ("tabletop", "bin", "real"), quick: bool = False
) -> tuple[dict[str, list[str]], list[str]]:
    """What to run of run_all's ``settings``: setting -> objects or splits, and skip notes.

    ``demos`` comes with ``tabletop``. A setting whose videos are missing is left out with a
    note. ``quick``: the first object of each setting and the first split only.
    """
    from benchmarks.accuracy import demo_settings
    from benchmarks.baselines import load_ground_truth
    from benchmarks.real_clip import REAL_CLIP
    from benchmarks.real_study import SPLITS

    out: dict[str, list[str]] = {}
    notes = []
    for key in ("tabletop", "bin"):
        if key not in settings:
            continue
        s = demo_settings(ROOT)[key]
        missing = [p for p in (s.test_video, s.ground_truth, s.objects_dir) if not p.exists()]
        if missing:
            notes.append(f"{key}: not rendered yet: {', '.join(shown(p) for p in missing)}")
            continue
        objects = list(load_ground_truth(s.ground_truth).objects)
        out[key] = objects[:1] if quick else objects
    if "tabletop" in out:
        from benchmarks.demo_study import TASKS

        missing = [t for t in TASKS if not any((ROOT / "demos" / t).glob("*.mp4"))]
        if missing:
            notes.append(f"demos: no demonstrations in demos/{', demos/'.join(missing)}")
        else:
            out["demos"] = [""]
    if "real" in settings:
        if REAL_CLIP.is_file():
            out["real"] = list(SPLITS)[:1] if quick else list(SPLITS)
        else:
            notes.append(f"real: {REAL_CLIP} not found")
    return out, notes


def shown(path: Path) -> str:
    """``path`` relative to the repository when inside it (for logs and docs)."""
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def has_records(records: Path) -> bool:
    return any(load_records(records / f"{s}.jsonl") for s in SETTINGS)


def load_all(records: Path) -> dict[str, list[dict]]:
    """Setting -> its records in the folder ``records`` (empty where there is no file)."""
    return {s: load_records(records / f"{s}.jsonl") for s in SETTINGS}


# --------------------------------------------------------------------------- the script


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.seeds",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--records", type=Path, default=ROOT / "out" / "seeds", help="folder")
    parser.add_argument("--seeds", type=int, nargs="*", default=[], help="train these seeds")
    parser.add_argument("--variant", default="", help="config overrides, e.g. extent=false")
    parser.add_argument("--cache-dir", type=Path, help="default: <records>_cache")
    parser.add_argument("--workers", type=int, default=WORKERS, help="0: in this process")
    parser.add_argument("--docs", type=Path, help="rewrite this file's seeds section")
    parser.add_argument(
        "--settings", nargs="+", choices=SETTINGS, default=list(SETTINGS), help="run only these"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    from benchmarks.targets import markdown, write_section
    from lfd_nemo.errors import InputError

    command = "python -m benchmarks.seeds --seeds"
    try:
        if args.seeds:
            from benchmarks.real_clip import label_clip

            cache = args.cache_dir or args.records.with_name(args.records.name + "_cache")
            todo, notes = items()
            todo = {s: v for s, v in todo.items() if s in args.settings}
            for note in notes:
                logger.warning("[seeds] skipped: %s", note)
            overrides = parse_variant(args.variant)
            run(args.records, cache, args.seeds, todo, overrides, label_clip, args.workers)
        if args.docs is not None:
            write_section(args.docs, args.records, command)
        else:
            print(markdown(args.records, command))
    except InputError as err:
        sys.stderr.write(f"seeds: error: {err}\n")
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
