"""Reproduce docs/benchmarks.md's generated sections: ``python -m benchmarks.run_all``.

The accuracy, ablation and speed tables, and with ``--seeds`` the seed runs; sections that
another script writes (ONNX, memory, LeRobot, Ray, the studies) name it there.

Steps (each writes one JSON file under ``--out``, default ``out/bench/``, and is skipped
when that file exists, so an interrupted run resumes where it stopped; ``--force`` redoes
them):

1. ``speed_train``: `benchmarks.train_speed` (paper config in fp32 vs the default), alone on
   the machine with every thread.
2. ``speed_extract``: `benchmarks.extract_speed` on ``tasks/cow_top.yaml``: a cold run (new
   empty cache; trains the five tabletop detectors) and three warm runs, alone on the
   machine. Its detectors are then copied into ``--cache-dir``, so the tabletop accuracy
   table scores the very detectors ``lfd-nemo extract`` trained.
3. ``real_labels``: label the real person clip (`benchmarks.real_clip`).
4. ``baselines_<setting>``: template matching and trackers on each test video, run by
   ``--baseline-python`` (default: ``out/venv-contrib/bin/python`` when it exists, which
   adds the opencv-contrib trackers; else this interpreter), one core per subprocess.
5. ``nemo_<setting>``: one detector per object (default `TrainConfig`), cached in
   ``--cache-dir`` (default ``<out>/cache``), and its detections in the test video.
   Steps 4 and 5 overlap: a background thread runs baselines on one core while detectors
   train on one thread (always one, so a rerun trains the same detectors; NEMO's training
   seconds in the accuracy tables are therefore not speed figures; steps 1, 2 and the
   ablations are); when the detectors are done, this thread takes baselines too.
6. ``accuracy_<setting>``: scores of every method (always recomputed from 4 and 5); bar
   chart ``docs/bench_<setting>.png``.
7. ``ablations``: `benchmarks.ablations` on one tabletop object, every thread.
8. ``seeds``, only with ``--seeds 0 1 2 3 4`` (hours: `benchmarks.seeds` gives the cost),
   issue 13's runs over seeds, tabletop, bin, bundled tasks and real-clip splits, two
   one-thread worker processes; records in ``<out>/seeds/``, resumable job by job.
9. the generated sections of ``docs/benchmarks.md`` (text outside them is kept). The
   ``seeds`` section shows ``--seeds-from DIR`` (committed records), else ``<out>/seeds/``
   when it has records, else `benchmarks.seeds.OF_RECORD`, else how to make them.

A setting whose videos are missing (demos not rendered, real clip absent) is skipped with
a note, never an error. ``--quick`` is a smoke test of every step on a tiny budget (first
object only, a few training steps, two baselines, a small-budget extract, and the seeds
step on one seed, the first object of each setting and the first split); it writes only
under ``out/bench_quick/`` and never touches ``docs/``.
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import os
import platform
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

logger = logging.getLogger("benchmarks.run_all")

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "benchmarks.md"
SETTINGS = ("tabletop", "bin", "real")
NEMO_THREADS = 1  # torch threads of the accuracy tables' training (see `run`)


@dataclass
class Options:
    """What `run` does (from the command line)."""

    out: Path = ROOT / "out" / "bench"  # results folder
    quick: bool = False  # smoke test: tiny budget, nothing under docs/
    force: bool = False  # redo steps whose result exists
    cache_dir: Path | None = None  # detector cache; None: <out>/cache
    baseline_python: Path | None = None  # interpreter that runs the baselines
    settings: tuple[str, ...] = SETTINGS  # which settings to run
    ablations: bool = True  # run the ablation step
    speed: bool = True  # run the speed steps
    docs: Path | None = None  # markdown to update; None: docs/benchmarks.md (quick: <out>)
    seeds: tuple[int, ...] = ()  # seeds of the seeds step; (): no seeds step (quick: seed 0)
    seeds_from: Path | None = None  # records of the seeds section; None: see `_seed_records`
    steps_done: list[str] = field(default_factory=list)


def _atomic_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, path)


def _step(opts: Options, name: str, fn: Callable[[], Any]) -> Any:
    """Run ``fn`` unless ``<out>/<name>.json`` exists; store and return its result."""
    path = opts.out / f"{name}.json"
    if path.is_file() and not opts.force:
        logger.info("[%s] done before: %s", name, path)
        result = json.loads(path.read_text())
        if isinstance(result, dict) and "_load" in result:
            LOAD.append(result["_load"])
        return result
    logger.info("[%s] running", name)
    t0 = time.perf_counter()
    result = fn()
    if isinstance(result, dict):
        result.setdefault("_seconds", round(time.perf_counter() - t0, 1))
        result.setdefault("_load", round(os.getloadavg()[1], 1))  # 5-min load at the end
        LOAD.append(result["_load"])
    _atomic_json(path, result)
    opts.steps_done.append(name)
    logger.info("[%s] %.0f s -> %s", name, time.perf_counter() - t0, path)
    return result


def _train_config(quick: bool) -> Any:
    from lfd_nemo.train import TrainConfig

    if quick:
        return TrainConfig(steps=30, restarts=1, val_every=10)
    return TrainConfig()


def _baseline_python(opts: Options) -> Path:
    if opts.baseline_python is not None:
        return opts.baseline_python
    contrib = ROOT / "out" / "venv-contrib" / "bin" / "python"
    return contrib if contrib.is_file() else Path(sys.executable)


def _run_baselines(opts: Options, video: Path, gt: Path, objects: Sequence[str] | None) -> dict:
    out = opts.out / f".baselines_{video.stem}.raw.json"
    cmd = [str(_baseline_python(opts)), "-m", "benchmarks.baselines", str(video), str(gt)]
    cmd += ["-o", str(out), "--threads", "1"]  # one core; detectors train on the rest
    if opts.quick:
        cmd += ["--methods", "TM_CCOEFF_NORMED", "MIL"]
    if objects:
        cmd += ["--objects", *objects]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run(cmd, check=True, cwd=ROOT, env=env)
    data = json.loads(out.read_text())
    out.unlink()
    return data


def _setting_inputs(key: str) -> tuple[Any, str | None]:
    """The setting (or None) and why it is skipped (or None)."""
    from benchmarks.accuracy import demo_settings
    from benchmarks.real_clip import REAL_CLIP

    if key == "real":
        return None, (None if REAL_CLIP.is_file() else f"{REAL_CLIP} not found")
    s = demo_settings(ROOT)[key]
    missing = [p for p in (s.test_video, s.ground_truth, s.objects_dir) if not p.exists()]
    if missing:
        return s, f"not rendered yet: {', '.join(str(p.relative_to(ROOT)) for p in missing)}"
    return s, None


@dataclass
class _Job:
    """One setting's inputs."""

    key: str
    title: str
    gt: Path
    video: Path
    setting: Any = None  # accuracy.Setting for the demo settings
    objects: list[str] | None = None  # restrict to these objects (quick mode)
    labels: Any = None  # real_clip.RealClipLabels for the real clip


