"""The seed and demo studies' bookkeeping (their measurements are in docs/method.md)."""

from __future__ import annotations

import numpy as np

from benchmarks.demo_study import markdown
from benchmarks.seed_study import analyse, parse_variant, variant_name
from lfd_nemo.train import TrainConfig


def test_variant_names_are_canonical():
    assert variant_name(parse_variant("rotate=true,clutter=0.5")) == "clutter=0.5,rotate=true"
    assert variant_name({}) == "default"


def test_variant_of_todays_defaults_has_the_default_cache_key():
    # "clutter=0" parses to an int; the studies build configs as a task file does, so the
    # detector is the one `lfd-nemo extract` trains and caches for the default
    overrides = parse_variant("clutter=0,flip=true,hard_negatives=3,rotate=true")
    assert TrainConfig.from_dict({"seed": 0, **overrides}).to_dict() == TrainConfig().to_dict()


def test_analyse_pairs_runs_with_the_reference():
    rows = analyse(
        [
            {"variant": "a", "object": "cow", "seed": 0, "error": 2.0},
            {"variant": "a", "object": "cube", "seed": 0, "error": 4.0},
            {"variant": "b", "object": "cow", "seed": 0, "error": 1.0},
            {"variant": "b", "object": "cube", "seed": 0, "error": 5.0},
        ],
        reference="a",
    )
    assert [r["variant"] for r in rows] == ["a", "b"]
    assert rows[1]["better"] == 1 and rows[1]["worse"] == 1 and rows[1]["mean"] == 3.0


def test_demo_study_table():
    row = {"variant": "rotate=true", "seed": 1, "threads": 2, "wrong": 3}
    row |= {"cow_goal_px": 4.5, "cow_top": 8, "all_top_left": 7}
    assert markdown([row]).splitlines()[-1] == "| rotate=true | 1 | 2 | 3 | 4.5 | 8/8 | 7/8 |"


def test_detect_speed_times_every_readout():
    import numpy as np

    from benchmarks.detect_speed import detect_fps, variants
    from lfd_nemo.detector import Detector
    from lfd_nemo.model import SpatialEncoder

    det = Detector(SpatialEncoder(1, 4, extent=True), (12, 16))
    found = variants(det)
    assert [d.model.extent is None for d in found.values()] == [True, False, False]
    assert [d.tta for d in found.values()] == [False, False, True]
    frames = np.zeros((4, 48, 64, 3), np.uint8)
    assert all(detect_fps(d, frames, frames=1) > 0 for d in found.values())


# ----------------------------------------------------------- issue 13: the seeds step


def test_box_iou_of_the_seed_study_skips_frames_without_a_true_box():
    import numpy as np

    from benchmarks.seed_study import mean_box_iou

    found = np.array([[0, 0, 9, 9], [0, 0, 9, 9], [0, 0, 4, 9]], float)
    truth = np.array([[0, 0, 9, 9], [np.nan] * 4, [0, 0, 9, 9]])
    # frame 0: identical (1); frame 1: no true box (skipped); frame 2: half (50 / 100 px)
    assert mean_box_iou(found, truth, np.arange(3)) == 0.75
    assert mean_box_iou(None, truth, np.arange(3)) is None
    assert mean_box_iou(found, truth, np.array([1])) is None


def test_demo_study_scores_a_task_against_the_ground_truth():
    from types import SimpleNamespace

    import numpy as np

    from benchmarks.demo_study import score_task

    # the cow moves 20 px in every demo, the cube 2 px: only the cow is truly relevant
    truths = [
        {"cow": np.array([[0.0, 0.0], [20.0, 0.0]]), "cube": np.array([[5.0, 5.0], [7.0, 5.0]])},
        {"cow": np.array([[0.0, 10.0], [20.0, 10.0]]), "cube": np.array([[5.0, 5.0], [5.0, 7.0]])},
    ]
    goal = SimpleNamespace(
        relevance_px=10.0,
        relevant_objects=["cow", "cube"],
        objects={"cow": SimpleNamespace(goal=SimpleNamespace(mean=(23.0, 9.0)))},
    )
    t = score_task(goal, truths, [(False, True), (True, True)])
    assert t["true_relevant"] == ["cow"] and not t["exact"]
    assert t["goal_px"] == {"cow": 5.0}  # true goal (20, 5): 3-4-5
    assert (t["success_last"], t["success_first"], t["demos"]) == (2, 1, 2)


