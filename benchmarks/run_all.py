"""Reproduce every number of docs/benchmarks.md: ``python -m benchmarks.run_all``.

Steps (each writes one JSON file under ``--out``, default ``out/bench/``, and is skipped
when that file exists, so an interrupted run resumes where it stopped; ``--force`` redoes
them):

1. ``real_labels``: label the real person clip (`benchmarks.real_clip`).
2. ``baselines_<setting>``: template matching and trackers on each test video, run by
   ``--baseline-python`` (default: ``out/venv-contrib/bin/python`` when it exists, which
   adds the opencv-contrib trackers; else this interpreter).
3. ``nemo_<setting>``: one detector per object (default `TrainConfig`), cached in
   ``--cache-dir`` (default ``<out>/cache``), and its detections in the test video.
   Steps 2 and 3 overlap: the baselines run in a subprocess on one core while detectors
   train on one thread (always one, so a rerun trains the same detectors; NEMO's training
   seconds in the accuracy tables are therefore not speed figures; the ablations, run
   after the baselines with every thread, and train_speed.py are).
4. ``accuracy_<setting>``: scores of every method (always recomputed from 2 and 3); bar
   chart ``docs/bench_<setting>.png``.
5. ``ablations``: `benchmarks.ablations` on one tabletop object.
6. the generated sections of ``docs/benchmarks.md`` (text outside them is kept).

A setting whose videos are missing (demos not rendered, real clip absent) is skipped with
a note, never an error. ``--quick`` is a smoke test of every step on a tiny budget (first
object only, a few training steps, two baselines); it writes only under
``out/bench_quick/`` and never touches ``docs/``.
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import os
import platform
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
    docs: Path | None = None  # markdown to update; None: docs/benchmarks.md (quick: <out>)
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

    opts.out.mkdir(parents=True, exist_ok=True)
    cache = opts.cache_dir or opts.out / "cache"
    cfg = _train_config(opts.quick)
    plots_dir = opts.out if opts.quick else ROOT / "docs"
    results: dict[str, Any] = {}
    jobs = _jobs(opts, results)

    base: dict[str, Any] = {}
    failure: list[BaseException] = []

    def baselines() -> None:
        try:
            for j in jobs:
                fn = functools.partial(_run_baselines, opts, j.video, j.gt, j.objects)
                base[j.key] = _step(opts, f"baselines_{j.key}", fn)
        except BaseException as err:  # re-raised in the main thread
            failure.append(err)

    worker = threading.Thread(target=baselines, name="baselines", daemon=True)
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
    finally:
        worker.join()
        torch.set_num_threads(threads)
    if failure:
        raise failure[0]
    # after the baselines: the ablations' training times are measured on an idle machine
    if opts.ablations:
        results["ablations"] = _ablations(opts, cfg, cache, plots_dir)
    for j in jobs:
        # scoring is cheap and depends on both inputs: always redone, never stale
        res = acc.score_setting(j.key, j.title, j.gt, base[j.key], nemo[j.key], j.labels)
        _atomic_json(opts.out / f"accuracy_{j.key}.json", res)
        plot = acc.plot_setting(res, plots_dir / f"bench_{j.key}.png")
        res["_plot"] = plot.name if plot else None
        if j.labels is not None:
            xy = nemo[j.key]["objects"]["person"]["xy"]
            det = np.array([[np.nan, np.nan] if p is None else p for p in xy], float)
            sheet = rc.contact_sheet(j.labels, plots_dir / "bench_real_labels.png", detections=det)
            res["_sheet"] = sheet.name
        results[j.key] = res
    _write_docs(opts, results, cfg)
    return results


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
            if LOAD and max(LOAD) > (os.cpu_count() or 1)
            else ""
        )
        + (" (**--quick smoke test: not real numbers**)" if opts.quick else "")
        + ".",
        "",
        "Error = distance to the true position / image diagonal, over the frames where the "
        "object is visible after the baselines' init frame (the same frames for every "
        "method); SE = standard error from 2-second blocks of frames. NEMO uses the default "
        f"`TrainConfig` ({_config_line(cfg)}).",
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
                "NEMO's estimate.",
                "",
                f"![real clip labels and NEMO]({r['_sheet']})",
                "",
            ]
    return "\n".join(lines)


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


def _replace_block(text: str, name: str, body: str) -> str:
    begin, end = f"<!-- BEGIN generated:{name} -->", f"<!-- END generated:{name} -->"
    block = f"{begin}\n{body.rstrip()}\n{end}"
    if begin in text and end in text:
        a = text.index(begin)
        b = text.index(end) + len(end)
        return text[:a] + block + text[b:]
    return text.rstrip() + "\n\n" + block + "\n"


def _write_docs(opts: Options, results: dict, cfg: Any) -> None:
    from benchmarks import ablations as ab

    doc = opts.docs or (opts.out / "benchmarks.md" if opts.quick else DOC)
    text = doc.read_text() if doc.is_file() else (DOC.read_text() if DOC.is_file() else "")
    text = _replace_block(text, "accuracy", _accuracy_markdown(results, cfg, opts))
    abl = results.get("ablations")
    if abl is not None:
        body = "## Ablations\n\n" + (
            f"Skipped: {abl['_skipped']}.\n"
            if "_skipped" in abl
            else ab.markdown_ablations(abl, abl.get("_plot"))
        )
        text = _replace_block(text, "ablations", body)
    doc.parent.mkdir(parents=True, exist_ok=True)
    tmp = doc.with_name(f".{doc.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, doc)
    logger.info("wrote %s", doc)


def main(argv: Sequence[str] | None = None) -> int:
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
    parser.add_argument("--docs", type=Path, help="markdown file to update")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    out = args.out or ROOT / "out" / ("bench_quick" if args.quick else "bench")
    opts = Options(
        out=out,
        quick=args.quick,
        force=args.force,
        cache_dir=args.cache_dir,
        baseline_python=args.baseline_python,
        settings=tuple(args.settings),
        ablations=not args.no_ablations,
        docs=args.docs,
    )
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
