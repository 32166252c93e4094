"""The seed and demo studies' bookkeeping (their measurements are in docs/method.md)."""

from __future__ import annotations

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


def test_detect_speed_times_both_readouts():
    from benchmarks.detect_speed import detect_fps

    assert detect_fps(False, frames=1, size=(64, 48)) > 0
    assert detect_fps(True, frames=1, size=(64, 48)) > 0
