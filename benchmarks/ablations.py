"""Ablations (issue 5): what matters for NEMO's accuracy and training time.

On one object of the tabletop setting (default: the cow), each variant changes one thing
in the default `TrainConfig`, trains a detector from the same videos, and is scored on the
same test frames as in `benchmarks.accuracy`:

- each loss removed (``w_variation``, ``w_slowness``, ``w_presence`` = 0), and the
  paper's presence weight 1 instead of the default;
- restarts 1 vs the default;
- input size (network input height) and network width (channels);
- fp32 vs bf16 autocast (accuracy and time);
- mirror augmentation off (`flip`);
- the location readout (local soft-argmax, the paper's global soft-argmax, hard argmax),
  which needs no retraining: the default detector is read out three ways.

One seed per variant (budget: the whole benchmark runs in 30 minutes, which is also why the
input-size variant is 1.5x, not the paper's 2x, and the paper's 8 x 32 network is measured
for speed only, by ``benchmarks/train_speed.py``): differences smaller than the
seed-to-seed spread that ``benchmarks/seed_study.py`` measures are noise.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.accuracy import Setting, score_setting, train_cached

logger = logging.getLogger(__name__)

#: name -> overrides of the default TrainConfig (a retraining each).
VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    "no mirror augmentation": {"flip": False},
    "no variation loss": {"w_variation": 0.0},
    "no slowness loss": {"w_slowness": 0.0},
    "no presence loss": {"w_presence": 0.0},
    "paper presence weight (1)": {"w_presence": 1.0},
    "restarts 1": {"restarts": 1},
    "input height 90 (1.5x)": {"height": 90},
    "32 channels (2x width)": {"channels": 32},
    "fp32 (no bf16 autocast)": {"precision": "fp32"},
}

#: Readouts compared on the default detector (no retraining); the default's own is left out.
READOUT_VARIANTS = {
    "readout: local soft-argmax": "local",
    "readout: global soft-argmax (paper)": "global",
    "readout: argmax": "argmax",
}

QUICK_VARIANTS = ("default", "no presence loss")


def run_ablations(
    setting: Setting,
    obj: str,
    base_config: Any,
    cache_dir: Path,
    variants: Sequence[str] | None = None,
) -> dict:
    """Train and score every variant on ``obj`` (cached detectors are reused).

    Args:
        setting: the demo setting (tabletop).
        obj: the object.
        base_config: the `TrainConfig` the variants change (the default config).
        cache_dir: detector cache root.
        variants: names from `VARIANTS` (default: all).

    Returns:
        ``{"setting", "object", "base_config", "variants": {name: {"overrides", "score",
        "train_seconds", "cached", "precision"}}}``; a variant whose overrides the config
        does not know is recorded with ``"skipped"``.
    """
    from benchmarks.baselines import load_ground_truth

    truth = load_ground_truth(setting.ground_truth)
    positive, negatives = setting.training_videos(obj, list(truth.objects))
    fields = {f.name for f in dataclasses.fields(base_config)}
    out: dict[str, Any] = {
        "setting": setting.key,
        "object": obj,
        "base_config": base_config.to_dict(),
        "variants": {},
    }
    names = list(VARIANTS) if variants is None else list(variants)
    default_det = None
    for name in names:
        overrides = VARIANTS[name]
        unknown = sorted(set(overrides) - fields)
        if unknown:
            out["variants"][name] = {"overrides": overrides, "skipped": f"unknown {unknown}"}
            continue
        cfg = dataclasses.replace(base_config, **overrides)
        t0 = time.perf_counter()
        try:
            det, cached = train_cached(positive, negatives, cfg, cache_dir, obj)
        except FloatingPointError as err:  # a diverged variant is a result, not a crash
            out["variants"][name] = {"overrides": overrides, "skipped": f"diverged: {err}"}
            continue
        logger.info(
            "ablation %s: %s in %.0f s",
            name,
            "cached" if cached else "trained",
            time.perf_counter() - t0,
        )
        if name == "default":
            default_det = det
        out["variants"][name] = _scored(setting, obj, det, cached, overrides)
    if default_det is not None:
        for name, readout in READOUT_VARIANTS.items():
            if readout == default_det.readout:
                continue
            kept = default_det.readout
            default_det.readout = readout
            try:
                out["variants"][name] = _scored(
                    setting, obj, default_det, True, {"readout": readout}
                )
            finally:
                default_det.readout = kept
            out["variants"][name]["note"] = "default detector, read out differently"
    return out


def _scored(setting: Setting, obj: str, det: Any, cached: bool, overrides: dict) -> dict:
    d = det.detect_video(setting.test_video)
    nemo = {"objects": {obj: {"xy": d.xy.tolist(), "present": d.present.tolist()}}}
    res = score_setting(setting.key, setting.title, setting.ground_truth, {"methods": {}}, nemo)
    return {
        "overrides": overrides,
        "score": res["methods"]["NEMO"]["per_object"][obj],
        "train_seconds": det.metadata.get("seconds"),
        "steps_per_second": _steps_per_second(det.metadata),
        "precision": det.metadata.get("precision"),
        "cached": cached,
        "present_given_visible": float(np.mean(d.present[_visible(setting, obj)])),
    }


def _visible(setting: Setting, obj: str) -> np.ndarray:
    from benchmarks.baselines import load_ground_truth

    return load_ground_truth(setting.ground_truth).objects[obj].visible


def _steps_per_second(meta: dict) -> float | None:
    restarts = meta.get("restarts") or {}
    steps = sum(int(r.get("steps") or 0) for r in restarts.values())
    secs = meta.get("train_seconds")
    return round(steps / secs, 2) if steps and secs else None


def markdown_ablations(result: dict, plot: str | None = None) -> str:
    """The ablation table for docs/benchmarks.md."""
    v = result["variants"]
    base = v.get("default", {}).get("score", {}).get("mean")
    lines = [
        f"On `{result['object']}` in the {result['setting']} setting, one seed per variant "
        "(differences smaller than the seed-to-seed spread of "
        "[method.md](method.md#mirror-augmentation-across-seeds) are noise).",
        "",
    ]
    if plot:
        lines += [f"![ablations]({plot})", ""]
    lines += [
        "| variant | change | mean error % ± SE | < 5 % of frames | vs default "
        "| train s | steps/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, e in v.items():
        change = ", ".join(f"`{k}={val}`" for k, val in e["overrides"].items()) or "-"
        if "skipped" in e:
            lines.append(f"| {name} | {change} | skipped: {e['skipped']} | | | | |")
            continue
        s = e["score"]
        delta = "-" if base is None or name == "default" else f"{100 * (s['mean'] - base):+.1f}"
        secs = e.get("train_seconds")
        secs_s = "(same)" if e.get("note") else ("-" if secs is None else f"{secs:.0f}")
        sps = e.get("steps_per_second")
        lines.append(
            f"| {name} | {change} | {100 * s['mean']:.1f} ± {100 * (s['sem'] or 0):.1f} | "
            f"{100 * s['under']:.0f} % | {delta} | {secs_s} | "
            f"{'-' if sps is None or e.get('note') else sps} |"
        )
    lines.append("")
    return "\n".join(lines)


def plot_ablations(result: dict, path: Path) -> Path | None:
    """Horizontal bars of mean error per variant (None without matplotlib)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        logger.warning("matplotlib not installed: no plot %s", path)
        return None
    items = [(n, e) for n, e in result["variants"].items() if "score" in e]
    if not items:
        return None
    names = [n for n, _ in items]
    mean = [100 * e["score"]["mean"] for _, e in items]
    sem = [100 * (e["score"]["sem"] or 0) for _, e in items]
    fig, ax = plt.subplots(figsize=(7, 0.35 * len(items) + 1.2), constrained_layout=True)
    y = np.arange(len(items))[::-1]
    colours = ["#2ca02c" if n.startswith("default") else "#7f7f7f" for n in names]
    ax.barh(y, mean, xerr=sem, color=colours, capsize=3)
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xlabel("mean error (% of image diagonal)")
    ax.set_title(f"Ablations on {result['object']} ({result['setting']})", fontsize=9)
    ax.grid(axis="x", alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
