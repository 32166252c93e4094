from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from benchmarks.real_study import box_iou
from lfd_nemo.batches import TrainingData, pairs, val_mask
from lfd_nemo.errors import InputError
from lfd_nemo.train import TrainConfig, calibrate_threshold, train_detector
from lfd_nemo.video import Video, read_video

# redraws=0: a network this small fails the motion check and would be trained three times
# (the redraws have their own tests, tests/test_agreement.py)
TINY = dict(
    height=24, depth=1, channels=4, steps=6, restarts=2, rung_steps=2, val_every=2, redraws=0
)


def _video(frames: np.ndarray, name: str = "v") -> Video:
    return Video(frames, (frames.shape[2], frames.shape[1]), 15.0, Path(name))


# ---------------------------------------------------------------------------------- config


def test_config_round_trip():
    cfg = TrainConfig(steps=123, width=80, w_presence=2.5)
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg


def test_config_unknown_key_names_it():
    with pytest.raises(InputError, match="'stepz'") as e:
        TrainConfig.from_dict({"stepz": 3})
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("steps", 0),
        ("d_max", 10),
        ("lr", 0),
        ("readout", "mean"),
        ("precision", "fp16"),
        ("val_fraction", 0.7),
        ("width", -1),
        ("time_budget", -5),
        ("val_batches", 0),
        ("flip", "yes"),
        ("clutter", 1.5),
        ("tta", 1),
        ("distill_steps", -1),
        ("distill_steps", True),
        ("hard_negatives", 0),
        # too large: exhausts memory or overflows a seed, so refused before training
        ("seed", 10**23),
        ("seed", -(10**23)),
        ("batch_size", 10**9),
        ("readout_radius", 10**21),
        ("height", 4096),
        ("channels", 10**6),
        ("half_blocks", 5),
        ("half_blocks", -1),
        ("half_blocks", True),
        # finite, but over float32's largest: torch's optimiser overflowed (a traceback)
        ("lr", 1e39),
        ("beta", 1e300),
    ],
)
def test_config_invalid_value_names_field(key, value):
    with pytest.raises(InputError, match=f"'{key}'"):
        TrainConfig.from_dict({key: value})


def test_training_memory_is_estimated_and_a_training_that_cannot_fit_refused(monkeypatch):
    """The estimate reproduces the measured peaks (`TrainConfig.training_bytes`); a training
    it puts over the available memory is refused before it starts, where Linux's
    out-of-memory killer used to end it without a word (height 1500 on a 23 GB machine)."""
    import json

    import lfd_nemo.train_config as tc

    record = Path(__file__).parents[1] / "benchmarks/studies/train_memory/record.txt"
    rows = [json.loads(r) for r in record.read_text().splitlines() if r.startswith("{")]
    assert len(rows) == 7
    for row in rows:
        h, w = map(int, row["input"].split("x"))
        changes = {k: v for k, v in row.items() if k in ("channels", "depth", "batch_size")}
        est = TrainConfig(**changes).training_bytes((h, w))
        assert abs(est / (row["peak_gb"] * 1e9) - 1) < 0.35, (row, est)
    monkeypatch.setattr(tc, "available_memory", lambda: int(6e9))
    TrainConfig().check_memory((120, 160))  # 5.1 GiB
    with pytest.raises(InputError, match=r"at 240x320 px needs about 19\.4 GiB .* 5\.6 GiB"):
        TrainConfig().check_memory((240, 320))
    monkeypatch.setattr(tc, "available_memory", lambda: int(1e9))  # TINY's network: 7.9 GiB
    pos = np.zeros((120, 48, 64, 3), np.uint8)
    with pytest.raises(InputError, match="lower the detector config's 'height'"):
        train_detector(_video(pos), [_video(pos + 1)], TrainConfig(**{**TINY, "height": 240}))
    monkeypatch.setattr(tc, "available_memory", lambda: None)  # not Linux: no check
    TrainConfig().check_memory((2048, 2048))