def _jobs(opts: Options, results: dict) -> list[_Job]:
    from benchmarks import real_clip as rc
    from benchmarks.baselines import load_ground_truth

    jobs = []
    for key in opts.settings:
        setting, skip = _setting_inputs(key)
        if skip:
            logger.warning("[%s] skipped: %s", key, skip)
            results[key] = {"_skipped": skip}
            continue
        if key == "real":
            gt = opts.out / "real_clip_gt.json"
            labels = rc.label_clip()
            _step(opts, "real_labels", lambda labels=labels: rc.summary(labels))
            if not gt.is_file() or opts.force:
                rc.write_ground_truth(labels, gt)
            title = "Real clip: a person walks up to a table (observation)"
            jobs.append(_Job(key, title, gt, rc.REAL_CLIP, labels=labels))
        else:
            gt = setting.ground_truth
            objects = list(load_ground_truth(gt).objects)[:1] if opts.quick else None
            jobs.append(_Job(key, setting.title, gt, setting.test_video, setting, objects))
    return jobs


def run(opts: Options) -> dict:
    """Run every step (see the module docstring); returns ``{setting: result or skip note}``.

    The baselines (single-threaded OpenCV, in a subprocess) run in a background thread
    while this process trains detectors, so the two share the cores instead of queueing.
    """
    import numpy as np
    import torch

    from benchmarks import accuracy as acc
    from benchmarks import real_clip as rc
    from benchmarks import seeds
    from lfd_nemo.errors import InputError

    if opts.seeds_from is not None and not seeds.has_records(opts.seeds_from):
        # before any step: a mistyped folder would otherwise blank the section at the end
        raise InputError(f"--seeds-from {opts.seeds_from}: no seed records there")
    opts.out.mkdir(parents=True, exist_ok=True)
    cache = opts.cache_dir or opts.out / "cache"
    cfg = _train_config(opts.quick)
    plots_dir = opts.out if opts.quick else ROOT / "docs"
    results: dict[str, Any] = {}
    jobs = _jobs(opts, results)

    if opts.speed:
        results["speed"] = _speed(opts, cache)
    base: dict[str, Any] = {}
    failure: list[BaseException] = []
    todo = list(jobs)  # settings whose baselines have not started
    lock = threading.Lock()

    def baselines() -> None:
        while True:
            with lock:
                if not todo or failure:
                    return
                j = todo.pop(0)
            fn = functools.partial(_run_baselines, opts, j.video, j.gt, j.objects)
            base[j.key] = _step(opts, f"baselines_{j.key}", fn)

    def background() -> None:
        try:
            baselines()
        except BaseException as err:  # re-raised in the main thread
            failure.append(err)

    worker = threading.Thread(target=background, name="baselines", daemon=True)
    worker.start()
    nemo: dict[str, Any] = {}
    threads = torch.get_num_threads()
    try:
        # Leave a core to the baselines (an oversubscribed OpenMP pool is far slower than a
        # smaller one), and always the same number of threads, whether the baselines are
        # still running or not: float sums depend on how the work is split across threads,
        # so a thread count that followed the baselines' progress would make the trained
        # detectors, and every NEMO number, depend on timing.
        torch.set_num_threads(NEMO_THREADS)
        for j in jobs:
            if j.key == "real":
                fn = functools.partial(acc.nemo_real, j.gt, j.video, cfg, cache)
            else:
                fn = functools.partial(acc.nemo_demo, j.setting, cfg, cache, j.objects)
            nemo[j.key] = _step(opts, f"nemo_{j.key}", fn)
        baselines()  # the detectors are done: help with the baselines still waiting
    finally:
        with lock:
            todo.clear()  # on an error or Ctrl-C here, the worker stops after its current one
        worker.join()
        torch.set_num_threads(threads)
    if failure:
        raise failure[0]
    # after the baselines: the ablations' training times are measured on an idle machine
    if opts.ablations:
        results["ablations"] = _ablations(opts, cfg, cache, plots_dir)
    results["seeds"] = _seeds_step(opts, cfg)  # last: it times nothing, and takes longest
    for j in jobs:
        # scoring is cheap and depends on both inputs: always redone, never stale
        res = acc.score_setting(j.key, j.title, j.gt, base[j.key], nemo[j.key], j.labels)
        _atomic_json(opts.out / f"accuracy_{j.key}.json", res)
        plot = acc.plot_setting(res, plots_dir / f"bench_{j.key}.png")
        res["_plot"] = plot.name if plot else None
        if j.labels is not None:
            person = nemo[j.key]["objects"]["person"]
            det = np.array([[np.nan, np.nan] if p is None else p for p in person["xy"]], float)
            present = np.asarray(person["present"], dtype=bool)
            sheet = rc.contact_sheet(
                j.labels, plots_dir / "bench_real_labels.png", detections=det, present=present
            )
            res["_sheet"] = sheet.name
        results[j.key] = res
    _write_docs(opts, results, cfg)
    return results


