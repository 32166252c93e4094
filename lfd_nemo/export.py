"""Detectors and rewards as ONNX graphs, for runtimes without PyTorch (onnxruntime).

``lfd-nemo export DET.pt -o det.onnx`` writes one detector's graph; ``lfd-nemo export
reward.json -o reward.onnx`` one graph that runs every detector the reward needs.
`lfd_nemo.onnx_backend` runs them (``RewardFunction.from_spec(..., backend="onnx")``).

What a graph holds, per detector: the network, the test-time mirror views when the detector
uses ``tta``, its point readout (soft-argmax, local soft-argmax or argmax) on a cell grid
built from the runtime height and width, the confidence and the presence decision. What it
does not hold: the resize to the network's input size (cv2 ``INTER_AREA``, done by the
caller exactly as `Detector` does it) and the extent readout's connected parts (numpy and
cv2 in `lfd_nemo.extent_readout`, shared by both backends), so boxes never come out of the
graph, only the maps they are read from.

Inputs and outputs (``N`` frames, ``h x w`` any size, normally the network's input size):

- ``frames`` (one detector) or ``frames_<h>x<w>`` (a reward: one input per input size its
  detectors use): ``(N, h, w, 3) uint8`` RGB.
- ``<object>/location``: ``(N, 2) float32`` the map's point readout ``z = (u, v)`` in
  ``[-1, 1]``, pixel-centre aligned (`lfd_nemo.coords`); pixels of a ``W x H`` frame are
  ``x = (u + 1) / 2 W - 0.5``. A detector without an extent head reports exactly this.
- ``<object>/confidence``: ``(N,) float32`` the maximum logit; ``<object>/present``:
  ``(N,) bool``, ``confidence >= threshold``.
- with an extent head: ``<object>/peak`` ``(N,) int64`` the strongest cell (``row * w +
  col``) and ``<object>/extent`` ``(N, 7, h, w) float32`` the head's maps, from which the
  object's centre (its reported location) and box are read.

A one-detector graph names its outputs without the ``<object>/`` prefix. The graph's
metadata (``metadata_props["lfd_nemo"]``, JSON) says what each input and output is.

Exporter: torch's dynamo exporter (``torch.onnx.export(..., dynamo=True)``, the default in
torch 2.13; it needs ``onnxscript``) at opset 18 (`OPSET`), with the batch, height and width
dynamic (`torch.export.Dim`): ``torch.export`` keeps ``h`` and ``w`` symbolic, so the
soft-argmax grid (``arange(w)``) is computed from the runtime shape. The TorchScript
exporter (``dynamo=False``) is deprecated in torch 2.13. Two lines of `lfd_nemo.model`
are written for the exporter: ``flat - row * w`` instead of ``flat % w`` (it has no remainder
by a dynamic ``w``) and `unmirror`'s sign flip as a product, not an in-place negation.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from lfd_nemo import __version__
from lfd_nemo.detector import MIRRORS, Detector, metadata_path
from lfd_nemo.errors import InputError
from lfd_nemo.extent import readout_level, typical_size
from lfd_nemo.fileio import check_output, refuse_special, write_bytes_atomic
from lfd_nemo.model import local_soft_argmax, mirror_mean_maps, soft_argmax, spatial_softmax
from lfd_nemo.onnx_backend import EXTRA, METADATA_KEY, SCHEMA, weights_digest
from lfd_nemo.reward import RewardFunction

logger = logging.getLogger(__name__)

# torch 2.13's dynamo exporter defaults to opset 20; 18 is asked for because every op here
# exists there and older runtimes (onnxruntime 1.14 and later) run it
OPSET = 18


def require_exporter() -> None:
    """Check that the exporter's packages are installed.

    Raises:
        InputError: ``onnx`` or ``onnxscript`` is missing, naming what to install.
    """
    for module in ("onnx", "onnxscript"):
        try:
            __import__(module)
        except ImportError:
            raise InputError(f"exporting to ONNX needs the '{module}' package: {EXTRA}") from None


class DetectorGraph(nn.Module):
    """One detector from uint8 frames at its input size to its readout (module docstring).

    Args:
        detector: The detector; its network is used as it is (fp32, eval mode).
    """

    def __init__(self, detector: Detector) -> None:
        super().__init__()
        self.model = detector.model.float().eval()
        self.readout = detector.readout
        self.radius = 0 if detector.readout == "argmax" else detector.readout_radius
        self.views = MIRRORS if detector.tta else ((),)
        self.threshold = float(detector.threshold)

    def maps(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(N, h, w, 3) uint8`` -> logits ``(N, h, w)`` and extent maps ``(N, 7, h, w)``
        (None without a head): `model.mirror_mean_maps`, as `Detector` reads them."""
        x = frames.permute(0, 3, 1, 2)  # (N, 3, h, w)
        return mirror_mean_maps(self.model, x, self.views, self.model.extent is not None)

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """``(N, h, w, 3) uint8`` -> ``(location, confidence, present[, peak, extent])``."""
        logits, extent = self.maps(frames)
        if self.readout == "global":
            z = soft_argmax(spatial_softmax(logits))  # (N, 2), grid from the runtime h, w
        else:
            z = local_soft_argmax(logits, self.radius)
        flat = logits.flatten(1)  # (N, h * w)
        confidence = flat.amax(dim=1)
        present = confidence >= self.threshold
        if extent is None:
            return z, confidence, present
        return z, confidence, present, flat.argmax(dim=1), extent


