from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lfd_nemo.detector import Detections, Detector
from lfd_nemo.errors import InputError
from lfd_nemo.model import SpatialEncoder


@pytest.fixture
def detector() -> Detector:
    torch.manual_seed(0)
    return Detector(SpatialEncoder(2, 8), (24, 32), threshold=0.1, name="cube")


def _frames(n=4, h=48, w=64, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (n, h, w, 3), dtype=np.uint8)


@pytest.mark.parametrize(("h", "w"), [(48, 64), (24, 32), (100, 37), (240, 320)])
def test_detect_any_size_in_bounds(detector, h, w):
    d = detector.detect(_frames(3, h, w))
    assert isinstance(d, Detections) and len(d) == 3
    assert d.xy.shape == (3, 2) and d.xy.dtype == np.float64
    assert d.confidence.dtype == np.float32 and d.present.dtype == bool
    assert (d.xy[:, 0] >= -0.5).all() and (d.xy[:, 0] <= w - 0.5).all()
    assert (d.xy[:, 1] >= -0.5).all() and (d.xy[:, 1] <= h - 0.5).all()
    np.testing.assert_array_equal(d.present, d.confidence >= detector.threshold)


def test_original_size_maps_resized_frames_back(detector):
    big = _frames(2, 96, 128)
    small = np.stack([f[::4, ::4] for f in big])  # any (24, 32) version
    a = detector.detect(small, original_size=(128, 96))
    b = detector.detect(small)
    np.testing.assert_allclose(a.xy, (b.xy + 0.5) * 4 - 0.5, atol=1e-6)


def test_empty_batch(detector):
    d = detector.detect(np.zeros((0, 10, 10, 3), np.uint8))
    assert len(d) == 0


def test_heatmaps_are_distributions(detector):
    hm = detector.heatmaps(_frames(2))
    assert hm.shape == (2, 24, 32) and hm.dtype == np.float32
    np.testing.assert_allclose(hm.sum(axis=(1, 2)), 1.0, rtol=1e-4)


