"""Rejecting a bad draw: does the reported centre lie on what moves, and the redraw loop."""

from __future__ import annotations

import numpy as np
import pytest
from test_motion import _scene

from lfd_nemo import agreement as ag
from lfd_nemo import train as tr
from lfd_nemo.detector import Detections
from lfd_nemo.train import TrainConfig, train_detector

TINY = dict(height=24, depth=1, channels=4, steps=6, restarts=2, rung_steps=2, val_every=2)


def test_centre_on_foreground_within_a_cell():
    fg = np.zeros((5, 10, 12), bool)
    fg[:, 4:6, 4:6] = True
    xy = np.array([[4.5, 4.5], [3.2, 3.9], [8.0, 8.0], [-30.0, 4.5], [np.nan, 4.5]])
    # on it, one cell diagonal from it, far, outside the frame, not finite
    assert ag.centre_on_foreground(xy, fg).tolist() == [True, True, False, False, False]


class _Fixed:
    """A detector stand-in that reports the same centre in every frame."""

    def __init__(self, xy: tuple[float, float]) -> None:
        self.xy = xy

    def detect(self, frames: np.ndarray, size: tuple[int, int]) -> Detections:
        n = len(frames)
        xy = np.tile(np.asarray(self.xy, float), (n, 1))
        return Detections(xy, np.ones(n, np.float32), np.ones(n, bool))


def test_motion_agreement_is_the_share_of_moving_frames_with_the_centre_on_them():
    pos, neg = _scene(n=60), _scene(n=60)
    pos[:45, 4:8, 4:8] = (20, 200, 20)  # the object stands at the top left in 45 frames
    pos[45:, 12:16, 16:20] = (20, 200, 20)  # and at the bottom right in 15
    held = np.ones(60, bool)
    assert ag.motion_agreement(_Fixed((5.5, 5.5)), pos, [neg], held) == pytest.approx(0.75)
    assert ag.motion_agreement(_Fixed((17.5, 13.5)), pos, [neg], held) == pytest.approx(0.25)
    held[:35] = False  # only the held-out frames count
    assert ag.motion_agreement(_Fixed((17.5, 13.5)), pos, [neg], held) == pytest.approx(15 / 25)
    held[:50] = False  # 10 frames are too few for a verdict
    assert ag.motion_agreement(_Fixed((17.5, 13.5)), pos, [neg], held) is None


def test_motion_agreement_gives_no_verdict_without_motion_or_held_out_frames():
    pos, neg = _scene(n=40), _scene(n=40)
    assert ag.motion_agreement(_Fixed((5.5, 5.5)), pos, [neg], np.ones(40, bool)) is None
    pos[:, 4:8, 4:8] = (20, 200, 20)
    assert ag.motion_agreement(_Fixed((5.5, 5.5)), pos, [neg], np.zeros(40, bool)) is None


def _agreements(monkeypatch, values):
    """Make the k-th trained draw agree on ``values[k]`` of its frames."""
    it = iter(values)
    monkeypatch.setattr(tr, "motion_agreement", lambda *a: next(it))


def test_a_draw_that_disagrees_with_motion_is_trained_again(synthetic_clip, monkeypatch):
    _agreements(monkeypatch, [0.3, 0.95])
    steps = []
    cfg = TrainConfig(**TINY, seed=5)
    det = train_detector(
        synthetic_clip.positive,
        [synthetic_clip.negative],
        cfg,
        on_step=lambda step, total, _: steps.append((step, total)),
    )
    m = det.metadata
    assert m["draws"] == [{"seed": 5, "agreement": 0.3}, {"seed": 1005, "agreement": 0.95}]
    assert m["draw"] == 1 and m["agreement"] == 0.95 and m["config"] == cfg.to_dict()
    one = steps[-1][0] // 2  # both draws run the same schedule; progress counts on
    assert [s for s, _ in steps] == list(range(1, 2 * one + 1)) and steps[-1][1] == 2 * one


def test_the_draw_that_agrees_best_is_kept_when_none_agrees(synthetic_clip, monkeypatch, caplog):
    _agreements(monkeypatch, [0.5, 0.2, 0.4])
    det = train_detector(synthetic_clip.positive, [synthetic_clip.negative], TrainConfig(**TINY))
    assert [d["agreement"] for d in det.metadata["draws"]] == [0.5, 0.2, 0.4]
    assert det.metadata["draw"] == 0 and det.metadata["agreement"] == 0.5
    failed = [r.getMessage() for r in caplog.records if "self-check failed" in r.getMessage()]
    video = synthetic_clip.positive
    note = ag.self_check_note(det.metadata)
    assert failed == [f"positive video {video}: {note}"], failed  # once, of the kept draw
    assert "50 %" in failed[0] and "kept draw of 3;" in failed[0] and "film it again" in failed[0]