def _seed_records(seeds=range(5)):
    """Records of the seeds step that meet every target of issue 13."""
    task = {"relevant": ["cow"], "true_relevant": ["cow"], "exact": True, "goal_px": {"cow": 3}}
    task |= {"goal_px_max": 3.0, "success_last": 8, "success_first": 0, "demos": 8}
    return {
        "tabletop": [
            {"variant": "default", "object": o, "seed": s, "error": 1.0, "iou": 0.7}
            for o in ("cow", "cube")
            for s in seeds
        ],
        "bin": [
            {"variant": "default", "object": o, "seed": s, "error": 2.0, "iou": None}
            for o in ("ball", "cup")
            for s in seeds
        ],
        "demos": [
            {"variant": "default", "seed": s, "threads": 1, "cow_top": 8, "cow_goal_px": 3.0}
            | {"all_top_left": 8, "wrong": 0, "tasks": {"cow_top": dict(task)}}
            for s in seeds
        ],
        "real": [
            {"variant": "default", "split": sp, "seed": s, "inside": 99.0, "error": 4.0}
            | {"worst_visitor": 5.0, "iou": 0.6, "presence": 100.0}
            for sp in ("1,4", "0,3", "2,5", "4,5")
            for s in seeds
        ],
    }


def test_seed_targets_pass():
    from benchmarks.targets import targets

    found = targets(_seed_records())
    assert len(found) == 14 and all(t.ok is True for t in found), found
    assert all("missing" not in t.runs for t in found)


def test_seed_targets_fail_where_the_records_miss_them():
    from benchmarks.targets import targets

    records = _seed_records()
    records["real"][3]["inside"] = 97.0  # one split and seed below 98 %
    # the cow at 6 % on seeds 0 and 1: its mean 3 %, those seeds' 3.5 %, the mean 2 %
    records["tabletop"][0]["error"] = records["tabletop"][1]["error"] = 6.0
    records["demos"][2]["tasks"]["cow_top"]["success_first"] = 1
    records["demos"][4]["tasks"]["cow_top"]["goal_px_max"] = None  # a relevant goal missing
    records["bin"] = []
    ok = {t.text: t.ok for t in targets(records)}
    failed = sorted(k for k, v in ok.items() if v is False)
    assert failed == [
        "Bundled tasks, every seed: every relevant goal mean within 6 px of the truth",
        "Bundled tasks, every seed: success on no demo's first frame",
        "Real clip: inside the person's box >= 98 % on every split and seed",
        "Tabletop: distance to the object's centre, mean over seeds <= 1.3 %",
        "Tabletop: no object's mean above 2 %",
        "Tabletop: worst seed <= 1.8 %",
    ]
    assert [k for k, v in ok.items() if v is None] == [
        "Bin: distance to the object's centre, mean over seeds <= 2.5 %",
        "Bin: worst seed <= 3.5 %",
    ]