def test_a_derived_input_width_over_the_limit_is_refused_before_training():
    """1200 px high on 1080p is 2133 px wide: the detector file would not load (limit 2048)."""
    assert TrainConfig(height=1152).input_size((1920, 1080)) == (1152, 2048)
    with pytest.raises(InputError, match="'height' = 1200 makes the network input 2133 px"):
        TrainConfig(height=1200).input_size((1920, 1080))


def test_config_tta_needs_flip():
    with pytest.raises(InputError, match="'tta'.*flip: true or tta: false"):
        TrainConfig.from_dict({"tta": True, "flip": False})
    with pytest.raises(InputError, match="'distill_steps'.*flip: true or distill_steps: 0"):
        TrainConfig.from_dict({"distill_steps": 5, "flip": False})


def test_distillation_brings_the_single_pass_map_to_the_mirrored_one(synthetic_clip):
    pos, neg = synthetic_clip.positive, [synthetic_clip.negative]
    plain = train_detector(pos, neg, TrainConfig(**TINY))
    student = train_detector(pos, neg, TrainConfig(**TINY, distill_steps=40))
    assert plain.metadata["distill_loss"] is None and student.metadata["distill_loss"] >= 0
    assert not student.tta  # one pass per frame
    frames = read_video(pos, plain.input_size).frames[::5]
    plain.tta = True
    target = plain._logits(frames)  # the teacher: the trained network, mirrored
    plain.tta = False
    before = float((plain._logits(frames) - target).pow(2).mean())
    after = float((student._logits(frames) - target).pow(2).mean())
    assert after < 0.75 * before, (before, after)  # measured: about 0.46


def test_tta_changes_the_readout_not_the_training(synthetic_clip):
    """Same weights and losses; the threshold is calibrated on the readout that is used."""
    pos, neg = synthetic_clip.positive, [synthetic_clip.negative]
    plain = train_detector(pos, neg, TrainConfig(**TINY))
    tta = train_detector(pos, neg, TrainConfig(**TINY, tta=True))
    assert tta.tta and not plain.tta
    assert tta.metadata["losses"] == plain.metadata["losses"]
    for k, v in plain.model.state_dict().items():
        assert torch.equal(v, tta.model.state_dict()[k]), k
    frames = read_video(pos).frames[::10]
    conf = tta.detect(frames).confidence
    assert not np.allclose(conf, plain.detect(frames).confidence)
    assert tta.threshold != plain.threshold
    np.testing.assert_array_equal(tta.detect(frames).present, conf >= tta.threshold)


def test_config_yaml_ints_become_floats():
    cfg = TrainConfig.from_dict({"w_presence": 5, "lr": 1})
    assert isinstance(cfg.w_presence, float) and cfg.w_presence == 5.0


@pytest.mark.parametrize(("size", "expected"), [((320, 240), (60, 80)), ((768, 432), (60, 107))])
def test_input_size_keeps_aspect(size, expected):
    assert TrainConfig().input_size(size) == expected
    assert TrainConfig(width=50).input_size(size) == (60, 50)


# ---------------------------------------------------------------------------------- data


def test_val_mask_is_chunks():
    m = val_mask(1000, 0.2)
    assert m.sum() == 200
    assert np.count_nonzero(np.diff(m.astype(int))) == 4  # two contiguous chunks
    assert not val_mask(1000, 0.0).any()


def test_pairs_respect_mask_and_distance():
    ok = np.ones(30, dtype=bool)
    ok[10:15] = False
    p = pairs(ok, range(3, 6))
    assert ok[p[:, 0]].all() and ok[p[:, 1]].all()
    assert set(np.unique(p[:, 1] - p[:, 0])) == {3, 4, 5}