TASK = ROOT / "tasks" / "cow_top.yaml"  # the task whose extract is timed


def _speed(opts: Options, cache: Path) -> dict:
    """Steps ``speed_train`` and ``speed_extract``: run first, alone on the machine."""
    from benchmarks import train_speed

    steps, frames = (1, 32) if opts.quick else (2, 256)  # the paper's fp32 step takes 8-15 s here
    train = _step(opts, "speed_train", lambda: train_speed.measure(steps, frames))
    _, skip = _setting_inputs("tabletop")
    if skip:
        logger.warning("[speed_extract] skipped: %s", skip)
        return {"train": train, "extract": {"_skipped": skip}}
    extract = _step(opts, "speed_extract", lambda: _extract_speed(opts, cache))
    return {"train": train, "extract": extract}


def _extract_speed(opts: Options, cache: Path) -> dict:
    """Cold + warm ``lfd-nemo extract`` on a new cache, whose detectors then join ``cache``."""
    import torch

    from benchmarks import extract_speed

    work = opts.out / ".extract_speed"
    shutil.rmtree(work, ignore_errors=True)
    try:
        task = _quick_task(work) if opts.quick else TASK
        figures = extract_speed.measure(task, work / "cache", work / "runs", warm_runs=3)
        # The tabletop accuracy table scores these very detectors (same cache key: videos
        # + config): what a user's extract trains, on every thread, is what gets measured.
        dest = cache / "detectors"
        dest.mkdir(parents=True, exist_ok=True)
        made = sorted((work / "cache" / "detectors").glob("*.pt"))
        for pt in made:
            for f in (pt, pt.with_suffix(".json")):  # metadata last: marks the entry whole
                if not (dest / f.name).exists():
                    shutil.copyfile(f, dest / f.name)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    figures["task"] = str(TASK.relative_to(ROOT)) + (" (quick budget)" if opts.quick else "")
    figures["threads"] = torch.get_num_threads()  # what the CLI ran with (its default)
    return figures


