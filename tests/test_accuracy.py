"""Tests of the benchmark metrics and report (benchmarks/accuracy.py, benchmarks/run_all.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from benchmarks import accuracy as acc
from benchmarks import run_all
from benchmarks.baselines import GT_SCHEMA, ObjectTruth, init_frame


def test_block_sem_by_hand() -> None:
    values = np.array([1.0, 1.0, 3.0, 3.0, 5.0, 5.0])
    blocks = np.array([0, 0, 1, 1, 2, 2])
    # block means 1, 3, 5: std (ddof 1) = 2, / sqrt(3)
    assert acc.block_sem(values, blocks) == pytest.approx(2 / math.sqrt(3))
    assert math.isnan(acc.block_sem(values, np.zeros(6, int)))


def test_score_by_hand() -> None:
    err = np.array([0.01, 0.02, 0.10, 0.03])
    s = acc.score(err, np.array([0, 0, 1, 1]))
    assert s.mean == pytest.approx(0.04)
    assert s.under == pytest.approx(0.75)
    assert s.median == pytest.approx(0.025)
    assert s.n == 4
    assert acc.score(np.zeros(0), np.zeros(0, int)).n == 0


def test_normalised_errors_charges_missing_estimates_fully() -> None:
    pred = np.array([[3.0, 4.0], [np.nan, np.nan]])
    true = np.zeros((2, 2))
    np.testing.assert_allclose(acc.normalised_errors(pred, true, 10.0), [0.5, 1.0])


def _truth(n: int = 10) -> ObjectTruth:
    xy = np.stack([np.arange(n, dtype=float), np.zeros(n)], axis=1)
    visible = np.ones(n, bool)
    visible[:2] = False
    visible[6] = False
    box = np.stack([xy[:, 0] - 1, xy[:, 1] - 1, xy[:, 0] + 1, xy[:, 1] + 1], axis=1)
    frac = np.ones(n)
    frac[2] = 0.5  # frame 2 is the first visible one, but half occluded
    return ObjectTruth(xy=xy, visible=visible, box=box, fraction=frac)


def test_init_frame_skips_mostly_occluded_frames() -> None:
    t = _truth()
    assert init_frame(t) == 3
    assert init_frame(t, 0, 3) == 2  # nothing mostly visible: first visible frame
    assert init_frame(t, 0, 2) is None


def test_eval_frames_are_visible_frames_after_the_init_frame_of_each_segment() -> None:
    t = _truth()
    np.testing.assert_array_equal(acc.eval_frames(t, [(0, 10)], [3]), [4, 5, 7, 8, 9])
    np.testing.assert_array_equal(acc.eval_frames(t, [(0, 5), (5, 10)], [3, 7]), [4, 8, 9])


def test_init_offset_removes_a_constant_offset_per_segment() -> None:
    t = _truth()
    pred = t.xy + [5.0, -2.0]
    pred[5:] += [1.0, 1.0]
    out = acc.init_offset(pred, t, [(0, 5), (5, 10)], [3, 7])
    np.testing.assert_allclose(out, t.xy)


def _gt_file(tmp_path: Path, n: int = 60) -> Path:
    xy = np.stack([np.linspace(10, 100, n), np.full(n, 50.0)], axis=1)
    box = np.concatenate([xy - 3, xy + 3], axis=1)
    data = {
        "schema": GT_SCHEMA,
        "fps": 15.0,
        "frame_size": {"width": 160, "height": 120},
        "num_frames": n,
        "objects": {
            o: {
                "xy": xy.tolist(),
                "visible": [True] * n,
                "visible_fraction": [1.0] * n,
                "box": box.tolist(),
            }
            for o in ("a", "b")
        },
    }
    path = tmp_path / "gt.json"
    path.write_text(json.dumps(data))
    return path


def test_score_setting_and_report(tmp_path: Path) -> None:
    gt = _gt_file(tmp_path)
    truth_xy = np.array(json.loads(gt.read_text())["objects"]["a"]["xy"])
    n = len(truth_xy)
    diag = math.hypot(160, 120)  # 200 px
    good = (truth_xy + [2.0, 0.0]).tolist()  # 1 % of the diagonal
    bad = (truth_xy + [0.0, 20.0]).tolist()  # 10 %
    baselines = {
        "skipped": {"KCF": "absent", "TLD": "absent"},
        "methods": {
            "TM_SQDIFF": {
                "kind": "template",
                "objects": {o: {"xy": bad, "init_frames": [0]} for o in "ab"},
            }
        },
    }
    nemo = {"objects": {o: {"xy": good, "present": [True] * n} for o in "ab"}}
    res = acc.score_setting("toy", "Toy setting", gt, baselines, nemo)
    assert res["diagonal"] == pytest.approx(diag)
    assert res["frames_scored"] == {"a": n - 1, "b": n - 1}
    m = res["methods"]
    assert m["NEMO"]["all"]["mean"] == pytest.approx(2 / diag)
    assert m["NEMO"]["all"]["under"] == 1.0
    assert m["TM_SQDIFF"]["all"]["mean"] == pytest.approx(20 / diag)
    assert m["TM_SQDIFF"]["all"]["under"] == 0.0
    assert m[acc.NEMO_OFFSET]["all"]["mean"] == pytest.approx(0.0, abs=1e-9)
    assert res["nemo"]["a"]["present_given_visible"] == 1.0
    text = acc.markdown_setting(res, "bench_toy.png")
    assert "below every baseline's" in text and "NOT" not in text
    assert "KCF, TLD: absent" in text
    # a baseline that beats NEMO is called out
    baselines["methods"]["TM_SQDIFF"]["objects"]["a"]["xy"] = truth_xy.tolist()
    baselines["methods"]["TM_SQDIFF"]["objects"]["b"]["xy"] = truth_xy.tolist()
    res = acc.score_setting("toy", "Toy setting", gt, baselines, nemo)
    assert "NOT below every baseline" in acc.markdown_setting(res, None)


def test_plot_setting_writes_a_png(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    gt = _gt_file(tmp_path)
    xy = json.loads(gt.read_text())["objects"]["a"]["xy"]
    nemo = {"objects": {"a": {"xy": xy, "present": [True] * len(xy)}}}
    res = acc.score_setting("toy", "Toy", gt, {"methods": {}}, nemo)
    path = acc.plot_setting(res, tmp_path / "p.png")
    assert path is not None and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_setting_negatives_are_the_other_objects_and_extras(tmp_path: Path) -> None:
    for name in ("cow", "cube", "hand_only"):
        (tmp_path / f"{name}.mp4").write_bytes(b"")
    s = acc.Setting("t", "T", tmp_path / "test.mp4", tmp_path / "test.json", tmp_path)
    pos, negs = s.training_videos("cow", ["cow", "cube"])
    assert pos == tmp_path / "cow.mp4"
    assert negs == [tmp_path / "cube.mp4", tmp_path / "hand_only.mp4"]


def test_replace_block_keeps_text_outside_the_markers() -> None:
    text = (
        "# T\n\nintro\n\n<!-- BEGIN generated:x -->\nold\n<!-- END generated:x -->\n"
        "\n## Kept\nmine\n"
    )
    out = run_all.replace_block(text, "x", "new table")
    assert "old" not in out and "new table" in out and out.endswith("## Kept\nmine\n")
    out2 = run_all.replace_block(out, "y", "appended")
    assert out2.count("BEGIN generated") == 2 and "appended" in out2
    # a new block named to follow another goes right after it, not at the end
    out3 = run_all.replace_block(out, "z", "next", after="x")
    assert "<!-- END generated:x -->\n\n<!-- BEGIN generated:z -->\nnext\n" in out3
    assert out3.endswith("## Kept\nmine\n")


def test_step_is_skipped_when_its_result_exists(tmp_path: Path) -> None:
    opts = run_all.Options(out=tmp_path)
    calls = []

    def work() -> dict:
        calls.append(1)
        return {"value": len(calls)}

    assert run_all._step(opts, "s", work)["value"] == 1
    assert run_all._step(opts, "s", work)["value"] == 1  # resumed, not rerun
    assert len(calls) == 1
    opts.force = True
    assert run_all._step(opts, "s", work)["value"] == 2


def test_quick_task_is_the_timed_task_with_the_quick_budget(tmp_path: Path) -> None:
    from lfd_nemo.config import TaskConfig

    task = TaskConfig.load(run_all._quick_task(tmp_path), check_videos=False)
    timed = TaskConfig.load(run_all.TASK, check_videos=False)
    assert task.objects == timed.objects and task.negatives == timed.negatives
    assert task.demonstrations == timed.demonstrations
    assert task.train_config() == run_all._train_config(True)  # same cache key as nemo_demo


def test_speed_markdown_reports_every_figure() -> None:
    row = {"precision": "fp32", "s_per_step": 7.5, "fps": 16.0}
    speed = {
        "train": {
            "rows": [{**row, "config": "paper"}, {**row, "config": "ours", "s_per_step": 0.15}],
            "steps": 3,
            "frames": 256,
            "threads": 2,
            "cpu_capability": "AVX512",
            "train_ratio": 50.0,
            "fps_ratio": 1.0,
            "default_steps": 280,
            "_load": 0.4,
        },
        "extract": {
            "task": "tasks/cow_top.yaml",
            "cold_s": 241.3,
            "train_s": {"cow": 46.0, "cube": 48.9},
            "warm_s": [3.3, 3.1, 3.2],
            "warm_median_s": 3.2,
            "threads": 2,
        },
    }
    text = run_all._speed_markdown(speed)
    for figure in ("7.50", "0.150", "50.0x", "241", "46-49", "3.2", "3.3, 3.1, 3.2", "280"):
        assert figure in text, figure
    skipped = run_all._speed_markdown({**speed, "extract": {"_skipped": "not rendered"}})
    assert "skipped: not rendered" in skipped
