"""Tests of the schedule replay behind the training default (benchmarks/restart_schedule.py)."""

from __future__ import annotations

from benchmarks.restart_schedule import analyse, replay


def _rows(table: dict[tuple[int, int], tuple[float, float]]) -> list[dict]:
    return [
        {"restart": r, "step": s, "val16": v, "val4": v, "test": t}
        for (r, s), (v, t) in table.items()
    ]


# restart -> step -> (validation loss, test error): restart 1 looks best at 40 steps, restart
# 2 at 80; restart 2's best validation is at 120, its last checkpoint is worse.
TABLE = {
    (0, 40): (0.9, 5.0), (0, 80): (0.8, 4.0), (0, 120): (0.7, 3.0),
    (1, 40): (0.5, 9.0), (1, 80): (0.6, 9.5), (1, 120): (0.6, 9.9),
    (2, 40): (0.7, 2.0), (2, 80): (0.4, 1.5), (2, 120): (0.3, 1.0), (2, 160): (0.35, 7.0),
    (0, 160): (0.7, 3.0), (1, 160): (0.6, 9.9),
}  # fmt: skip


def test_replay_ranks_at_the_rung_and_keeps_the_best_checkpoint():
    rows = _rows(TABLE)
    # ranked at 80: restart 2 (0.4) continues; its best validation (0.3) is at step 120
    assert replay(rows, 3, [80], 160, "val16") == 1.0
    # ranked at 40: restart 1 (0.5) then 2 (0.7) survive; at 80, restart 2 (0.4) wins
    assert replay(rows, 3, [40, 80], 160, "val16") == 1.0
    # restart 0 was dropped at 40, so its late best validation at 80 does not count
    late = _rows({**TABLE, (0, 80): (0.1, 4.0)})
    assert replay(late, 3, [40, 80], 160, "val16") == 1.0
    # a single rung at 40 keeps restart 1, the failed run
    assert replay(rows, 2, [40], 120, "val16") == 9.0
    # one run: the best-validation checkpoint of restart 0 up to the final step
    assert replay(rows, 1, [], 80, "val16") == 4.0


def test_analyse_counts_steps_and_skips_seeds_without_the_records():
    rec = {"seed": 0, "steps": 160, "objects": {"a": _rows(TABLE)}}
    out = {(r["schedule"], r["validation"]): r for r in analyse([rec])}
    default = out[("3 restarts, rung 80, to 120 (default)", "val16")]
    assert default["steps"] == 3 * 80 + 40 and default["per_seed"] == [1.0]
    assert out[("3 restarts, rung 40 and 80, to 160", "val4")]["steps"] == 3 * 40 + 2 * 40 + 80
    # a seed recorded without 16-batch validation counts for val4 only
    old = {"seed": 1, "steps": 160, "objects": {"a": [dict(r, val16=None) for r in _rows(TABLE)]}}
    for r in analyse([rec, old]):
        assert len(r["per_seed"]) == (1 if r["validation"] == "val16" else 2), r