def test_bad_frames(detector):
    with pytest.raises(InputError, match=r"\(N, H, W, 3\)"):
        detector.detect(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(InputError, match="uint8"):
        detector.detect(np.zeros((1, 4, 4, 3), np.float32))


def test_detections_validate_shapes():
    with pytest.raises(ValueError, match="disagree"):
        Detections(np.zeros((2, 2)), np.zeros(3, np.float32), np.zeros(2, bool))


@pytest.mark.parametrize("readout", ["local", "global", "argmax"])
def test_save_load_round_trip(detector, tmp_path, readout):
    detector.readout = readout
    detector.metadata["fingerprint"] = "abc123"
    path = tmp_path / "sub" / "cube.pt"
    detector.save(path)
    assert path.is_file() and path.with_suffix(".json").is_file()
    loaded = Detector.load(path)
    assert loaded.name == "cube" and loaded.threshold == pytest.approx(0.1)
    assert loaded.metadata["fingerprint"] == "abc123" and loaded.readout == readout
    assert loaded.input_size == (24, 32)
    frames = _frames()
    a, b = detector.detect(frames), loaded.detect(frames)
    np.testing.assert_array_equal(a.xy, b.xy)
    np.testing.assert_array_equal(a.confidence, b.confidence)
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["schema"] == "lfd-nemo/detector/1" and "version" in meta
    # a plain tensor dict: loads with weights_only=True
    state = torch.load(path, weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())


def test_tta_is_the_mean_over_mirror_images(detector):
    frames = _frames(3)
    plain = detector._logits(frames)
    views = []
    for flip_y in (False, True):
        for flip_x in (False, True):
            view = frames[:, ::-1] if flip_y else frames
            view = view[:, :, ::-1] if flip_x else view
            logits = detector._logits(np.ascontiguousarray(view))  # (N, h, w)
            logits = logits.flip(1) if flip_y else logits
            views.append(logits.flip(2) if flip_x else logits)
    detector.tta = True
    np.testing.assert_allclose(detector._logits(frames), torch.stack(views).mean(0), atol=1e-5)
    assert not torch.allclose(detector._logits(frames), plain)  # the views do differ


def test_tta_detector_is_mirror_equivariant(detector):
    """With tta, a mirrored frame gives the mirrored location and the same confidence."""
    detector.tta = True
    frames = _frames(3, 48, 64)
    d = detector.detect(frames)
    lr = detector.detect(np.ascontiguousarray(frames[:, :, ::-1]))
    ud = detector.detect(np.ascontiguousarray(frames[:, ::-1]))
    np.testing.assert_allclose(lr.xy[:, 0], 63 - d.xy[:, 0], atol=1e-3)  # x' = W - 1 - x
    np.testing.assert_allclose(lr.xy[:, 1], d.xy[:, 1], atol=1e-3)
    np.testing.assert_allclose(ud.xy[:, 1], 47 - d.xy[:, 1], atol=1e-3)
    np.testing.assert_allclose(lr.confidence, d.confidence, rtol=1e-4)
    detector.tta = False
    plain = detector.detect(np.ascontiguousarray(frames[:, :, ::-1]))
    assert np.abs(plain.xy[:, 0] - (63 - detector.detect(frames).xy[:, 0])).max() > 1e-2


def test_tta_survives_save_and_old_files_load_plain(detector, tmp_path):
    detector.tta = True
    detector.save(tmp_path / "d.pt")
    assert Detector.load(tmp_path / "d.pt").tta
    meta_file = tmp_path / "d.json"
    meta = json.loads(meta_file.read_text())
    del meta["model"]["tta"]  # as written before tta existed
    meta_file.write_text(json.dumps(meta))
    assert not Detector.load(tmp_path / "d.pt").tta


def test_half_blocks_survive_save_and_old_files_load_without(tmp_path):
    det = Detector(SpatialEncoder(2, 8, half_blocks=1), (24, 32), threshold=0.1, name="cable")
    det.save(tmp_path / "d.pt")
    loaded = Detector.load(tmp_path / "d.pt")
    assert loaded.model.half_blocks == 1
    frames = _frames()
    np.testing.assert_array_equal(det.detect(frames).xy, loaded.detect(frames).xy)
    plain = Detector(SpatialEncoder(2, 8), (24, 32), threshold=0.1)
    plain.save(tmp_path / "p.pt")
    meta_file = tmp_path / "p.json"
    meta = json.loads(meta_file.read_text())
    del meta["model"]["half_blocks"]  # as written before half_blocks existed
    meta_file.write_text(json.dumps(meta))
    assert Detector.load(tmp_path / "p.pt").model.half_blocks == 0
    meta["model"]["half_blocks"] = 3  # more than its 2 blocks
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(InputError, match="'model.half_blocks'"):
        Detector.load(tmp_path / "p.pt")


def test_a_pt_of_another_run_is_refused_and_old_files_load(detector, tmp_path):
    """The metadata names its weights (sha256): a .pt copied in from another detector, or
    left by a run killed between the two renames, is refused, not read with the other's
    threshold and readout (a reward changed silently that way)."""
    detector.save(tmp_path / "a.pt")
    torch.manual_seed(1)
    other = Detector(SpatialEncoder(2, 8), (24, 32), threshold=0.1, name="cow")
    other.save(tmp_path / "b.pt")
    Detector(SpatialEncoder(3, 8), (24, 32), threshold=0.1).save(tmp_path / "deeper.pt")
    for copied in ("b.pt", "deeper.pt"):  # of the same shape, and of another network's
        (tmp_path / "a.pt").write_bytes((tmp_path / copied).read_bytes())
        with pytest.raises(InputError, match="'.*a.json' was written with .*different runs"):
            Detector.load(tmp_path / "a.pt")
    (tmp_path / "a.pt").write_bytes((tmp_path / "b.pt").read_bytes())
    meta_file = tmp_path / "a.json"
    meta = json.loads(meta_file.read_text())
    meta["weights_sha256"] = "not a digest"
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(InputError, match="'weights_sha256'"):
        Detector.load(tmp_path / "a.pt")
    del meta["weights_sha256"]  # as written before 2026-12-24: nothing to check
    meta_file.write_text(json.dumps(meta))
    assert Detector.load(tmp_path / "a.pt").name == "cube"
    # a loaded detector saved with new weights names the new weights, not its old digest
    loaded = Detector.load(tmp_path / "b.pt")
    with torch.no_grad():
        loaded.model.head.bias += 1.0
    loaded.save(tmp_path / "c.pt")
    assert Detector.load(tmp_path / "c.pt").threshold == other.threshold


def test_load_missing(tmp_path):
    with pytest.raises(InputError, match="not found"):
        Detector.load(tmp_path / "none.pt")


def test_load_corrupt(detector, tmp_path):
    path = tmp_path / "d.pt"
    detector.save(path)
    path.with_suffix(".json").write_text("{not json")
    with pytest.raises(InputError, match="not a readable lfd-nemo detector"):
        Detector.load(path)


def test_save_unwritable(detector, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match="cannot write detector"):
        detector.save(blocker / "d.pt")


def test_detect_video(detector, synthetic_clip):
    d = detector.detect_video(synthetic_clip.positive)
    assert len(d) == 240
    assert (d.xy[:, 0] <= synthetic_clip.size[0]).all()