def test_self_check_note_only_for_a_kept_draw_below_the_bar():
    assert ag.self_check_note({"agreement": ag.AGREEMENT_MIN}) is None
    assert ag.self_check_note({"agreement": 0.95, "draws": [{}]}) is None
    assert ag.self_check_note({"agreement": None}) is None  # no verdict
    assert ag.self_check_note({}) is None  # a detector from before the check
    note = ag.self_check_note({"agreement": 0.364, "draws": [{}]})
    assert note is not None and "36 %" in note and "kept draw of 1;" in note, note
    # the fix that fits how it was trained
    cut = ag.self_check_note({"agreement": 0.5, "out_of_time": True, "config": {"redraws": 2}})
    assert cut is not None and "give it more time" in cut and "film it" not in cut
    none = ag.self_check_note({"agreement": 0.5, "config": {"redraws": 0}})
    assert none is not None and "allow redraws" in none
    # the time budget stopped the redraws: one of three draws trained
    short = ag.self_check_note({"agreement": 0.5, "draws": [{}], "config": {"redraws": 2}})
    assert short is not None and "1 of its 3 draws: give it more time" in short
    # a hand-edited file: no note, no traceback
    for odd in ("0.5", True, False, float("nan"), -1.0, [0.5]):
        assert ag.self_check_note({"agreement": odd}) is None, odd
    bad = ag.self_check_note({"agreement": 0.5, "draws": 3, "config": ["redraws"]})
    assert bad is not None and "kept draw of 1;" in bad


def test_detector_notes_of_a_reward_spec_read_each_detectors_json(tmp_path):
    import json

    spec = tmp_path / "out" / "reward.json"
    (tmp_path / "out" / "detectors").mkdir(parents=True)
    for name, meta in {"bad": {"agreement": 0.2}, "good": {"agreement": 0.9}, "list": [1]}.items():
        (tmp_path / "out" / "detectors" / f"{name}.json").write_text(json.dumps(meta))
    (tmp_path / "out" / "detectors" / "torn.json").write_text("{")
    rel = {n: f"detectors/{n}.pt" for n in ("bad", "good", "list", "torn", "missing")}
    notes = ag.detector_notes(spec, rel)
    assert list(notes) == ["bad"] and "20 %" in notes["bad"]


@pytest.mark.parametrize(("redraws", "value"), [(0, 0.1), (2, 0.9), (2, None)])
def test_no_redraw_when_off_agreeing_or_without_a_verdict(
    synthetic_clip, monkeypatch, redraws, value
):
    _agreements(monkeypatch, [value])
    cfg = TrainConfig(**TINY, redraws=redraws)
    det = train_detector(synthetic_clip.positive, [synthetic_clip.negative], cfg)
    assert det.metadata["draws"] == [{"seed": 0, "agreement": value}]


def test_ctrl_c_in_a_redraw_says_interrupted(synthetic_clip, monkeypatch):
    # the first draw disagrees; Ctrl-C while the second trains: the result is not a finished
    # detector (extract does not cache it, train exits 130), though the first draw is kept
    real = tr._train_draw
    calls = []

    def draw(*args):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(tr, "_train_draw", draw)
    _agreements(monkeypatch, [0.3])
    det = train_detector(synthetic_clip.positive, [synthetic_clip.negative], TrainConfig(**TINY))
    assert det.metadata["interrupted"] is True
    assert det.metadata["draws"] == [{"seed": 0, "agreement": 0.3}]


def test_a_finished_draw_beats_one_cut_short(synthetic_clip, monkeypatch):
    real = tr._train_draw

    def draw(*args):
        det = real(*args)
        det.metadata["out_of_time"] = args[4].seed != 0  # the redraw ran out of time
        return det

    monkeypatch.setattr(tr, "_train_draw", draw)
    _agreements(monkeypatch, [0.3, 0.9])
    det = train_detector(synthetic_clip.positive, [synthetic_clip.negative], TrainConfig(**TINY))
    assert [d["agreement"] for d in det.metadata["draws"]] == [0.3, 0.9]
    assert det.metadata["draw"] == 0 and det.metadata["interrupted"] is False
