"""Issue 13's "Done when", measured on the seed records, and the ``seeds`` section.

`targets` computes each target's value and pass/fail from the records that
`benchmarks.seeds` makes (setting -> rows of the studies' record formats); `markdown` renders
the ``seeds`` section of docs/benchmarks.md from a records folder: the targets first, then
(with ``figure``) `plot_spread`'s picture of every run against the target lines, then
per-seed tables (tabletop and bin per object and seed, the bundled tasks per seed and task,
the real clip per split and seed).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.seeds import RUN_FILE, THREADS, config_of, load_all, load_meta, shown

logger = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
ISSUE_SEEDS = (0, 1, 2, 3, 4)  # what issue 13's targets are stated over

# Issue 13's "Done when" (errors in % of the image diagonal).
REAL_INSIDE_MIN = 98.0  # % of test frames inside the person's box, every split and seed
REAL_ERROR_MEAN = 4.5  # distance to the person's centre, mean over splits and seeds
REAL_ERROR_WORST = 7.0  # ... the worst split and seed
REAL_IOU_MEAN = 0.5
TABLETOP_MEAN = 1.3  # mean over seeds of the mean over objects
TABLETOP_WORST_SEED = 1.8
TABLETOP_OBJECT_MEAN = 2.0  # no object's mean over seeds above
TABLETOP_IOU_MEAN = 0.6
BIN_MEAN = 2.5
BIN_WORST_SEED = 3.5
GOAL_PX = 6.0  # every relevant goal mean within this of the truth, px


# ------------------------------------------------------------------------ the targets


@dataclass(frozen=True)
class Target:
    """One line of issue 13's "Done when", measured.

    Attributes:
        text: the target.
        measured: the value, with where the worst case is.
        ok: met (None: no records to tell).
        runs: what the value is computed over.
    """

    text: str
    measured: str
    ok: bool | None
    runs: str


def _cover(n: int, what: Sequence[str], noun: str, seeds: Sequence[int]) -> str:
    """``"20: 4 splits x 5 seeds"``, and how many are missing."""
    full = len(what) * len(seeds)
    text = f"{n}: {len(what)} {noun}{'s' * (len(what) != 1)} x {len(seeds)} seed"
    text += "s" * (len(seeds) != 1)
    return text if n >= full else f"{text}, {full - n} missing"


def _demo_targets(records: Sequence[dict], seeds: Sequence[int]) -> list[Target]:
    rows = [(r["seed"], task, t) for r in records for task, t in (r.get("tasks") or {}).items()]
    texts = (
        "Bundled tasks, every seed: relevant set exact",
        f"Bundled tasks, every seed: every relevant goal mean within {GOAL_PX:g} px of the truth",
        "Bundled tasks, every seed: success on every demo's last frame",
        "Bundled tasks, every seed: success on no demo's first frame",
    )
    if not rows:
        return [Target(t, "no records", None, "0") for t in texts]
    tasks = sorted({task for _, task, _ in rows})
    runs = _cover(len(rows), tasks, "task", seeds)
    where = [f"{task} seed {s}" for s, task, t in rows if not t["exact"]]
    exact = Target(texts[0], f"{len(rows) - len(where)} of {len(rows)}", not where, runs)
    if where:
        exact = Target(texts[0], exact.measured + f"; not: {', '.join(where)}", False, runs)
    gaps = [
        (np.inf if t["goal_px_max"] is None else t["goal_px_max"], s, task) for s, task, t in rows
    ]
    gap, s, task = max(gaps)
    text = "a goal missing" if not np.isfinite(gap) else f"largest {gap:.1f} px"
    goal = Target(texts[1], f"{text} ({task} seed {s})", bool(gap <= GOAL_PX), runs)
    last = sum(t["success_last"] for _, _, t in rows)
    demos = sum(t["demos"] for _, _, t in rows)
    short = [
        f"{task} seed {s}: {t['success_last']}/{t['demos']}"
        for s, task, t in rows
        if t["success_last"] < t["demos"]
    ]
    text = f"{last} of {demos}" + (f"; {', '.join(short)}" if short else "")
    success = Target(texts[2], text, last == demos, runs)
    first = [f"{task} seed {s}: {t['success_first']}" for s, task, t in rows if t["success_first"]]
    n_first = sum(t["success_first"] for _, _, t in rows)
    text = f"{n_first} of {demos}" + (f"; {', '.join(first)}" if first else "")
    return [exact, goal, success, Target(texts[3], text, n_first == 0, runs)]


def targets(records: Mapping[str, Sequence[dict]]) -> list[Target]:
    """Issue 13's targets measured on one variant's records (setting -> rows).

    Errors are % of the diagonal. A target is met when the records say so: a measured value
    on fewer seeds or splits than asked is flagged in `Target.runs`, not failed.
    """
    from benchmarks import real_study
    from benchmarks.seed_study import analyse

    seeds = sorted({r["seed"] for rs in records.values() for r in rs})
    out: list[Target] = []
    real = list(records.get("real", ()))
    texts = (
        f"Real clip: inside the person's box >= {REAL_INSIDE_MIN:g} % on every split and seed",
        f"Real clip: distance to the person's centre, mean <= {REAL_ERROR_MEAN:g} %",
        f"Real clip: distance to the person's centre, worst split and seed <= "
        f"{REAL_ERROR_WORST:g} %",
        f"Real clip: box IoU, mean >= {REAL_IOU_MEAN:g}",
    )
    if real:
        s = real_study.analyse(real)[0]
        splits = sorted({r["split"] for r in real} | set(real_study.SPLITS))
        runs = _cover(len(real), splits, "split", seeds)
        low = min(real, key=lambda r: r["inside"])
        high = max(real, key=lambda r: r["error"])
        iou = s["iou_mean"]
        out += [
            Target(
                texts[0],
                f"worst {low['inside']:.1f} % (split {low['split']} seed {low['seed']}); "
                f"mean {s['inside_mean']:.1f} %",
                bool(low["inside"] >= REAL_INSIDE_MIN),
                runs,
            ),
            Target(
                texts[1], f"{s['error_mean']:.2f} %", bool(s["error_mean"] <= REAL_ERROR_MEAN), runs
            ),
            Target(
                texts[2],
                f"{high['error']:.2f} % (split {high['split']} seed {high['seed']})",
                bool(high["error"] <= REAL_ERROR_WORST),
                runs,
            ),
            Target(
                texts[3],
                "no boxes" if iou is None else f"{iou:.2f}",
                bool(iou is not None and iou >= REAL_IOU_MEAN),
                runs,
            ),
        ]
    else:
        out += [Target(t, "no records", None, "0") for t in texts]
    for key, limits in (
        ("tabletop", (TABLETOP_MEAN, TABLETOP_WORST_SEED, TABLETOP_OBJECT_MEAN, TABLETOP_IOU_MEAN)),
        ("bin", (BIN_MEAN, BIN_WORST_SEED, None, None)),
    ):
        mean, worst, per_object, iou_min = limits
        name = key.capitalize()
        texts = [
            f"{name}: distance to the object's centre, mean over seeds <= {mean:g} %",
            f"{name}: worst seed <= {worst:g} %",
        ]
        if per_object is not None:
            texts += [f"{name}: no object's mean above {per_object:g} %"]
        if iou_min is not None:
            texts += [f"{name}: box IoU, mean >= {iou_min:g}"]
        rs = list(records.get(key, ()))
        if not rs:
            out += [Target(t, "no records", None, "0") for t in texts]
            continue
        a = analyse(rs)[0]
        runs = _cover(len(rs), sorted({r["object"] for r in rs}), "object", seeds)
        worst_seed = max(a["per_seed"], key=a["per_seed"].__getitem__)
        out += [
            Target(texts[0], f"{a['seed_mean']:.2f} %", bool(a["seed_mean"] <= mean), runs),
            Target(
                texts[1],
                f"{a['worst_seed']:.2f} % (seed {worst_seed})",
                bool(a["worst_seed"] <= worst),
                runs,
            ),
        ]
        if per_object is not None:
            out.append(
                Target(
                    texts[2],
                    f"{a['worst_object_mean']:.2f} % ({a['worst_object']})",
                    bool(a["worst_object_mean"] <= per_object),
                    runs,
                )
            )
        if iou_min is not None:
            iou = a["iou"]
            text = "no boxes" if iou is None else f"{iou:.2f}"
            out.append(Target(texts[-1], text, bool(iou is not None and iou >= iou_min), runs))
    return out + _demo_targets(list(records.get("demos", ())), seeds)


# -------------------------------------------------------------------------- the figure

SPREAD_FIGURE = "bench_seeds.png"  # beside the markdown file the seeds section is in
ALL = "all"  # the column of a panel that holds each seed's mean over the setting's runs


@dataclass(frozen=True)
class Panel:
    """One panel of `plot_spread`: a value per column and seed, and the targets' lines.

    Attributes:
        title: the panel's title.
        ylabel: what the values are.
        values: column -> seed -> value; column `ALL` holds each seed's mean over the
            other columns (tabletop and bin: the mean over objects that "worst seed" is of).
        means: column -> the mean over its seeds.
        lines: (value, label, scope) of each target: drawn over every column (scope
            ``"every"``: each dot must be under it, or over for a minimum), over the `ALL`
            column only (``"all"``: a mean or worst seed of the means), or over the other
            columns (``"columns"``: each column's mean).
    """

    title: str
    ylabel: str
    values: dict[str, dict[int, float]]
    means: dict[str, float]
    lines: tuple[tuple[float, str, str], ...]


def _panel(
    rows: Sequence[dict], column: str, value: str, title: str, ylabel: str, lines, all_of=True
) -> Panel:
    """A `Panel` of ``rows``' ``value`` per ``column`` and seed (a run that found nothing is
    NaN, and so is every mean over it); with ``all_of``, the `ALL` column."""
    values: dict[str, dict[int, float]] = {}
    for r in rows:
        v = r.get(value)
        values.setdefault(str(r[column]), {})[r["seed"]] = np.nan if v is None else float(v)
    values = dict(sorted(values.items()))
    if all_of:
        seeds = sorted({s for v in values.values() for s in v})
        values[ALL] = {s: float(np.mean([v[s] for v in values.values() if s in v])) for s in seeds}
    means = {c: float(np.mean(list(v.values()))) for c, v in values.items()}
    return Panel(title, ylabel, values, means, tuple(lines))


def spread_panels(records: Mapping[str, Sequence[dict]]) -> list[Panel]:
    """What `plot_spread` draws: every run of the real clip, tabletop and bin records
    (one variant's), with issue 13's target lines; settings without records are left out."""
    out = []
    real = list(records.get("real", ()))
    if real:
        out.append(
            _panel(
                real,
                "split",
                "error",
                "Real clip: distance to the person's centre",
                "% of the diagonal",
                [(REAL_ERROR_MEAN, "mean", "all"), (REAL_ERROR_WORST, "every run", "every")],
            )
        )
        out.append(
            _panel(
                real,
                "split",
                "inside",
                "Real clip: test detections inside the person's box",
                "% of test frames",
                [(REAL_INSIDE_MIN, "every run", "every")],
                all_of=False,
            )
        )
    for key, name, lines in (
        (
            "tabletop",
            "Tabletop",
            [
                (TABLETOP_MEAN, "mean", "all"),
                (TABLETOP_WORST_SEED, "worst seed", "all"),
                (TABLETOP_OBJECT_MEAN, "each object's mean", "columns"),
            ],
        ),
        ("bin", "Bin", [(BIN_MEAN, "mean", "all"), (BIN_WORST_SEED, "worst seed", "all")]),
    ):
        rows = list(records.get(key, ()))
        if rows:
            title = f"{name}: distance to the object's centre"
            out.append(_panel(rows, "object", "error", title, "% of the diagonal", lines))
    return out


def _draw_panel(ax, panel: Panel, colours: Mapping[int, Any]) -> None:
    """One `Panel` on ``ax``: a bar per column's mean, a dot per seed (an ``x`` at the top
    for a run that found nothing), the targets as dashed lines over their columns."""
    columns = list(panel.values)
    finite = [v for c in columns for v in panel.values[c].values() if np.isfinite(v)]
    limits = [v[0] for v in panel.lines]
    higher_is_better = panel.ylabel.startswith("% of test")
    if higher_is_better:
        bottom, top = min(finite + limits) - 1, 100.5
    else:
        bottom, top = 0.0, 1.1 * max(finite + limits)
    worst = bottom if higher_is_better else top  # where a run that found nothing is drawn
    for i, c in enumerate(columns):
        if np.isfinite(panel.means[c]):
            ax.bar(i, panel.means[c] - bottom, bottom=bottom, width=0.6, color="0.85", zorder=1)
        runs = sorted(panel.values[c].items())
        for j, (seed, v) in enumerate(runs):
            dx = 0.36 * (j / (len(runs) - 1) - 0.5) if len(runs) > 1 else 0.0
            found = bool(np.isfinite(v))
            ax.scatter(
                i + dx,
                v if found else worst + 0.04 * (bottom + top - 2 * worst),
                s=18,
                marker="o" if found else "x",
                color=colours[seed],
                zorder=3,
            )
    for value, label, scope in panel.lines:
        x0, x1 = {
            "every": (-0.45, len(columns) - 0.55),
            "all": (len(columns) - 1.45, len(columns) - 0.55),
            "columns": (-0.45, len(columns) - 1.55),
        }[scope]
        ax.hlines(value, x0, x1, color="C3", ls="--", lw=1, zorder=2)
        ax.annotate(
            f"{label} {value:g}",
            (x1, value),
            xytext=(0, 2),
            textcoords="offset points",
            ha="right",
            va="bottom",
            fontsize=7,
            color="C3",
        )
    ax.set_xticks(range(len(columns)), columns, rotation=30, ha="right", fontsize=8)
    ax.set_xlim(-0.6, len(columns) - 0.4)
    ax.set_ylim(bottom, top)
    ax.set_title(panel.title, fontsize=9)
    ax.set_ylabel(panel.ylabel, fontsize=8)
    ax.grid(axis="y", alpha=0.3)


def plot_spread(records: Mapping[str, Sequence[dict]], path: Path) -> Path | None:
    """Every run of `spread_panels` as one dot per seed, each column's mean as a bar, the
    targets as dashed lines; written to ``path`` (PNG). None when there is nothing to draw
    or matplotlib is not installed (the tables say the same)."""
    panels = spread_panels(records)
    if not panels:
        return None
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        logger.warning("matplotlib not installed: no plot %s (pip install matplotlib)", path)
        return None
    seeds = sorted({s for p in panels for v in p.values.values() for s in v})
    cmap = plt.get_cmap("tab10")
    colours = {seed: cmap(k % 10) for k, seed in enumerate(seeds)}
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.6), squeeze=False)
    for ax, panel in zip(axes[0], panels, strict=True):
        _draw_panel(ax, panel, colours)
    handles = [
        plt.Line2D([], [], ls="", marker="o", ms=4, color=colours[s], label=f"seed {s}")
        for s in seeds
    ]
    if any(not np.isfinite(v) for p in panels for c in p.values.values() for v in c.values()):
        handles.append(plt.Line2D([], [], ls="", marker="x", color="k", label="nothing found"))
    axes[0][0].legend(handles=handles, fontsize=7, loc="upper left")
    fig.suptitle(
        "Every run against issue 13's targets (dots: seeds; grey bars: means over seeds; "
        f"'{ALL}': each seed's mean over the columns; real clip columns: the held-out "
        "visitors of a split; red: a target, over the columns it applies to)",
        fontsize=9,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return path


# ------------------------------------------------------------------------- the section


def _pick_variant(records: Mapping[str, Sequence[dict]], meta: dict | None) -> str | None:
    """The variant the section shows: the pinned one, else the most recorded."""
    counts: dict[str, int] = {}
    for rs in records.values():
        for r in rs:
            counts[r["variant"]] = counts.get(r["variant"], 0) + 1
    if meta is not None and meta.get("variant") in counts:
        return meta["variant"]
    return max(counts, key=counts.__getitem__) if counts else None


def _config_text(variant: str, meta: dict | None) -> str:
    if meta is None or "config" not in meta:
        return f"config `{variant}` (no `{RUN_FILE}`: config and commit not recorded)"
    text = f"config `{variant}`"
    commits = sorted({s["commit"] for s in meta.get("sessions", []) if s.get("commit")})
    if commits:
        text += " at commit " + ", ".join(f"`{c}`" for c in commits)
    now = config_of({})
    changed = [
        k for k in sorted(set(now) | set(meta["config"])) if now.get(k) != meta["config"].get(k)
    ]
    if changed:
        text += (
            " (this config differs from today's default in "
            + ", ".join(f"{k}={json.dumps(meta['config'].get(k))}" for k in changed)
            + f"; full config in `{RUN_FILE}`)"
        )
    else:
        text += f" (today's default; full config in `{RUN_FILE}`)"
    return text


def _when(meta: dict | None) -> str:
    sessions = (meta or {}).get("sessions", [])
    if not sessions:
        return ""
    threads = "/".join(str(t) for t in sorted({s.get("threads") for s in sessions}))
    workers = "/".join(str(w) for w in sorted({s.get("workers") or 1 for s in sessions}))
    end = sessions[-1].get("finished") or "unfinished"
    n = len(sessions)
    return (
        f", each detector on {threads} torch thread{'s' * (threads != '1')}, {workers} at a "
        f"time, {sessions[0]['started']} to {end} in {n} session{'s' * (n != 1)}, on "
        f"{meta.get('machine', 'an unrecorded machine')}"
    )


def _verdict(ok: bool | None) -> str:
    return "-" if ok is None else ("pass" if ok else "**fail**")


def _per_object(rows: Sequence[dict]) -> str:
    seeds = sorted({r["seed"] for r in rows})
    objects = sorted({r["object"] for r in rows})
    by = {(r["object"], r["seed"]): r for r in rows}

    def cell(rs: Sequence[dict]) -> str:
        if not rs:
            return ""
        ious = [r["iou"] for r in rs if r.get("iou") is not None]
        iou = f"{np.mean(ious):.2f}" if ious else "-"
        return f"{np.mean([r['error'] for r in rs]):.2f} / {iou}"

    lines = [
        "| object | " + " | ".join(f"seed {s}" for s in seeds) + " | mean |",
        "|---|" + "---|" * (len(seeds) + 1),
    ]
    for o in objects:
        cells = [cell([by[(o, s)]] if (o, s) in by else []) for s in seeds]
        lines.append(
            f"| {o} | " + " | ".join(cells) + f" | {cell([r for r in rows if r['object'] == o])} |"
        )
    cells = [cell([r for r in rows if r["seed"] == s]) for s in seeds]
    lines.append("| **mean** | " + " | ".join(cells) + f" | {cell(rows)} |")
    return "\n".join(lines)


def _per_draw(rows: Sequence[dict]) -> str:
    lines = [
        "| seed | task | relevant (true) | exact | largest relevant goal error, px | "
        "success, last frames | success, first frames | wrong end detections (both tasks) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: r["seed"]):
        for task, t in (r.get("tasks") or {}).items():
            gap = "missing" if t["goal_px_max"] is None else f"{t['goal_px_max']:.1f}"
            lines.append(
                f"| {r['seed']} | {task} | {', '.join(t['relevant']) or 'none'} "
                f"({', '.join(t['true_relevant'])}) | {'yes' if t['exact'] else '**no**'} | "
                f"{gap} | {t['success_last']}/{t['demos']} | {t['success_first']}/{t['demos']} | "
                f"{r['wrong']} |"
            )
    return "\n".join(lines)


def how_to() -> str:
    return (
        "Make them with `python -m benchmarks.run_all --seeds 0 1 2 3 4` (about 70 "
        "detectors at ~90 s each on one core, ~55 min on two cores of a quiet machine; "
        "resumable), or show committed ones with `--seeds-from "
        "benchmarks/results/seeds-<date>/`."
    )


def markdown(
    records_dir: Path,
    command: str = "python -m benchmarks.run_all --seeds",
    figure: Path | None = None,
) -> str:
    """The ``seeds`` section of docs/benchmarks.md, from the records in ``records_dir``.

    Args:
        records_dir: a records folder of `benchmarks.seeds`.
        command: what made the records, for the text; one ending in ``--seeds`` gets the
            records' seeds appended.
        figure: where to draw `plot_spread`'s PNG, linked by its name (so it belongs beside
            the markdown file); None: no figure.
    """
    from benchmarks import real_study

    lines = ["## Across seeds and splits: issue 13's targets", ""]
    meta = load_meta(records_dir)
    all_records = load_all(records_dir)
    variant = _pick_variant(all_records, meta)
    if variant is None:
        return "\n".join(lines + [f"No seed records in `{shown(records_dir)}`. " + how_to(), ""])
    records = {s: [r for r in rs if r["variant"] == variant] for s, rs in all_records.items()}
    records["demos"] = [r for r in records["demos"] if r.get("threads", THREADS) == THREADS]
    seeds = sorted({r["seed"] for rs in records.values() for r in rs})
    found = targets(records)
    if command.endswith("--seeds"):
        command += " " + " ".join(map(str, seeds))
    met = sum(t.ok is True for t in found)
    lines += [
        f"Measured by `{command}`, records in `{shown(records_dir)}`: "
        f"seed{'s' * (len(seeds) != 1)} {', '.join(map(str, seeds))} of "
        f"{_config_text(variant, meta)}{_when(meta)}. "
        "Errors are distances to the object's centre in % of the image diagonal; the "
        "pass/fail column is computed from the records"
        + (
            ""
            if set(ISSUE_SEEDS) <= set(seeds)
            else f" (issue 13 asks for seeds {ISSUE_SEEDS[0]}-{ISSUE_SEEDS[-1]})"
        )
        + f". **{met} of {len(found)} targets met.**",
        "",
    ]
    if meta and meta.get("note"):  # how the records were made, where not in one run
        lines += [f"*How these records were made:* {meta['note']}", ""]
    lines += [
        "| target | measured | pass | runs |",
        "|---|---|---|---|",
    ]
    lines += [f"| {t.text} | {t.measured} | {_verdict(t.ok)} | {t.runs} |" for t in found]
    lines.append("")
    if figure is not None and plot_spread(records, figure) is not None:
        lines += [f"![every run against the targets]({figure.name})", ""]
    for key, title in (("tabletop", "Tabletop"), ("bin", "Bin")):
        if records[key]:
            lines += [
                f"### {title}, per object and seed",
                "",
                "Error % of the diagonal / box IoU on the setting's test video "
                "(`benchmarks.seed_study`; `-`: no box).",
                "",
                _per_object(records[key]),
                "",
            ]
    if any("tasks" in r for r in records["demos"]):
        lines += [
            "### Bundled tasks, per seed",
            "",
            "Each seed's five tabletop detectors through `lfd-nemo`'s goal and reward code "
            "on `cow_top` and `all_top_left` (`benchmarks.demo_study`): the relevant objects "
            "found and (in brackets) those the ground truth moves, the largest distance of a "
            "truly relevant object's goal mean to its true goal, and the demos (of 8) whose "
            "last / first frame the reward calls a success.",
            "",
            _per_draw(records["demos"]),
            "",
        ]
    if records["real"]:
        lines += [
            "### Real clip, per split and seed",
            "",
            "Trained on the other visitors, tested on the split's (`benchmarks.real_study`).",
            "",
            real_study.markdown_summary(real_study.analyse(records["real"])),
            "",
            real_study.markdown_runs(records["real"]),
            "",
        ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- the script


def write_section(doc: Path, records: Path, command: str) -> None:
    """Rewrite the ``seeds`` block of the markdown file ``doc`` from ``records``."""
    from benchmarks.run_all import replace_block

    text = doc.read_text() if doc.is_file() else ""
    body = markdown(records, command, figure=doc.parent / SPREAD_FIGURE)
    text = replace_block(text, "seeds", body, after="accuracy")
    tmp = doc.with_name(f".{doc.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, doc)
    logger.info("wrote %s", doc)
