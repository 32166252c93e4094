"""Run exported graphs (`lfd_nemo.export`) with onnxruntime: detections as `Detector` gives.

`OnnxGraph` loads a ``.onnx`` file written by ``lfd-nemo export`` and detects every object
it holds in a batch of frames of any size: the frames are resized to each detector's input
size as `Detector` does (cv2 ``INTER_AREA``), the graph gives the point readout, confidence
and presence, and for a detector with an extent head the object's centre and box are read
from the graph's maps by the same numpy code as the torch backend (`extent_readout.read_extent_at`).
No torch module is imported: a runtime with numpy, cv2 and onnxruntime runs it.

``RewardFunction.from_spec(spec, backend="onnx")`` runs a reward's graph through this.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lfd_nemo.coords import box_to_pixels, z_to_pixels
from lfd_nemo.detections import Detections
from lfd_nemo.errors import InputError
from lfd_nemo.extent_readout import read_extent_at
from lfd_nemo.video import resize_frames

if TYPE_CHECKING:
    from lfd_nemo.spec import RewardSpec

logger = logging.getLogger(__name__)

SCHEMA = "lfd-nemo/onnx/1"  # of the graph's metadata (lfd_nemo.export writes it)
METADATA_KEY = "lfd_nemo"
EXTRA = "pip install 'lfd-nemo[onnx]' (onnx, onnxruntime, onnxscript)"
BATCH = 64  # frames per graph run (the extent maps of a run are held in memory)


def require_runtime() -> Any:
    """The ``onnxruntime`` module.

    Raises:
        InputError: It is not installed, naming what to install.
    """
    try:
        import onnxruntime
    except ImportError:
        raise InputError(f"the ONNX backend needs the 'onnxruntime' package: {EXTRA}") from None
    return onnxruntime


class OnnxGraph:
    """An exported detector or reward graph, ready to run.

    Args:
        path: The ``.onnx`` file.
        threads: onnxruntime's intra-op threads; None: ``$OMP_NUM_THREADS`` where it is a
            positive integer (as torch reads it), else onnxruntime's default (every core).

    Attributes:
        kind: ``"detector"`` or ``"reward"``.
        detectors: Object -> what the export recorded of its detector (input, outputs,
            threshold, readout, extent readout level and size, fingerprint, weights digest).
        spec: The reward spec it was exported from (a reward graph), as a dict, else None.

    Raises:
        InputError: onnxruntime missing, the file missing, unreadable or not an lfd-nemo graph.
    """

    def __init__(self, path: str | Path, threads: int | None = None) -> None:
        ort = require_runtime()
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(
                f"ONNX graph '{self.path}' not found: write it with 'lfd-nemo export DET.pt "
                f"-o {self.path.name}' (or reward.json)"
            )
        options = ort.SessionOptions()
        options.log_severity_level = 3  # errors only: the CLI's output stays one line
        threads = threads if threads is not None else _omp_threads()
        if threads is not None:
            options.intra_op_num_threads = int(threads)
            options.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(
                str(self.path), options, providers=["CPUExecutionProvider"]
            )
            raw = self.session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
        except Exception as err:  # random bytes, a truncated file, an unsupported opset, ...
            raise InputError(
                f"'{self.path}' is not a readable ONNX graph ({type(err).__name__}): export "
                f"it again with 'lfd-nemo export'"
            ) from None
        meta = _parse_metadata(raw, self.path)
        self.kind: str = meta["kind"]
        self.detectors: dict[str, dict[str, Any]] = meta["detectors"]
        self.spec: dict[str, Any] | None = meta.get("spec")
        self._outputs = [o.name for o in self.session.get_outputs()]

    @property
    def objects(self) -> list[str]:
        return list(self.detectors)

    def detect(
        self, frames: np.ndarray, original_size: tuple[int, int] | None = None
    ) -> dict[str, Detections]:
        """Detect every object of the graph in every frame.

        Args:
            frames: ``(N, H, W, 3) uint8`` RGB frames of any size.
            original_size: As `Detector.detect`: ``(width, height)`` of the frames these
                were resized from; None: pixels of the given frames.

        Returns:
            Object -> `Detections` in original pixels, as `Detector.detect` gives them.
        """
        frames = np.asarray(frames)
        if frames.ndim != 4 or frames.shape[3] != 3:
            raise InputError(f"frames must be (N, H, W, 3) uint8 RGB, got shape {frames.shape}")
        if frames.dtype != np.uint8:
            raise InputError(f"frames must be uint8 RGB, got dtype {frames.dtype}")
        size = original_size or (int(frames.shape[2]), int(frames.shape[1]))  # (width, height)
        parts: dict[str, list[Detections]] = {k: [] for k in self.detectors}
        for i in range(0, len(frames), BATCH):
            out = self._run(frames[i : i + BATCH])
            for name, entry in self.detectors.items():
                parts[name].append(_detections(entry, out, size))
        if not len(frames):
            return {k: _empty(entry) for k, entry in self.detectors.items()}
        return {k: _concat(v) for k, v in parts.items()}

    def _run(self, frames: np.ndarray) -> dict[str, np.ndarray]:
        """Graph outputs (name -> array) of one batch; each input resized once."""
        feeds: dict[str, np.ndarray] = {}
        for entry in self.detectors.values():
            if entry["input"] not in feeds:
                sized = resize_frames(frames, tuple(entry["input_size"]))
                feeds[entry["input"]] = np.ascontiguousarray(sized)
        values = self.session.run(self._outputs, feeds)
        return dict(zip(self._outputs, values, strict=True))


def _detections(
    entry: dict[str, Any], out: dict[str, np.ndarray], size: tuple[int, int]
) -> Detections:
    """One object's `Detections` from a batch's graph outputs."""
    names = entry["outputs"]
    confidence = out[names["confidence"]].astype(np.float32)
    box = None
    if entry["extent"]:  # centre and box from the head's maps, as Detector.detect
        extent_size = entry["extent_size"]
        z, box_z, _ = read_extent_at(
            out[names["peak"]],
            out[names["extent"]],
            float(entry["extent_level"]),
            None if extent_size is None else tuple(extent_size),
        )
        box = box_to_pixels(box_z, size)
    else:
        z = out[names["location"]].astype(np.float64)
    return Detections(
        xy=z_to_pixels(z, size),
        confidence=confidence,
        # the graph's `present` compares in float32; this is Detector's float64 comparison
        present=confidence >= float(entry["threshold"]),
        box=box,
    )


def _empty(entry: dict[str, Any]) -> Detections:
    box = np.zeros((0, 4)) if entry["extent"] else None
    return Detections(np.zeros((0, 2)), np.zeros(0, np.float32), np.zeros(0, bool), box)


def _concat(parts: list[Detections]) -> Detections:
    boxes = [p.box for p in parts]
    return Detections(
        xy=np.concatenate([p.xy for p in parts]),
        confidence=np.concatenate([p.confidence for p in parts]),
        present=np.concatenate([p.present for p in parts]),
        box=None if boxes[0] is None else np.concatenate(boxes),
    )


def _parse_metadata(raw: str | None, path: Path) -> dict[str, Any]:
    """The graph's lfd-nemo metadata, checked.

    Raises:
        InputError: Missing (a graph from elsewhere), another schema, or malformed.
    """
    fix = "export it with 'lfd-nemo export'"
    if raw is None:
        raise InputError(f"'{path}' is an ONNX graph but not one lfd-nemo exported: {fix}")
    try:
        meta = json.loads(raw)
    except (ValueError, RecursionError):
        raise InputError(f"'{path}': its lfd-nemo metadata is not JSON: {fix}") from None
    if not isinstance(meta, dict) or meta.get("schema") != SCHEMA:
        got = meta.get("schema") if isinstance(meta, dict) else type(meta).__name__
        raise InputError(f"'{path}': metadata schema must be '{SCHEMA}', got {got!r}: {fix}")
    detectors = meta.get("detectors")
    keys = ("input", "input_size", "outputs", "threshold", "extent")
    if (
        meta.get("kind") not in ("detector", "reward")
        or not isinstance(detectors, dict)
        or not detectors
        or not all(isinstance(e, dict) and all(k in e for k in keys) for e in detectors.values())
    ):
        raise InputError(f"'{path}': its lfd-nemo metadata lacks the detectors' fields: {fix}")
    return meta


def _omp_threads() -> int | None:
    """``$OMP_NUM_THREADS`` as a positive integer (of a list such as ``4,2``, OpenMP's
    nesting levels, the first), else None."""
    value = os.environ.get("OMP_NUM_THREADS", "").split(",")[0].strip()
    return int(value) if value.isascii() and value.isdecimal() and int(value) > 0 else None


def weights_digest(path: str | Path) -> str:
    """sha256 (hex) of a detector's ``.pt`` file: which weights a graph was exported from."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def load_reward_graph(
    spec_path: str | Path,
    spec: RewardSpec,
    graph: str | Path | None = None,
    threads: int | None = None,
) -> OnnxGraph:
    """The exported graph of a reward spec, checked against it.

    Args:
        spec_path: The reward spec's file (``reward.json``).
        spec: The loaded spec.
        graph: The graph; default `spec_path` with ``.onnx``.
        threads: onnxruntime's intra-op threads (None: ``$OMP_NUM_THREADS``, else its
            default).

    Raises:
        InputError: The graph is missing, lacks a term's detector, or was exported from other
            detectors than the spec names (a fingerprint or the ``.pt`` file's bytes differ).
    """
    p = Path(spec_path)
    gp = Path(graph) if graph is not None else p.with_suffix(".onnx")
    again = f"export it again with 'lfd-nemo export {p} -o {gp}'"
    if not gp.is_file():
        raise InputError(
            f"reward spec '{p}': ONNX graph '{gp}' not found: write it with "
            f"'lfd-nemo export {p} -o {gp}'"
        )
    g = OnnxGraph(gp, threads)
    from lfd_nemo.reward import needed_objects  # reward imports this module lazily

    for name in needed_objects(spec):
        entry = g.detectors.get(name)
        if entry is None:
            raise InputError(f"ONNX graph '{gp}' has no detector of object '{name}': {again}")
        want, have = spec.detector_fingerprints.get(name), entry.get("fingerprint")
        pt = p.parent / spec.detectors[name]
        if (want is not None and have is not None and want != have) or (
            pt.is_file() and entry.get("weights_sha256") not in (None, weights_digest(pt))
        ):
            raise InputError(
                f"ONNX graph '{gp}' was exported from another detector of object "
                f"'{name}' than '{pt}': {again}"
            )
    return g
