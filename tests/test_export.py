"""`lfd-nemo export` and the ONNX backend: onnxruntime gives what torch gives.

The detectors here are small random networks with a fixed seed (their weights and batch-norm
statistics random, so nothing is an identity); the trained detector of tests/test_reward.py
is compared there. Each export takes ~8-20 s here (torch's dynamo exporter), so the module
exports two detectors once.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest
import torch
from conftest import make_synthetic_frames

from lfd_nemo.cli import main
from lfd_nemo.detector import Detector
from lfd_nemo.errors import InputError
from lfd_nemo.model import SpatialEncoder, z_to_pixels
from lfd_nemo.onnx_backend import OnnxGraph

pytest.importorskip("onnxruntime", reason="the 'onnx' extra (pip install 'lfd-nemo[onnx]')")

SIZE = (48, 64)  # the detectors' input size (height, width)
# (name, extent head, readout, tta, half_blocks): the default kind (extent, local readout),
# the paper's plain soft-argmax with test-time mirroring, and a block at half size
KINDS = [
    ("boxed", True, "local", False, 0),
    ("mirrored", False, "global", True, 0),
    ("halved", True, "local", False, 1),
]


def random_detector(extent: bool, readout: str, tta: bool, name: str, half: int) -> Detector:
    """A depth-2 encoder with random weights and batch-norm statistics (seed 0)."""
    torch.manual_seed(0)
    model = SpatialEncoder(depth=2, channels=8, extent=extent, half_blocks=half)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
        if extent:
            model.extent.weak_level.fill_(0.4)
            model.extent.box_cells.copy_(torch.tensor([6.0, 8.0]))
    det = Detector(model, SIZE, 0.0, readout=readout, name=name, tta=tta, precision="fp32")
    det.threshold = presence_threshold(det)
    return det


def frames(height: int, width: int, n: int = 12) -> np.ndarray:
    """The synthetic clip's moving square (tests/conftest.py) at ``height x width``, every
    other frame darker (so that a random network's confidence varies)."""
    pos, _, _ = make_synthetic_frames(n=n, height=height, width=width, seed=3)
    pos[1::2] = (pos[1::2] * 0.5).astype(np.uint8)
    return pos


def presence_threshold(det: Detector) -> float:
    """A threshold between the confidences of the bright and the dark test frames (at both
    test resolutions), so that some frames are present, some not, and none lies a rounding
    error from the line."""
    conf = np.stack([det.detect(frames(*hw)).confidence for hw in ((96, 128), (75, 100))])
    bright, dark = conf[:, 0::2].astype(np.float64), conf[:, 1::2].astype(np.float64)
    lo, hi = (bright, dark) if bright.mean() < dark.mean() else (dark, bright)
    assert lo.max() + 1e-4 < hi.min(), "test setup: the frames' confidences overlap"
    return float((lo.max() + hi.min()) / 2)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """name -> (torch Detector, its graph exported with the CLI, as an OnnxGraph)."""
    out = {}
    root = tmp_path_factory.mktemp("onnx")
    for name, extent, readout, tta, half in KINDS:
        det = random_detector(extent, readout, tta, name, half)
        det.save(root / f"{name}.pt")
        graph = root / f"{name}.onnx"
        assert main(["-q", "export", str(root / f"{name}.pt"), "-o", str(graph)]) == 0
        det = Detector.load(root / f"{name}.pt")
        det.precision = "fp32"  # the graph is fp32; a bf16 CPU would autocast the torch side
        out[name] = (det, OnnxGraph(graph, threads=1))
    return out


@pytest.mark.parametrize("name", [k[0] for k in KINDS])
@pytest.mark.parametrize("resolution", [(96, 128), (75, 100)])
def test_onnx_detections_equal_torch(exported, name, resolution):
    det, graph = exported[name]
    imgs = frames(*resolution)
    want = det.detect(imgs)
    got = graph.detect(imgs)[name]
    assert np.abs(got.xy - want.xy).max() < 0.5  # px of the given frames
    np.testing.assert_array_equal(got.present, want.present)
    assert 0 < want.present.sum() < len(imgs)  # both decisions occur
    np.testing.assert_allclose(got.confidence, want.confidence, atol=1e-4)
    if want.box is None:
        assert got.box is None
    else:
        assert np.abs(got.box - want.box).max() < 0.5


@pytest.mark.parametrize("name", [k[0] for k in KINDS])
@pytest.mark.parametrize("hw", [SIZE, (72, 40)])
def test_graph_runs_at_any_input_size(exported, name, hw):
    """The graph itself at two network sizes (its grid is built from the runtime shape),
    against a torch Detector of that input size with the same network."""
    det, graph = exported[name]
    at_size = Detector(
        det.model, hw, det.threshold, readout=det.readout, tta=det.tta, precision="fp32"
    )
    imgs = frames(*hw)
    outputs = graph.detectors[name]["outputs"]
    values = graph.session.run(list(outputs.values()), {"frames": imgs})
    got = dict(zip(outputs, values, strict=True))
    logits = at_size._logits(imgs)  # (N, h, w)
    want_xy = z_to_pixels(at_size.readout_z(logits), (hw[1], hw[0]))
    got_xy = z_to_pixels(got["location"], (hw[1], hw[0]))
    assert got["location"].shape == (len(imgs), 2) and got["present"].dtype == bool
    assert np.abs(got_xy - want_xy).max() < 0.5
    np.testing.assert_array_equal(got["present"], at_size.detect(imgs).present)
    if "extent" in got:
        assert got["extent"].shape == (len(imgs), 7, *hw)
        np.testing.assert_array_equal(got["peak"], logits.reshape(len(imgs), -1).argmax(1))


def test_graph_metadata_says_what_it_holds(exported):
    _, graph = exported["boxed"]
    entry = graph.detectors["boxed"]
    assert graph.kind == "detector" and graph.spec is None
    assert entry["input"] == "frames" and entry["input_size"] == list(SIZE)
    assert entry["extent"] and entry["extent_level"] == pytest.approx(0.3)  # min(0.3, 0.4)
    assert entry["extent_size"] == [6.0, 8.0]
    assert [i.name for i in graph.session.get_inputs()] == ["frames"]
    shape = graph.session.get_inputs()[0].shape
    assert isinstance(shape[1], str) and isinstance(shape[2], str) and shape[3] == 3


def test_onnxruntime_threads_follow_omp_num_threads(exported, monkeypatch):
    """As torch's do: a robot that pins OMP_NUM_THREADS=1 beside its other work gets one
    thread, not every core."""
    import onnxruntime as ort

    seen = []
    session = ort.InferenceSession

    def spy(path, options, **kw):
        seen.append(options.intra_op_num_threads)
        return session(path, options, **kw)

    monkeypatch.setattr(ort, "InferenceSession", spy)
    graph = exported["boxed"][1].path
    for value in ("1", "3", "4,2", "", "all", "0", "\u00b2"):  # "²" is a digit to isdigit
        monkeypatch.setenv("OMP_NUM_THREADS", value)
        OnnxGraph(graph)
    OnnxGraph(graph, threads=2)  # an explicit number wins
    assert seen == [1, 3, 4, 0, 0, 0, 0, 2]  # 0: onnxruntime's own default (every core)


def test_empty_batch(exported):
    _, graph = exported["boxed"]
    got = graph.detect(np.zeros((0, 30, 40, 3), np.uint8))["boxed"]
    assert len(got) == 0 and got.box.shape == (0, 4)


# ------------------------------------------------------------------ one-line errors, exit 2


def test_export_says_two_lines_not_the_exporters_log(exported, tmp_path):
    """The exporter's optimiser logs ~30 INFO lines per graph; the CLI shows lfd-nemo's own."""
    import subprocess
    import sys

    det = tmp_path / "d.pt"
    exported["boxed"][0].save(det)
    cmd = [sys.executable, "-m", "lfd_nemo.cli", "export", str(det), "-o", str(tmp_path / "d.onnx")]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 0 and len(lines) == 2, lines
    assert lines[0].startswith("exporting") and lines[1].startswith("wrote"), lines
    cmd[-1] = str(tmp_path / "d2.pt")  # refused: then no "exporting" line before the error
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1 and "must end in .onnx" in lines[0], lines


def test_export_refuses_other_files_and_its_input(exported, tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("hi")
    assert main(["export", str(tmp_path / "notes.txt"), "-o", str(tmp_path / "x.onnx")]) == 2
    assert "give a detector (DET.pt) or a reward spec" in capsys.readouterr().err
    det, _ = exported["boxed"]
    det.save(tmp_path / "d.pt")
    for other in ("d.json", "e.pt", "goal.json"):  # another output: a detector, a spec
        assert main(["export", str(tmp_path / "d.pt"), "-o", str(tmp_path / other)]) == 2
        err = capsys.readouterr().err
        assert "must end in .onnx" in err and err.count("\n") == 1, err
        assert not (tmp_path / "e.pt").exists()
    assert main(["export", str(tmp_path / "d.pt"), "-o", str(tmp_path / "d.onnx.tmp")]) == 2
    assert f"e.g. -o {tmp_path / 'd.onnx'}\n" in capsys.readouterr().err  # not d.onnx.onnx
    assert main(["export", str(tmp_path / "d.pt"), "-o", "."]) == 2  # was a ValueError traceback
    assert "'.' exists and is a folder" in capsys.readouterr().err
    os.link(tmp_path / "d.pt", tmp_path / "alias.onnx")
    assert main(["export", str(tmp_path / "d.pt"), "-o", str(tmp_path / "alias.onnx")]) == 2
    err = capsys.readouterr().err
    assert "is also an input" in err and err.count("\n") == 1


@pytest.mark.parametrize("module", ["onnxscript", "onnx"])
def test_export_without_the_extra_is_one_line(exported, tmp_path, monkeypatch, capsys, module):
    det, _ = exported["boxed"]
    det.save(tmp_path / "d.pt")
    monkeypatch.setitem(sys.modules, module, None)  # import raises ImportError
    assert main(["export", str(tmp_path / "d.pt"), "-o", str(tmp_path / "d.onnx")]) == 2
    err = capsys.readouterr().err
    assert f"needs the '{module}' package" in err and "lfd-nemo[onnx]" in err
    assert not (tmp_path / "d.onnx").exists()


def test_runtime_without_onnxruntime_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    with pytest.raises(InputError, match=r"needs the 'onnxruntime' package: pip install"):
        OnnxGraph(tmp_path / "x.onnx")


def test_bad_graph_files(tmp_path):
    import onnx
    from onnx import TensorProto, helper

    with pytest.raises(InputError, match="not found: write it with 'lfd-nemo export"):
        OnnxGraph(tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"\x00garbage" * 10)
    with pytest.raises(InputError, match="is not a readable ONNX graph"):
        OnnxGraph(tmp_path / "junk.onnx")
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])
    relu = helper.make_graph([helper.make_node("Relu", ["x"], ["y"])], "g", [x], [y])
    other = helper.make_model(relu, opset_imports=[helper.make_opsetid("", 18)], ir_version=9)
    onnx.save(other, tmp_path / "other.onnx")
    with pytest.raises(InputError, match="not one lfd-nemo exported"):
        OnnxGraph(tmp_path / "other.onnx")
    entry = other.metadata_props.add()
    entry.key, entry.value = "lfd_nemo", json.dumps({"schema": "lfd-nemo/onnx/9"})
    onnx.save(other, tmp_path / "future.onnx")
    with pytest.raises(InputError, match="schema must be 'lfd-nemo/onnx/1'"):
        OnnxGraph(tmp_path / "future.onnx")


def test_export_of_a_reward_without_terms_is_one_line(tmp_path, capsys):
    from lfd_nemo.spec import FrameSize, RewardSpec

    RewardSpec("none", FrameSize(64, 48), {}, [], min_std_px=2.0).save(tmp_path / "reward.json")
    assert main(["export", str(tmp_path / "reward.json"), "-o", str(tmp_path / "r.onnx")]) == 2
    assert "has no terms (no relevant object)" in capsys.readouterr().err