def _quick_task(work: Path) -> Path:
    """`TASK` with absolute paths and the quick training budget (for ``--quick``)."""
    import yaml

    data = yaml.safe_load(TASK.read_text())
    here = TASK.parent

    def absolute(p: str) -> str:
        return str((here / p).resolve()) if "*" not in p else str(here.resolve() / p)

    data["objects"] = {k: absolute(v) for k, v in data["objects"].items()}
    data["negatives"] = [absolute(v) for v in data.get("negatives", [])]
    data["demonstrations"] = [absolute(v) for v in data["demonstrations"]]
    cfg, default = _train_config(True).to_dict(), _train_config(False).to_dict()
    data["detector"] = {k: v for k, v in cfg.items() if v != default[k]}
    path = work / "quick_task.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _busy_load() -> float:
    """A 5-minute load above this means other jobs ran: this run alone keeps every core
    busy (two threads or two processes on two cores), which reads as a load of ~cores."""
    return (os.cpu_count() or 1) + 0.5


def _load_note(result: dict) -> str:
    load = result.get("_load")
    if load is None:
        return "load not recorded"
    text = f"5-minute load average {load} when the step ended"
    if load > _busy_load():
        text += ": above the core count, so other jobs shared the machine and these figures "
        text += "are slower than on an idle one"
    return text