def test_seeds_section_leads_with_the_targets(tmp_path):
    import json

    from benchmarks.targets import markdown

    assert "No seed records" in markdown(tmp_path / "none")
    for setting, rows in _seed_records(seeds=[0, 1]).items():
        (tmp_path / f"{setting}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    text = markdown(tmp_path)
    assert "seeds 0, 1 of config `default`" in text and "asks for seeds 0-4" in text
    assert "**14 of 14 targets met.**" in text
    assert "8: 4 splits x 2 seeds" in text  # what each value is computed over


def test_spread_figure_draws_every_run_and_each_seeds_mean(tmp_path):
    import json

    from benchmarks.targets import ALL, SPREAD_FIGURE, markdown, spread_panels, write_section

    records = _seed_records()
    records["tabletop"][0]["error"] = records["tabletop"][1]["error"] = 6.0  # cow, seeds 0, 1
    real_error, real_inside, tabletop, bin_ = spread_panels(records)
    assert list(tabletop.values) == ["cow", "cube", ALL]
    assert tabletop.values["cow"] == {0: 6.0, 1: 6.0, 2: 1.0, 3: 1.0, 4: 1.0}
    assert tabletop.values[ALL] == {0: 3.5, 1: 3.5, 2: 1.0, 3: 1.0, 4: 1.0}  # the seed means
    assert tabletop.means["cow"] == 3.0 and tabletop.means[ALL] == 2.0
    assert ALL not in real_inside.values and len(real_error.values) == 5  # 4 splits + all
    assert {scope for *_, scope in tabletop.lines} == {"all", "columns"}
    assert bin_.title.startswith("Bin") and spread_panels({}) == []

    for setting, rows in records.items():
        (tmp_path / f"{setting}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    doc = tmp_path / "docs" / "benchmarks.md"
    write_section(doc, tmp_path, "python -m benchmarks.seeds --seeds")
    assert f"]({SPREAD_FIGURE})" in doc.read_text()
    assert (doc.parent / SPREAD_FIGURE).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert SPREAD_FIGURE not in markdown(tmp_path)  # no figure asked, none linked


def test_spread_figure_of_a_run_that_found_nothing_and_of_many_seeds(tmp_path):
    from benchmarks.targets import ALL, plot_spread, spread_panels

    records = _seed_records(seeds=range(12))
    records["tabletop"][0]["error"] = float("nan")  # the cow never detected at seed 0
    records["bin"][3]["error"] = None
    (_, _, tabletop, bin_) = spread_panels(records)
    assert np.isnan(tabletop.values["cow"][0]) and np.isnan(tabletop.means["cow"])
    assert np.isnan(tabletop.values[ALL][0]) and tabletop.values[ALL][1] == 1.0
    assert np.isnan(bin_.values["ball"][3])
    assert plot_spread(records, tmp_path / "f.png") == tmp_path / "f.png"
    assert [p.name for p in tmp_path.iterdir()] == ["f.png"]  # no temporary file left


def _fake_record(calls):
    """A `benchmarks.seeds.run_job` that trains nothing and notes the jobs it gets."""

    def record(job, ctx):
        calls.append(job)
        row = {"variant": "default", "seed": job.seed, "error": 1.0, "iou": None}
        if job.setting == "demos":
            return row | {"threads": 1, "tasks": {}}
        if job.setting == "real":
            return row | {"split": job.item, "inside": 100.0}
        return row | {"object": job.item}

    return record


def test_seeds_step_skips_what_is_recorded_and_draws_after_their_detectors(tmp_path, monkeypatch):
    import pytest

    from benchmarks import seeds
    from lfd_nemo.errors import InputError

    calls: list = []
    monkeypatch.setattr(seeds, "run_job", _fake_record(calls))
    items = {"demos": [""], "tabletop": ["cow", "cube"], "real": ["1,4"]}
    records = tmp_path / "seeds"
    res = seeds.run(records, tmp_path / "cache", [0], items, {}, None, workers=0)
    assert res == {"records": str(records), "ran": 4, "skipped": 0}
    # the draw reads the tabletop detectors of its seed: it runs after them
    assert [str(j) for j in calls] == [
        "tabletop cow seed 0",
        "tabletop cube seed 0",
        "demos seed 0",
        "real 1,4 seed 0",
    ]
    calls.clear()
    res = seeds.run(records, tmp_path / "cache", [0, 1], items, {}, None, workers=0)
    assert (res["ran"], res["skipped"]) == (4, 4)
    assert {j.seed for j in calls} == {1}
    assert len((records / "tabletop.jsonl").read_text().splitlines()) == 4
    assert seeds.load_meta(records)["seeds"] == [0, 1]
    with pytest.raises(InputError, match="differs from this run's 'steps=4' in steps"):
        seeds.run(records, tmp_path / "cache", [0], items, {"steps": 4}, None, workers=0)


def test_run_all_plans_no_seed_step_without_seeds(tmp_path):
    from pathlib import Path

    from benchmarks import run_all

    opts = run_all.parse_options(["--out", str(tmp_path)])
    assert opts.seeds == () and run_all._seed_plan(opts) is None
    plan = run_all._seed_plan(run_all.parse_options(["--out", str(tmp_path), "--seeds", "0", "1"]))
    assert plan.seeds == (0, 1) and plan.records == tmp_path / "seeds"
    committed = run_all.parse_options(["--out", str(tmp_path), "--seeds-from", "results/x"])
    assert run_all._seed_plan(committed) is None  # shown, not trained
    assert run_all._seed_records(committed) == Path("results/x")
    quick = run_all._seed_plan(run_all.parse_options(["--quick", "--out", str(tmp_path)]))
    assert quick.seeds == (0,)
    assert all(len(v) == 1 for v in quick.items.values())  # first object, first split


def test_run_all_refuses_seed_records_that_are_not_there(tmp_path):
    import pytest

    from benchmarks import run_all
    from lfd_nemo.errors import InputError

    opts = run_all.parse_options(["--out", str(tmp_path), "--seeds-from", str(tmp_path / "x")])
    with pytest.raises(InputError, match="no seed records there"):
        run_all.run(opts)
    assert not any(tmp_path.iterdir())  # refused before any step


def test_cable_clutter_pastes_only_small_parts_behind_the_frames_own_foreground():
    import numpy as np

    from benchmarks.studies.cable_clutter import pasted, presence

    frames = np.zeros((3, 6, 8, 3), np.uint8)
    own = np.zeros((3, 6, 8), bool)
    own[:, :, :4] = True  # each frame's foreground: the left half
    parts = [np.zeros((2, 6, 8), bool)]
    parts[0][1, 2:4, 2:6] = True  # the only part, in the source's frame 1
    sources = [np.full((2, 6, 8, 3), 200, np.uint8)]
    out = pasted(frames, own, parts, sources, k=2, seed=0)
    where = np.zeros((6, 8), bool)
    where[2:4, 4:6] = True  # the part minus the frame's own foreground
    assert (out[:, where] == 200).all() and (out[:, ~where] == 0).all()
    assert (frames == 0).all()  # the input is not changed

    p = presence(1.0, np.array([2.0, 0.5, 2.0]), np.array([1, 1, 0], bool), np.array([0.5, 2.0]))
    assert p == {
        "test_present_given_visible": 0.5,
        "test_absent_given_invisible": 0.0,
        "negatives_present": 0.5,
    }


def test_train_phases_times_the_wrapped_phase_and_restores_it():
    import numpy as np

    from benchmarks.studies import train_phases as tp
    from lfd_nemo import train as train_module
    from lfd_nemo.video import Video

    before = {phase: getattr(owner, name) for phase, (owner, name) in tp.PHASES.items()}
    video = Video(np.zeros((2, 6, 8, 3), np.uint8), (8, 6), 10.0, None)
    with tp.timed_phases() as seconds:
        assert train_module._load(video, (6, 8), "positive video") is video  # wrapped, same
        assert train_module._Run.step is not before["steps"]
    assert set(seconds) == {"decode"} and seconds["decode"] > 0
    after = {phase: getattr(owner, name) for phase, (owner, name) in tp.PHASES.items()}
    assert after == before  # every function is the original again