class RewardGraph(nn.Module):
    """Every detector of a reward in one graph: one frames input per input size."""

    def __init__(self, detectors: Mapping[str, Detector]) -> None:
        super().__init__()
        self.names = list(detectors)
        self.graphs = nn.ModuleList(DetectorGraph(d) for d in detectors.values())
        self.inputs = sorted({d.input_size for d in detectors.values()})
        self.slot = [self.inputs.index(d.input_size) for d in detectors.values()]

    def forward(self, *frames: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out: list[torch.Tensor] = []
        for graph, slot in zip(self.graphs, self.slot, strict=True):
            out.extend(graph(frames[slot]))
        return tuple(out)


def output_names(detector: Detector) -> list[str]:
    """The graph outputs of one detector, in `DetectorGraph.forward`'s order."""
    names = ["location", "confidence", "present"]
    return names + (["peak", "extent"] if detector.model.extent is not None else [])


def input_name(size: tuple[int, int]) -> str:
    """A reward graph's frames input for the detectors of input size ``(h, w)``."""
    return f"frames_{size[0]}x{size[1]}"


def detector_entry(detector: Detector, path: Path, frames: str, prefix: str) -> dict[str, Any]:
    """What the runtime needs to know of one detector in a graph (JSON-able)."""
    head = detector.model.extent
    return {
        "name": detector.name,
        "input": frames,
        "input_size": list(detector.input_size),
        "outputs": {k: prefix + k for k in output_names(detector)},
        "threshold": detector.threshold,
        "readout": detector.readout,
        "readout_radius": detector.readout_radius,
        "tta": detector.tta,
        "extent": head is not None,
        "extent_level": None if head is None else readout_level(head),
        "extent_size": None if head is None else typical_size(head),
        "fingerprint": detector.metadata.get("fingerprint"),
        "weights_sha256": weights_digest(path),
    }


@dataclass(frozen=True)
class Exported:
    """What `export` wrote.

    Attributes:
        path: The ``.onnx`` file.
        kind: ``"detector"`` or ``"reward"``.
        objects: The objects whose detectors the graph holds, in its outputs' order.
    """

    path: Path
    kind: str
    objects: list[str]


def export(source: str | Path, output: str | Path) -> Exported:
    """Export a detector (``DET.pt``) or a reward spec (``reward.json``) to an ONNX file.

    Raises:
        InputError: An unknown kind of source, a bad detector or spec, the exporter's
            packages missing, or an output that would overwrite an input.
    """
    source, output = Path(source), Path(output)
    refuse_special(output, "ONNX graph")  # a folder such as '.': said as such
    if output.suffix.lower() != ".onnx":  # a .pt or .json there would be another output
        double = output.stem.lower().endswith(".onnx")  # x.onnx.tmp -> x.onnx, not x.onnx.onnx
        fixed = output.with_name(output.stem) if double else output.with_suffix(".onnx")
        example = f": e.g. -o {fixed}" if output.stem else ""
        raise InputError(
            f"ONNX output '{output}' must end in .onnx (a graph written over a detector or a "
            f"spec would break what reads them){example}"
        )
    if source.suffix == ".pt":
        return export_detector(source, output)
    if source.suffix == ".json":
        return export_reward(source, output)
    raise InputError(
        f"cannot export '{source}': give a detector (DET.pt) or a reward spec (reward.json)"
    )


def _say_exporting(source: Path, detectors: int) -> None:
    """The progress line, once the inputs and the output are known to be good."""
    logger.info("exporting %s to ONNX (%d detector(s), a few seconds each)", source, detectors)


def export_detector(path: str | Path, output: str | Path) -> Exported:
    """Write ``output``: the graph of the detector ``path`` (inputs ``frames``)."""
    path, output = Path(path), Path(output)
    require_exporter()
    det = Detector.load(path)
    check_output(output, inputs=[path, metadata_path(path)], what="ONNX graph")
    _say_exporting(path, 1)
    name = det.name or path.stem
    meta = {"kind": "detector", "detectors": {name: detector_entry(det, path, "frames", "")}}
    graph = DetectorGraph(det)
    _write(graph, ["frames"], [det.input_size], output_names(det), meta, output)
    return Exported(output, "detector", [name])


def export_reward(spec_path: str | Path, output: str | Path) -> Exported:
    """Write ``output``: one graph with every detector that the reward spec needs."""
    spec_path, output = Path(spec_path), Path(output)
    require_exporter()
    rf = RewardFunction.from_spec(spec_path)
    if not rf.objects:
        raise InputError(
            f"reward spec '{spec_path}' has no terms (no relevant object): there is no "
            f"detector to export"
        )
    paths = {k: spec_path.parent / rel for k, rel in rf.spec.detectors.items()}
    inputs = [spec_path, *paths.values(), *(metadata_path(p) for p in paths.values())]
    check_output(output, inputs=inputs, what="ONNX graph")
    _say_exporting(spec_path, len(rf.detectors))
    graph = RewardGraph(rf.detectors)
    entries = {
        k: detector_entry(det, paths[k], input_name(det.input_size), f"{k}/")
        for k, det in rf.detectors.items()
    }
    outputs = [f"{k}/{o}" for k, det in rf.detectors.items() for o in output_names(det)]
    meta = {"kind": "reward", "detectors": entries, "spec": rf.spec.to_dict()}
    names = [input_name(s) for s in graph.inputs]
    _write(graph, names, graph.inputs, outputs, meta, output)
    return Exported(output, "reward", list(rf.detectors))


def _write(
    graph: nn.Module,
    inputs: list[str],
    sizes: list[tuple[int, int]],
    outputs: list[str],
    meta: dict[str, Any],
    output: Path,
) -> None:
    """Export `graph` with dynamic batch, height and width and write it atomically."""
    import onnx

    examples = tuple(torch.zeros((2, h, w, 3), dtype=torch.uint8) for h, w in sizes)
    batch = torch.export.Dim("batch")
    dynamic = {
        name: {0: batch, 1: torch.export.Dim(f"height_{i}"), 2: torch.export.Dim(f"width_{i}")}
        for i, name in enumerate(inputs)
    }
    shapes: tuple[Any, ...] = tuple(dynamic[name] for name in inputs)
    if isinstance(graph, RewardGraph):  # forward(*frames): the varargs are one tuple input
        shapes = (shapes,)
    with _quiet(), torch.no_grad():
        program = torch.onnx.export(
            graph,
            examples,
            dynamo=True,
            opset_version=OPSET,
            input_names=inputs,
            output_names=outputs,
            dynamic_shapes=shapes,
            verbose=False,
        )
    model = program.model_proto
    meta = {"schema": SCHEMA, "version": __version__, "opset": OPSET, **meta}
    entry = model.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(meta, allow_nan=False)
    onnx.checker.check_model(model)
    data = model.SerializeToString()
    write_bytes_atomic(output, lambda fh: fh.write(data), "ONNX graph")
    logger.debug("exported %s (%d bytes, opset %d)", output, len(data), OPSET)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """The exporter prints its steps and warns about torch internals (torchvision's ops not
    registered, deprecations): keep the CLI's output to its own lines."""
    torch_log = logging.getLogger("torch.onnx")
    level = torch_log.level
    torch_log.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        torch_log.setLevel(level)