def _speed_markdown(speed: dict) -> str:
    train, extract = speed["train"], speed["extract"]
    lines = ["## Training and inference speed", ""]
    paper, ours = train["rows"]
    fast = "bf16 autocast + channels_last" if ours["precision"] == "bf16" else "fp32"
    lines += [
        f"Measured by `python -m benchmarks.run_all` (step `speed_train`: "
        f"`benchmarks.train_speed.measure({train['steps']}, {train['frames']})`) on "
        f"{_machine()}, {train['threads']} threads, CPU capability "
        f"{train['cpu_capability']}, before any other step starts ({_load_note(train)}). "
        "One training step = one III-C minibatch "
        f"of 50 frames (forward, backward, Adam), the mean of {train['steps']} steps after a "
        f"warm-up; inference on {train['frames']} frames in batches of up to 256.",
        "",
        "| config | precision | s / training step | inference frames/s |",
        "|---|---|---|---|",
        f"| {paper['config']} | fp32 | {paper['s_per_step']:.2f} | {paper['fps']:.1f} |",
        f"| {ours['config']} | {fast} | {ours['s_per_step']:.3f} | {ours['fps']:.0f} |",
        f"| ratio | | {train['train_ratio']:.1f}x faster | {train['fps_ratio']:.1f}x more |",
        "",
        f"- Inference: **{ours['fps']:.0f} frames/s** at the default input size (target >= 300).",
        f"- The default trains {train['default_steps']} steps (restarts and rungs together): "
        f"{ours['s_per_step'] * train['default_steps']:.0f} s of steps at this rate; "
        "validation, decoding and calibration come on top (next table).",
        "",
    ]
    if "_skipped" in extract:
        return "\n".join(lines + [f"`lfd-nemo extract`: skipped: {extract['_skipped']}.", ""])
    per = [v for v in extract.get("train_s", {}).values() if v is not None]
    warm = ", ".join(f"{w:.1f}" for w in extract["warm_s"])
    lines += [
        f"`lfd-nemo extract {extract['task']}` (step `speed_extract`), each run the real CLI "
        f"in a fresh process ({extract['threads']} threads), so the figures include "
        "start-up, imports, decoding and writing every output; the cold run starts from an "
        f"empty detector cache ({_load_note(extract)}):",
        "",
        "| run | seconds | target |",
        "|---|---|---|",
        f"| cold: trains {len(per)} detectors, then everything else | "
        f"{extract['cold_s']:.0f} | < 300 |",
        "| one detector's training, inside the cold run | "
        + (f"{min(per):.0f}-{max(per):.0f}" if per else "?")
        + " | <= 60 |",
        f"| warm: nothing to train (median of {len(extract['warm_s'])}: {warm}) | "
        f"{extract['warm_median_s']:.1f} | < 15 |",
        "",
    ]
    return "\n".join(lines)


def _ablations(opts: Options, cfg: Any, cache: Path, plots_dir: Path) -> dict:
    from benchmarks import ablations as ab

    setting, skip = _setting_inputs("tabletop")
    if skip:
        logger.warning("[ablations] skipped: %s", skip)
        return {"_skipped": skip}
    from benchmarks.baselines import load_ground_truth

    objects = list(load_ground_truth(setting.ground_truth).objects)
    # quick mode trains only the first object: ablate that one, so its default is cached
    obj = "cow" if "cow" in objects and not opts.quick else objects[0]
    variants = ab.QUICK_VARIANTS if opts.quick else None
    res = _step(opts, "ablations", lambda: ab.run_ablations(setting, obj, cfg, cache, variants))
    plot = ab.plot_ablations(res, plots_dir / "bench_ablations.png")
    res["_plot"] = plot.name if plot else None
    return res


@dataclass(frozen=True)
class SeedPlan:
    """What the ``seeds`` step runs (`benchmarks.seeds.run`)."""

    seeds: tuple[int, ...]  # config seeds
    items: dict[str, list[str]]  # setting -> objects or splits
    notes: list[str]  # settings left out, and why
    records: Path  # records folder
    cache: Path  # detector cache of the step


def _seed_plan(opts: Options) -> SeedPlan | None:
    """The seeds step of this run: None without ``--seeds`` (``--quick``: seed 0 or the first)."""
    from benchmarks import seeds

    if not opts.seeds and not opts.quick:
        return None
    chosen = (opts.seeds[:1] or (0,)) if opts.quick else tuple(opts.seeds)
    items, notes = seeds.items(opts.settings, opts.quick)
    return SeedPlan(chosen, items, notes, opts.out / "seeds", opts.out / "seeds_cache")