def test_batches_follow_section_3c():
    import torch

    n = 400
    # frame t carries its index in its pixels so the batch can be decoded
    pos = np.zeros((n, 4, 4, 3), np.uint8)
    pos[:, :, :, 0] = (np.arange(n) % 256)[:, None, None]
    pos[:, :, :, 1] = (np.arange(n) // 256)[:, None, None]
    neg = np.full((50, 4, 4, 3), 7, np.uint8)
    cfg = TrainConfig(height=4, width=4, batch_size=5)
    data = TrainingData(_video(pos), [_video(neg)], cfg)
    batch = data.batch(data.train, 5, torch.Generator().manual_seed(0)).numpy()
    # the extent head trains with the network: its motion targets ride as a fourth channel
    assert batch.shape == (25, 4, 4, 4)
    frames, targets = batch[..., :3], batch[..., 3]
    assert (targets[20:] == 0).all()  # a negative frame shows no part of the object
    idx = frames[:, 0, 0, 0].astype(int) + 256 * frames[:, 0, 0, 1].astype(int)
    np.testing.assert_array_equal(targets[:20], data.targets.numpy()[idx[:20]])
    assert (idx[5:10] - idx[:5] == 1).all()  # consecutive pairs
    d = idx[15:20] - idx[10:15]
    assert ((d >= 50) & (d <= 100)).all()  # distant pairs
    assert (frames[20:] == 7).all()  # negatives
    val = set(np.flatnonzero(val_mask(n, cfg.val_fraction)))
    assert not val & set(idx[:20].tolist())  # no held-out frame in a training batch


def test_hard_negatives_keep_the_most_confident_candidates():
    from lfd_nemo.model import to_input
    from lfd_nemo.train import _Run

    rng = np.random.default_rng(0)
    pos = rng.integers(0, 256, (200, 12, 16, 3), dtype=np.uint8)
    neg = rng.integers(0, 256, (60, 12, 16, 3), dtype=np.uint8)
    cfg = TrainConfig(
        height=12, width=16, depth=1, channels=4, batch_size=4, d_min=5, d_max=10,
        hard_negatives=3, precision="fp32",
    )  # fmt: skip
    data = TrainingData(_video(pos), [_video(neg)], cfg)
    run = _Run(0, cfg, "fp32")
    frames = data.batch(data.train, 4, run.gen)
    # the candidates it will draw: the batch's 4 negatives and 8 more from the same stream
    extra = data.negatives(data.train, 8, torch.Generator().set_state(run.gen.get_state()))
    out = run._hardest_negatives(data, frames)
    assert run.model.training  # back in train mode for the step
    assert torch.equal(out[:16], frames[:16])  # the positive pairs are untouched

    def score(x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            run.model.eval()
            s = torch.logsumexp(run.model(to_input(x[..., :3])).flatten(1), dim=1)
            run.model.train()
        return s

    best = torch.sort(score(torch.cat([frames[16:], extra])), descending=True).values[:4]
    torch.testing.assert_close(torch.sort(score(out[16:]), descending=True).values, best)
    assert not torch.equal(out[16:], frames[16:])  # 4 of 12 random frames: some swap


# ---------------------------------------------------------------------------------- calibration


def test_calibrate_threshold_separable():
    thr, bal = calibrate_threshold(np.array([5.0, 6.0, 7.0]), np.array([1.0, 2.0, 3.0]))
    assert 3.0 < thr <= 5.0 and bal == 1.0


def test_calibrate_threshold_overlap():
    thr, bal = calibrate_threshold(np.array([2.0, 6.0, 7.0, 8.0]), np.array([1.0, 3.0, 4.0, 9.0]))
    # best: threshold between 4 and 6 -> TPR 3/4, TNR 3/4
    assert 4.0 < thr < 6.0 and bal == pytest.approx(0.75)


# ---------------------------------------------------------------------------------- training


def test_too_short_positive_says_how_many_frames():
    pos = np.zeros((60, 8, 8, 3), np.uint8)
    with pytest.raises(InputError, match="at least 101 are needed"):
        train_detector(_video(pos), [_video(pos + 1)], TrainConfig(**TINY))


def test_identical_negative_is_rejected(synthetic_clip, tmp_path):
    copy = tmp_path / "same.mp4"
    copy.write_bytes(synthetic_clip.positive.read_bytes())
    with pytest.raises(InputError, match="same content as the positive"):
        train_detector(synthetic_clip.positive, [copy], TrainConfig(**TINY))


def test_a_negative_of_another_aspect_ratio_is_rejected():
    pos = np.zeros((120, 48, 64, 3), np.uint8)
    turned = np.zeros((120, 64, 48, 3), np.uint8)
    with pytest.raises(InputError, match=r"negative video 'hand' is 48x64 .* 'cow' is 64x48"):
        train_detector(_video(pos, "cow"), [_video(turned, "hand")], TrainConfig(**TINY))


def test_missing_negative_names_role(synthetic_clip, tmp_path):
    with pytest.raises(InputError, match="negative video.*not found"):
        train_detector(synthetic_clip.positive, [tmp_path / "x.mp4"], TrainConfig(**TINY))


def test_no_negatives():
    with pytest.raises(InputError, match="no negative"):
        train_detector(Path("x"), [], TrainConfig(**TINY))


def test_reproducible_and_metadata(synthetic_clip):
    cfg = TrainConfig(**TINY, seed=3)
    a = train_detector(synthetic_clip.positive, [synthetic_clip.negative], cfg)
    b = train_detector(synthetic_clip.positive, [synthetic_clip.negative], cfg)
    assert a.metadata["losses"] == b.metadata["losses"]
    frames = read_video(synthetic_clip.positive).frames[:10]
    np.testing.assert_array_equal(a.detect(frames).xy, b.detect(frames).xy)
    c = train_detector(
        synthetic_clip.positive, [synthetic_clip.negative], TrainConfig(**{**TINY, "seed": 4})
    )
    assert c.metadata["losses"] != a.metadata["losses"]
    m = a.metadata
    # 2 restarts x 2 steps, then the survivor to 6
    assert len(m["losses"]["total"]) == 6
    assert m["config"] == cfg.to_dict() and m["seconds"] > 0 and "version" in m
    assert set(m["losses"]) == {"variation", "slowness", "presence", "extent", "total"}
    assert a.input_size == (24, 32)


def test_keyboard_interrupt_keeps_best_so_far(synthetic_clip):
    def stop(step, total, losses):
        if step == 5:
            raise KeyboardInterrupt

    cfg = TrainConfig(**{**TINY, "restarts": 1, "steps": 20})
    det = train_detector(synthetic_clip.positive, [synthetic_clip.negative], cfg, on_step=stop)
    assert det.metadata["interrupted"] and det.metadata["best_step"] in (2, 4)
    assert not det.metadata["out_of_time"]


def test_keyboard_interrupt_in_distillation_keeps_the_trained_network(synthetic_clip, monkeypatch):
    import lfd_nemo.train as train_module

    def stop(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_module, "distill_mirror_mean", stop)
    cfg = TrainConfig(**TINY, distill_steps=5)
    det = train_detector(synthetic_clip.positive, [synthetic_clip.negative], cfg)
    assert det.metadata["interrupted"] and det.metadata["distill_loss"] is None


def test_keyboard_interrupt_before_any_model_propagates(synthetic_clip):
    def stop(step, total, losses):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_detector(
            synthetic_clip.positive, [synthetic_clip.negative], TrainConfig(**TINY), on_step=stop
        )


def test_time_budget_stops_early(synthetic_clip):
    cfg = TrainConfig(**{**TINY, "steps": 100000, "time_budget": 1.0})
    det = train_detector(synthetic_clip.positive, [synthetic_clip.negative], cfg)
    assert det.metadata["out_of_time"] and len(det.metadata["losses"]["total"]) < 100000
    assert not det.metadata["interrupted"]  # a budget stop is a finished detector


@pytest.mark.slow
def test_learns_synthetic_square(synthetic_clip):
    """Issue 2 'Done when': error < 3 % of the diagonal, `present` separates the clips."""
    from conftest import make_synthetic_frames

    # One run of 60 steps, no restarts (the default: 3 restarts, 280 steps in all). Measured
    # 2026-12-24, seeds 0-4, fp32, 2 threads: error 0.44-0.57 px, present 100 % / 0 % of the
    # negatives, every box holding the square, 14-16 px wide, its centre 0.7-1.0 px off, IoU
    # 0.63-0.72, in 20-24 s (seeds 3 and 4: 36-38 s through a redraw, their first draws
    # agreeing with motion on 0 % and 2 %). The default's 120 steps (2026-12-18): error
    # 0.41-0.47 px, IoU 0.63-0.68, 42-44 s in the suite.
    cfg = TrainConfig(height=48, steps=60, restarts=1)
    det = train_detector(synthetic_clip.positive, [synthetic_clip.negative_dir], cfg)
    # held-out clip: new background noise and trajectory phase (other seed)
    pos, neg, xy = make_synthetic_frames(seed=1)
    d = det.detect(pos)
    err = np.linalg.norm(d.xy - xy, axis=1)
    diagonal = np.hypot(*synthetic_clip.size)
    assert err.mean() < 0.03 * diagonal
    assert d.present.mean() > 0.95
    assert det.detect(neg).present.mean() < 0.05
    # issue 13: the extent head reports the square's box (12 x 12 px, known exactly). Cells
    # are 2 px here (input 48 of 96 rows) and the mask takes in the partly covered cells
    # around the square: around them the box measured 16 x 16 px (bf16) and 18 x 16 (fp32,
    # another CPU); through their centres (extent_readout.EDGE_INSET) it is a cell smaller.
    # So: the box holds the square, is at most two cells larger on each side, and is
    # centred on it.
    assert det.metadata["extent"]["masks"] > 0.5  # the square is alone in most frames
    true_box = np.concatenate([xy - 5.5, xy + 5.5], axis=1)
    holds = (d.box[:, :2] <= true_box[:, :2] + 1) & (d.box[:, 2:] >= true_box[:, 2:] - 1)
    assert holds.all(axis=1).mean() > 0.9
    size = np.median(d.box[:, 2:] - d.box[:, :2] + 1, axis=0)
    assert np.all((size >= 11) & (size <= 12 + 2 * 2 * 2)), size
    centre = (d.box[:, :2] + d.box[:, 2:]) / 2
    assert np.linalg.norm(centre - xy, axis=1).mean() < 2.0
    assert box_iou(d.box, true_box).mean() > 0.4


REAL_CLIP = (
    Path(__file__).resolve().parents[2] / "shared/real_videos/one-by-one-person-detection.mp4"
)


@pytest.mark.slow
@pytest.mark.skipif(not REAL_CLIP.is_file(), reason="real clip not in ../shared/real_videos/")
def test_finds_person_in_held_out_visitors():
    """Real footage: learn the person, find them in visitors it never trained on.

    Labels come from the benchmark's documented rule (`benchmarks/real_clip.py`: difference
    from the empty room at the start, largest blob); whole visitors are held out for testing.
    """
    from benchmarks.real_clip import inside_box, label_clip

    labels = label_clip(REAL_CLIP)
    train_pos, train_neg, test = labels.split()
    # one run of 60 steps (no restarts): at seeds 0-4 (2026-12-18; seed 4 through a redraw)
    # 100 % of the held-out detections inside the box, present on 100 %, on none of the empty
    # room, training in 36-37 s at two threads (68 s with the redraw). 120 steps gave the same
    # at seeds 0-2 and took 92 s in the suite; 2 restarts and 330 steps, 145 s.
    cfg = TrainConfig(height=54, steps=60, restarts=1)
    v = read_video(REAL_CLIP, cfg.input_size((labels.width, labels.height)))
    pos = Video(v.frames[train_pos], v.original_size, v.fps, v.path)
    neg = Video(v.frames[train_neg], v.original_size, v.fps, v.path)
    det = train_detector(pos, [neg], cfg)

    person = test[labels.present[test]]
    empty = test[labels.empty[test]]
    d = det.detect(v.frames[person], v.original_size)
    assert inside_box(d.xy, labels.box[person], margin=10.0).mean() > 0.8
    assert d.present.mean() > 0.7
    assert det.detect(v.frames[empty], v.original_size).present.mean() < 0.3


def test_augmentation_changes_inputs_not_validation():
    import torch

    from lfd_nemo.model import SpatialEncoder
    from lfd_nemo.train import _losses

    torch.manual_seed(0)
    model = SpatialEncoder(1, 4).eval()
    frames = torch.randint(0, 256, (10, 8, 8, 3), dtype=torch.uint8)
    before = frames.clone()
    cfg = TrainConfig(batch_size=2, noise_std=0.0)
    plain = _losses(model, frames, 2, cfg, "fp32", torch.Generator().manual_seed(1))
    again = _losses(model, frames, 2, cfg, "fp32", torch.Generator().manual_seed(1))
    jitter = _losses(model, frames, 2, cfg, "fp32", torch.Generator().manual_seed(1), augment=0.3)
    assert plain["total"].detach().item() == again["total"].detach().item()
    assert plain["total"].detach().item() != jitter["total"].detach().item()
    assert torch.equal(frames, before)  # the cached uint8 frames are never modified


def test_flip_mirrors_both_frames_of_a_pair_alike():
    import torch

    from lfd_nemo.train import _flip_pairs

    b, h, w = 4, 6, 8  # even sizes: no pixel is its own mirror image
    # frame i holds a single bright pixel at (row i % h, col i % w): its flip is traceable
    x = torch.zeros(5 * b, 3, h, w, dtype=torch.uint8)
    for i in range(5 * b):
        x[i, :, i % h, i % w] = 255
    y = _flip_pairs(x, b, torch.Generator().manual_seed(0))

    def same_flip(i: int, j: int) -> bool:
        # a frame's flip is recovered from where its pixel went
        def how(k: int) -> tuple[bool, bool]:
            for fh in (False, True):
                for fv in (False, True):
                    z = x[k].flip(-1) if fh else x[k]
                    z = z.flip(-2) if fv else z
                    if torch.equal(z, y[k]):
                        return fh, fv
            raise AssertionError(f"frame {k} is not a flip of its input")

        return how(i) == how(j)

    for k in range(b):
        assert same_flip(k, b + k)  # consecutive pair
        assert same_flip(2 * b + k, 3 * b + k)  # distant pair
    changed = [not torch.equal(x[i], y[i]) for i in range(5 * b)]
    assert any(changed) and not all(changed)
    assert y.dtype == torch.uint8 and y.shape == x.shape


# ---------------------------------------------------------------------------------- clutter


def _scene(n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 30, 40, 3)`` frames of one static textured table."""
    table = rng.integers(90, 130, (30, 40, 3), dtype=np.uint8)
    return np.repeat(table[None], n, axis=0)


def test_foreground_masks_find_what_moves():
    from lfd_nemo.batches import foreground_masks

    frames = _scene(60, np.random.default_rng(0))
    for t in range(60):  # a 4x4 white square sliding right; the last frame is relit
        frames[t, 10:14, t % 30 : t % 30 + 4] = 255
    frames[-1] = np.clip(frames[-1].astype(int) + 80, 0, 255).astype(np.uint8)
    masks = foreground_masks(frames)
    assert masks[5, 10:14, 5:9].all()  # the square
    assert masks[5].sum() <= 6 * 6  # ... plus at most its one-pixel rim
    assert not masks[5, 20:, :].any()  # no speckle on the table
    assert not masks[-1].any()  # the median is no background there: nothing to paste


def test_small_parts_drop_the_arm():
    from lfd_nemo.batches import small_parts

    m = np.zeros((1, 30, 40), bool)
    m[0, 0:5, 0:30] = True  # 150 px: an arm reaching in (12.5 % of the frame)
    m[0, 20:24, 30:34] = True  # 16 px: an object at rest
    parts = small_parts(m)
    assert parts[0].sum() == 16 and parts[0, 20:24, 30:34].all()


def _clutter_data(clutter: float):
    rng = np.random.default_rng(1)
    pos = _scene(300, rng)
    for t in range(300):  # the object: a white square moving along a circle, lower half
        y, x = int(19 + 5 * np.sin(t / 20)), int(18 + 12 * np.cos(t / 20))
        pos[t, y : y + 4, x : x + 4] = 255
    neg = _scene(300, rng)
    for t in range(300):  # a distractor: a red square that rests at one of six places, top row
        k = (t // 50) % 6
        neg[t, 2:5, 2 + 6 * k : 5 + 6 * k] = (255, 0, 0)
    cfg = TrainConfig(height=30, width=40, batch_size=4, d_min=20, d_max=40, clutter=clutter)
    return TrainingData(_video(pos), [_video(neg)], cfg)


def test_clutter_pastes_a_still_distractor_behind_the_object():
    import torch

    data = _clutter_data(1.0)
    frames = data.batch(data.train, 4, torch.Generator().manual_seed(0), clutter=True).numpy()
    # the same draw without the paste: the frames the pastes went into
    plain = data.batch(data.train, 4, torch.Generator().manual_seed(0)).numpy()
    pasted = (frames[..., :3] != plain[..., :3]).any(axis=-1)
    assert (frames[..., 3][pasted] == 0).all()  # a pasted thing is not the object
    frames, plain = frames[..., :3], plain[..., :3]
    red = (frames[..., 0] == 255) & (frames[..., 1] == 0)  # (20, h, w)
    white = (frames == 255).all(axis=-1)
    assert red[:16].reshape(16, -1).any(axis=1).all()  # every positive got a distractor
    for k in range(4):  # both frames of a pair: the same distractor, in the same place
        assert (red[k] == red[4 + k]).all() and (red[8 + k] == red[12 + k]).all()
    assert (white[:16].reshape(16, -1).sum(axis=1) == 16).all()  # the object is never covered
    changed = (frames != plain).any(axis=-1)  # (20, h, w)
    assert changed[16:].any()  # negatives get distractors of their own
    # only the distractor and its rim of table pixels come along, never the hand-sized rest
    assert changed.reshape(20, -1).sum(axis=1).max() <= 2 * 5 * 5


def test_clutter_off_leaves_batches_as_before():
    import torch

    on, off = _clutter_data(1.0), _clutter_data(0.0)
    plain = off.batch(off.train, 4, torch.Generator().manual_seed(0), clutter=True)
    # validation batches (clutter=False) and clutter=0 draw the same frames as ever
    assert torch.equal(plain, on.batch(on.train, 4, torch.Generator().manual_seed(0)))
    assert off.pos_masks is None  # nothing is computed when clutter is off


def test_clutter_max_pastes_up_to_that_many():
    import torch

    data = _clutter_data(1.0)
    data.cfg.clutter_max = 3
    frames = data.batch(data.train, 4, torch.Generator().manual_seed(0), clutter=True).numpy()
    red = (frames[..., 0] == 255) & (frames[..., 1] == 0)
    # distractors rest at six places 6 px apart: count the 3x3 squares in the positives' top
    # row (two pastes of one place look like one)
    squares = red[:16, 3, :].sum(axis=1) // 3
    assert squares.min() >= 1 and squares.max() <= 3 and squares.max() > 1


def test_rotate_turns_whole_minibatches():
    import torch

    from lfd_nemo.model import SpatialEncoder
    from lfd_nemo.train import _losses

    model = SpatialEncoder(1, 4).eval()
    frames = torch.randint(0, 256, (10, 6, 8, 3), dtype=torch.uint8)
    cfg = TrainConfig(batch_size=2, noise_std=0.0)
    seen = []
    features = model.features
    model.features = lambda x: (seen.append(tuple(x.shape[-2:])), features(x))[1]
    for seed in range(8):
        _losses(model, frames, 2, cfg, "fp32", torch.Generator().manual_seed(seed), rotate=True)
    assert set(seen) == {(6, 8), (8, 6)}  # some minibatches turned, some not, never mixed