def _seeds_step(opts: Options, cfg: Any) -> dict | None:
    """Step ``seeds``: resumable job by job (no step JSON: more seeds can be added later)."""
    from benchmarks import seeds
    from benchmarks.real_clip import label_clip

    plan = _seed_plan(opts)
    if plan is None:
        return None
    for note in plan.notes:
        logger.warning("[seeds] skipped: %s", note)
    overrides = seeds.overrides_of(cfg)
    res = seeds.run(plan.records, plan.cache, plan.seeds, plan.items, overrides, label_clip)
    if res["ran"]:
        opts.steps_done.append("seeds")
    return res


def _seed_records(opts: Options) -> Path:
    """The records folder the ``seeds`` section shows (module docstring, step 9)."""
    from benchmarks import seeds

    own = opts.out / "seeds"
    if opts.seeds_from is not None:
        return opts.seeds_from
    if opts.quick or opts.seeds or seeds.has_records(own) or seeds.OF_RECORD is None:
        return own
    return seeds.OF_RECORD


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import torch

    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"torch {torch.__version__}, {platform.system()}"
    )


def _accuracy_markdown(results: dict, cfg: Any, opts: Options) -> str:
    from benchmarks import accuracy as acc

    lines = [
        "## Accuracy: NEMO vs template matching and trackers",
        "",
        f"Measured by `python -m benchmarks.run_all` on {_machine()}; load average "
        f"{_load_text()}"
        + (
            " (above the core count, other jobs shared the machine: any seconds below are "
            "slower than on an idle one)"
            if LOAD and max(LOAD) > _busy_load()
            else ""
        )
        + (" (**--quick smoke test: not real numbers**)" if opts.quick else "")
        + ".",
        "",
        "Error = distance to the true position / image diagonal, over the frames where the "
        "object is visible after the baselines' init frame (the same frames for every "
        "method); SE = standard error from 2-second blocks of frames. NEMO uses the default "
        f"`TrainConfig` ({_config_line(cfg)})" + _detectors_note(results) + ".",
        "",
        "Extra supervision, which NEMO never gets:",
        "",
    ]
    for kind, text in acc.SUPERVISION.items():
        lines.append(f"- {kind}: {text}")
    lines += [
        "- the init frame is the first test frame where at least 80 % of the object is "
        "visible; on the real clip, that frame of each test visitor (every new person gets "
        "a new box).",
        "",
    ]
    for key in SETTINGS:
        r = results.get(key)
        if r is None:
            continue
        if "_skipped" in r:
            lines += [f"### {key}", "", f"Skipped: {r['_skipped']}.", ""]
            continue
        lines.append(acc.markdown_setting(r, r.get("_plot")))
        if r.get("_sheet"):
            lines += [
                "Test frames of the real clip: green box and red dot = the label, blue dot = "
                'NEMO\'s estimate where NEMO says the person is present ("NEMO: absent" in '
                "the title where it says not).",
                "",
                f"![real clip labels and NEMO]({r['_sheet']})",
                "",
            ]
    return "\n".join(lines)


def _detectors_note(results: dict) -> str:
    extract = (results.get("speed") or {}).get("extract") or {}
    tabletop = (results.get("tabletop") or {}).get("nemo") or {}
    reused = bool(tabletop) and all(v.get("cached") for v in tabletop.values())
    if "cold_s" not in extract or not reused:
        return "; each detector trained on one thread next to the baselines"
    return (
        "; the tabletop detectors are the ones the timed cold `lfd-nemo extract "
        f"{extract['task']}` trained ({extract['threads']} threads, below), the others "
        "trained on one thread next to the baselines"
    )


#: 5-minute load averages at the end of each step (read back for steps done before).
LOAD: list[float] = []


def _load_text() -> str:
    if not LOAD:
        return "not recorded (results from an older run)"
    return f"{min(LOAD):.1f}-{max(LOAD):.1f} (5-minute averages when the steps ended)"


def _config_line(cfg: Any) -> str:
    d = cfg.to_dict()
    keys = ("height", "depth", "channels", "steps", "restarts", "w_presence", "readout")
    return ", ".join(f"{k}={d[k]}" for k in keys if k in d)


def replace_block(text: str, name: str, body: str, after: str | None = None) -> str:
    """``text`` with its generated block ``name`` replaced by ``body``.

    A missing block goes right after the block ``after`` when there is one, else at the end.
    """
    begin, end = f"<!-- BEGIN generated:{name} -->", f"<!-- END generated:{name} -->"
    block = f"{begin}\n{body.rstrip()}\n{end}"
    if begin in text and end in text:
        a = text.index(begin)
        b = text.index(end) + len(end)
        return text[:a] + block + text[b:]
    anchor = f"<!-- END generated:{after} -->"
    if after is not None and anchor in text:
        b = text.index(anchor) + len(anchor)
        return text[:b] + "\n\n" + block + text[b:]
    return text.rstrip() + "\n\n" + block + "\n"


def _write_docs(opts: Options, results: dict, cfg: Any) -> None:
    from benchmarks import ablations as ab

    doc = opts.docs or (opts.out / "benchmarks.md" if opts.quick else DOC)
    text = doc.read_text() if doc.is_file() else (DOC.read_text() if DOC.is_file() else "")
    text = replace_block(text, "accuracy", _accuracy_markdown(results, cfg, opts))
    if results.get("speed") is not None:
        text = replace_block(text, "speed", _speed_markdown(results["speed"]))
    abl = results.get("ablations")
    if abl is not None:
        body = "## Ablations\n\n" + (
            f"Skipped: {abl['_skipped']}.\n"
            if "_skipped" in abl
            else ab.markdown_ablations(abl, abl.get("_plot"))
        )
        text = replace_block(text, "ablations", body)
    from benchmarks.targets import SPREAD_FIGURE
    from benchmarks.targets import markdown as seeds_markdown

    command = "python -m benchmarks.run_all " + ("--quick" if opts.quick else "--seeds")
    body = seeds_markdown(_seed_records(opts), command, figure=doc.parent / SPREAD_FIGURE)
    text = replace_block(text, "seeds", body, after="accuracy")
    doc.parent.mkdir(parents=True, exist_ok=True)
    tmp = doc.with_name(f".{doc.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, doc)
    logger.info("wrote %s", doc)


def parse_options(argv: Sequence[str] | None = None) -> Options:
    """`Options` from the command line (see ``--help``)."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.run_all",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--quick", action="store_true", help="smoke test on a tiny budget")
    parser.add_argument("--out", type=Path, help="results folder (default out/bench[_quick])")
    parser.add_argument("--force", action="store_true", help="redo steps that are done")
    parser.add_argument("--cache-dir", type=Path, help="detector cache (default <out>/cache)")
    parser.add_argument("--baseline-python", type=Path, help="interpreter for the baselines")
    parser.add_argument("--settings", nargs="*", choices=SETTINGS, default=list(SETTINGS))
    parser.add_argument("--no-ablations", action="store_true", help="skip the ablations")
    parser.add_argument("--no-speed", action="store_true", help="skip the speed steps")
    parser.add_argument("--docs", type=Path, help="markdown file to update")
    parser.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=[],
        help="run the seeds step for these seeds (issue 13: 0 1 2 3 4; ~55 min on 2 cores)",
    )
    parser.add_argument(
        "--seeds-from", type=Path, help="records folder the seeds section shows (no training)"
    )
    args = parser.parse_args(argv)
    out = args.out or ROOT / "out" / ("bench_quick" if args.quick else "bench")
    return Options(
        out=out,
        quick=args.quick,
        force=args.force,
        cache_dir=args.cache_dir,
        baseline_python=args.baseline_python,
        settings=tuple(args.settings),
        ablations=not args.no_ablations,
        speed=not args.no_speed,
        docs=args.docs,
        seeds=tuple(args.seeds),
        seeds_from=args.seeds_from,
    )


def main(argv: Sequence[str] | None = None) -> int:
    opts = parse_options(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    from lfd_nemo.errors import InputError

    t0 = time.perf_counter()
    try:
        run(opts)
    except InputError as err:
        sys.stderr.write(f"run_all: error: {err}\n")
        return 2
    logger.info(
        "all done in %.0f s (steps run: %s)",
        time.perf_counter() - t0,
        ", ".join(opts.steps_done) or "none",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
