"""A trained NEMO detector you can call: frames in, locations in original pixels out.

On disk a detector is two files: ``DET.pt``, the network's ``state_dict`` (loaded with
``weights_only=True``), and ``DET.json``, its metadata (network shape, input size, readout,
presence threshold, training config, losses, seconds, library version, fingerprint, and the
sha256 of the ``.pt`` it belongs with, which `Detector.load` checks).

Centre and box (``extent``, the default since issue 13): a detector trained with an extent
head (`lfd_nemo.extent`) reports the centre of the object's mask around the location map's
peak as its location, and the mask's bounding box as ``box``; without one (older files,
``extent: false``) the location is the map's soft-argmax and ``box`` is None.

Test-time mirroring (``tta``, opt-in): the logits are the mean of the network's logits on the
frame and its three mirror images (left-right, up-down, both), each mirrored back. A detector
trained with ``flip`` knows all four views, so the mean is a less noisy map, and the detector
becomes mirror-equivariant (a mirrored frame gives the mirrored location and the same
confidence, up to float rounding); it costs four network passes per frame. The presence
threshold is calibrated with the readout the detector uses, so it belongs to that setting.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lfd_nemo import __version__
from lfd_nemo.detections import Detections
from lfd_nemo.errors import InputError
from lfd_nemo.extent import read_extent, readout_level, typical_size
from lfd_nemo.fileio import (
    StagedFiles,
    check_readable,
    metadata_path,
    output_error,
    refuse_special_input,
)
from lfd_nemo.model import (
    MAX_CHANNELS,
    MAX_DEPTH,
    MAX_SIZE,
    OUTPUTS,
    SpatialEncoder,
    autocast,
    box_to_pixels,
    local_soft_argmax,
    mirror_mean_maps,
    resolve_precision,
    soft_argmax,
    spatial_softmax,
    to_input,
    z_to_pixels,
)
from lfd_nemo.video import Video, read_video, resize_frames

logger = logging.getLogger(__name__)

SCHEMA = "lfd-nemo/detector/1"
READOUTS = ("local", "global", "argmax")
MIRRORS = ((), (3,), (2,), (2, 3))  # input dims flipped by each test-time view: none, x, y, both


#: Room for a detector's ``.json`` and torch's container around its weights, bytes (the
#: defaults': 80 KB of float32 weights, a 98 KB ``.pt`` and a 10 KB ``.json``).
SAVE_OVERHEAD_BYTES = 64 * 1024


def saved_bytes(depth: int, channels: int, extent: bool, half_blocks: int | None) -> int:
    """About how many bytes `Detector.save` writes for a network of this shape (at most,
    where `half_blocks` is not yet chosen: the stride-2 convolution is counted)."""
    net = SpatialEncoder(
        depth,
        channels,
        extent=extent,
        half_blocks=min(1, depth) if half_blocks is None else half_blocks,
    )
    weights = sum(t.numel() * t.element_size() for t in net.state_dict().values())
    return weights + SAVE_OVERHEAD_BYTES


def _refuse_other_kind(path: Path) -> None:
    """Raise `InputError` when `path` names the other file of a detector (its ``.json``), an
    exported graph (``.onnx``) or a video instead of the ``.pt``: each would read as a broken
    or missing detector, with "retrain it" as the fix."""
    suffix = path.suffix.lower()
    if suffix == ".json" and path.with_suffix(".pt").is_file():
        raise InputError(
            f"'{path}' is a detector's metadata: give its weights, '{path.with_suffix('.pt')}'"
        )
    video = suffix in (".mp4", ".avi", ".mov", ".mkv", ".webm") and path.is_file()
    if video or path.is_dir():  # (a pipe or a device is refused as such, later)
        kind = "a folder" if path.is_dir() else "a video"
        raise InputError(
            f"'{path}' is {kind}, not a detector: give the DET.pt that 'lfd-nemo train' or "
            f"'extract' wrote (`lfd-nemo detect DET.pt VIDEO`: the detector comes first)"
        )
    if suffix == ".onnx":
        raise InputError(
            f"'{path}' is an exported ONNX graph, not a detector: give the DET.pt it was "
            f"exported from (a reward spec runs graphs with 'lfd-nemo reward --backend onnx')"
        )


def _is_state_dict(state: object) -> bool:
    """Whether `state` is a mapping of names to tensors (some network's weights)."""
    return isinstance(state, dict) and all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    )


def _unreadable(path: Path, err: Exception) -> InputError:
    return InputError(
        f"'{path}' is not a readable lfd-nemo detector ({type(err).__name__}): retrain it"
    )


def validate_metadata(meta: Any, path: str | Path) -> None:
    """Check a detector's metadata (``DET.json``) before anything is built from it.

    Only the keys that `Detector.load` uses are checked; other keys may be anything.

    Raises:
        InputError: One line naming the file and the first bad field.
    """

    def bad(field: str, expected: str, got: Any) -> InputError:
        return InputError(
            f"detector metadata '{path}': field '{field}' must be {expected}, got {got!r}: "
            f"retrain the detector"
        )

    def positive_int(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and v >= 1

    if not isinstance(meta, dict):
        raise bad("<top level>", "a JSON object", type(meta).__name__)
    if meta.get("schema") not in (SCHEMA, "lfd-nemo/detector/1"):
        raise bad("schema", f"'{SCHEMA}' (a detector written by lfd-nemo)", meta.get("schema"))
    threshold = meta.get("threshold")
    if (
        isinstance(threshold, bool)
        or not isinstance(threshold, int | float)
        or not np.isfinite(threshold)
    ):
        raise bad("threshold", "a finite number", threshold)
    m = meta.get("model")
    if not isinstance(m, dict):
        raise bad("model", "an object", m)
    for key, most in (("depth", MAX_DEPTH), ("channels", MAX_CHANNELS)):
        if not positive_int(m.get(key)) or m[key] > most:
            raise bad(f"model.{key}", f"an integer from 1 to {most}", m.get(key))
    half = m.get("half_blocks", 0)
    if isinstance(half, bool) or not isinstance(half, int) or not 0 <= half <= m["depth"]:
        raise bad("model.half_blocks", f"an integer from 0 to model.depth ({m['depth']})", half)
    size = m.get("input_size")
    if (
        not isinstance(size, list)
        or len(size) != 2
        or not all(positive_int(v) and v <= MAX_SIZE for v in size)
    ):
        raise bad(
            "model.input_size", f"a list [height, width] of 2 integers from 1 to {MAX_SIZE}", size
        )
    if m.get("readout", "global") not in READOUTS:
        raise bad("model.readout", f"one of {', '.join(READOUTS)}", m.get("readout"))
    radius = m.get("readout_radius", 2)
    if isinstance(radius, bool) or not isinstance(radius, int) or not 0 <= radius <= MAX_SIZE:
        raise bad("model.readout_radius", f"an integer from 0 to {MAX_SIZE}", radius)
    if not isinstance(m.get("tta", False), bool):
        raise bad("model.tta", "true or false", m.get("tta"))
    if not isinstance(m.get("extent", False), bool):
        raise bad("model.extent", "true or false", m.get("extent"))
    name = meta.get("name")
    if name is not None and not isinstance(name, str):
        raise bad("name", "a string or null", name)
    digest = meta.get("weights_sha256")
    hex64 = isinstance(digest, str) and re.fullmatch("[0-9a-f]{64}", digest)
    if digest is not None and not hex64:
        raise bad("weights_sha256", "the sha256 of the .pt file (64 hex digits) or absent", digest)


class Detector:
    """A spatial encoder with its input size, location readout and presence threshold.

    Args:
        model: The trained network.
        input_size: ``(height, width)`` the network runs at; frames are resized to it.
        threshold: Calibrated presence threshold on `Detections.confidence`.
        readout: ``"global"`` (the paper's soft-argmax over the whole map), ``"local"``
            (soft-argmax in a window around the maximum) or ``"argmax"``.
        readout_radius: Window half-size in network cells for ``"local"``.
        name: Object name, if known.
        metadata: JSON-able extra information (config, losses, seconds, fingerprint, ...).
        precision: ``"auto"``, ``"bf16"`` or ``"fp32"`` for inference.
        tta: Average the logits over the frame's four mirror images (see the module doc).
    """

    def __init__(
        self,
        model: SpatialEncoder,
        input_size: tuple[int, int],
        threshold: float = 0.0,
        *,
        readout: str = "global",
        readout_radius: int = 2,
        name: str | None = None,
        metadata: dict[str, Any] | None = None,
        precision: str = "auto",
        tta: bool = False,
    ) -> None:
        if readout not in READOUTS:
            raise ValueError(f"readout must be one of {READOUTS}, got {readout!r}")
        self.model = model.eval().to(memory_format=torch.channels_last)
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.threshold = float(threshold)
        self.readout = readout
        self.readout_radius = int(readout_radius)
        self.name = name
        self.metadata: dict[str, Any] = dict(metadata or {})
        self.precision = resolve_precision(precision)
        self.tta = bool(tta)
        self.batch_size = 256

    # ------------------------------------------------------------------ inference

    def _logits(self, frames: np.ndarray) -> torch.Tensor:
        """``(N, H, W, 3) uint8`` frames -> ``(N, h, w)`` float32 logits at the input size."""
        return self._maps(frames, with_extent=False)[0]

    def _maps(
        self, frames: np.ndarray, with_extent: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(N, H, W, 3) uint8`` frames -> location logits ``(N, h, w)`` float32 and, with
        an extent head and `with_extent`, its outputs ``(N, 7, h, w)`` (else None).

        With ``tta`` both are the means over the frame's mirror images, each mirrored back.
        """
        if frames.ndim != 4 or frames.shape[3] != 3:
            raise InputError(f"frames must be (N, H, W, 3) uint8 RGB, got shape {frames.shape}")
        if frames.dtype != np.uint8:
            raise InputError(f"frames must be uint8 RGB, got dtype {frames.dtype}")
        extent = self.model.extent if with_extent else None
        views = MIRRORS if self.tta else ((),)
        logits: list[torch.Tensor] = []
        outs: list[torch.Tensor] = []
        with torch.inference_mode(), autocast(self.precision):
            for i in range(0, frames.shape[0], self.batch_size):
                chunk = resize_frames(frames[i : i + self.batch_size], self.input_size)
                x = to_input(np.ascontiguousarray(chunk))  # (B, 3, h, w)
                lg, e = mirror_mean_maps(
                    self.model, x, views, extent is not None, channels_last=True, fuse=True
                )
                logits.append(lg)
                if e is not None:
                    outs.append(e)
        if not logits:
            empty = torch.zeros((0, *self.input_size))
            return empty, (torch.zeros((0, OUTPUTS, *self.input_size)) if extent else None)
        return torch.cat(logits), (torch.cat(outs) if extent is not None else None)

    def readout_z(self, logits: torch.Tensor) -> torch.Tensor:
        """``(N, h, w)`` logits -> ``(N, 2)`` normalised locations with this detector's readout."""
        if self.readout == "global":
            return soft_argmax(spatial_softmax(logits))
        radius = 0 if self.readout == "argmax" else self.readout_radius
        return local_soft_argmax(logits, radius)

    def detect(
        self, frames: np.ndarray, original_size: tuple[int, int] | None = None
    ) -> Detections:
        """Detect the object in every frame.

        Args:
            frames: ``(N, H, W, 3) uint8`` RGB frames of any size.
            original_size: ``(width, height)`` of the frames the given ones were resized from
                (e.g. `Video.original_size` of a video read at the network size); results are
                then in those original pixels. None: pixels of the given frames.

        Returns:
            `Detections` in original pixels.
        """
        frames = np.asarray(frames)
        logits, out = self._maps(frames)  # (N, h, w), (N, 7, h, w) or None
        n = logits.shape[0]
        size = original_size or (int(frames.shape[2]), int(frames.shape[1]))  # (width, height)
        box = None
        if out is not None:  # the centre and box of the object (lfd_nemo.extent)
            head = self.model.extent
            z, box_z, _ = read_extent(logits, out, readout_level(head), typical_size(head))
            box = box_to_pixels(box_z, size)
        else:
            z = self.readout_z(logits).numpy().astype(np.float64) if n else np.zeros((0, 2))
        confidence = logits.reshape(n, -1).amax(dim=1).numpy() if n else np.zeros(0)
        confidence = confidence.astype(np.float32)
        return Detections(
            xy=z_to_pixels(z, size),
            confidence=confidence,
            present=confidence >= self.threshold,
            box=box,
        )

    def detect_video(self, video: str | Path | Video) -> Detections:
        """Detect in every frame of a video; decoded once at the network size, cached.

        Args:
            video: A video path (file or frame folder) or a decoded `Video`.

        Returns:
            `Detections` in pixels of the video's original frames.
        """
        if not isinstance(video, Video):
            video = read_video(video, self.input_size)
        return self.detect(video.frames, video.original_size)

    def heatmaps(self, frames: np.ndarray) -> np.ndarray:
        """Spatial-softmax probabilities, ``(N, h, w)`` float32 at the network's input size."""
        return spatial_softmax(self._logits(np.asarray(frames))).numpy().astype(np.float32)

    def masks(self, frames: np.ndarray) -> np.ndarray | None:
        """The extent head's probability that a cell shows the object, ``(N, h, w)`` float32
        in [0, 1] at the network's input size; None without an extent head."""
        _, out = self._maps(np.asarray(frames))
        return None if out is None else torch.sigmoid(out[:, 0]).numpy()

    # ------------------------------------------------------------------ files

    def _full_metadata(self) -> dict[str, Any]:
        meta = dict(self.metadata)
        meta.update(
            schema=SCHEMA,
            name=self.name,
            threshold=self.threshold,
            model={
                "depth": self.model.depth,
                "channels": self.model.channels,
                "half_blocks": self.model.half_blocks,
                "input_size": list(self.input_size),
                "readout": self.readout,
                "readout_radius": self.readout_radius,
                "tta": self.tta,
                "extent": self.model.extent is not None,
            },
        )
        meta.setdefault("version", __version__)
        return meta

    def save(self, path: str | Path) -> None:
        """Write ``DET.pt`` (state_dict) and ``DET.json`` (metadata), each atomically.

        Raises:
            InputError: The output location cannot be written.
        """
        path = Path(path)
        if metadata_path(path) == path:  # DET.json: the metadata would overwrite the weights
            raise InputError(f"detector path '{path}' must not end in .json: use e.g. DET.pt")
        state = {k: v.detach().cpu().contiguous() for k, v in self.model.state_dict().items()}
        buffer = io.BytesIO()  # serialised here: torch's own file writer hides ENOSPC
        torch.save(state, buffer)
        weights = buffer.getvalue()
        # the metadata names its weights, so that `load` refuses a .pt of another run beside it
        full = {**self._full_metadata(), "weights_sha256": hashlib.sha256(weights).hexdigest()}
        meta = json.dumps(full, indent=1, allow_nan=False).encode()
        # Both files or neither: a Ctrl-C between two separate writes would pair new weights
        # with old metadata.
        try:
            with StagedFiles("detector") as stage:
                stage.path(path).write_bytes(weights)
                stage.path(metadata_path(path)).write_bytes(meta)
        except OSError as err:
            raise output_error(path, err, "detector") from None

    @classmethod
    def load(cls, path: str | Path) -> Detector:
        """Read a detector written by `save`.

        Raises:
            InputError: Either file is missing or not a detector.
        """
        path = Path(path)
        _refuse_other_kind(path)
        meta_file = metadata_path(path)
        for f in (path, meta_file):
            refuse_special_input(f, "detector file")
            if not f.is_file():
                raise InputError(f"detector file '{f}' not found: train one with 'lfd-nemo train'")
            check_readable(f, "detector file")
        try:
            meta = json.loads(meta_file.read_text(encoding="utf-8"))
        except (ValueError, OSError, RecursionError) as err:  # RecursionError: nested too deep
            raise InputError(
                f"'{path}' is not a readable lfd-nemo detector: '{meta_file}' is not JSON "
                f"({type(err).__name__}): retrain it"
            ) from None
        validate_metadata(meta, meta_file)
        m = meta["model"]
        weights = path.read_bytes()
        try:
            with warnings.catch_warnings():  # a foreign pickle warns before it fails
                warnings.simplefilter("ignore")
                state = torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True)
        except Exception as err:  # random bytes, empty, a foreign pickle, ...
            raise _unreadable(path, err) from None
        # a readable .pt, but is it this metadata's? (before its shapes: another detector's
        # network may have other ones; files from before 2026-12-24 name no digest)
        digest = meta.get("weights_sha256")
        if digest is not None and hashlib.sha256(weights).hexdigest() != digest:
            raise InputError(
                f"detector '{path}' is not the one '{meta_file}' was written with (the two "
                f"files come from different runs): copy a detector's .pt and .json together, "
                f"or retrain it"
            )
        try:
            model = SpatialEncoder(
                depth=int(m["depth"]),
                channels=int(m["channels"]),
                extent=bool(m.get("extent", False)),  # files from before issue 13 have none
                half_blocks=int(m.get("half_blocks", 0)),  # files before 2026-12-24: none
            )
            model.load_state_dict(state)
        except Exception as err:  # other shapes, a state_dict of something else, ...
            if isinstance(err, RuntimeError) and _is_state_dict(state):  # the .json's shape
                shape = ", ".join(
                    f"{k} {m[k]!r}"
                    for k in ("depth", "channels", "extent", "half_blocks")
                    if k in m
                )
                raise InputError(
                    f"detector '{path}': its weights are not of the network '{meta_file}' "
                    f"describes ('model': {shape or 'none'}): copy a detector's .pt and .json "
                    f"together, or retrain it"
                ) from None
            raise _unreadable(path, err) from None
        bad = next(
            (k for k, v in state.items() if v.is_floating_point() and not v.isfinite().all()), None
        )
        if bad is not None:  # NaN detections, an export that cannot write its graph
            raise InputError(
                f"detector '{path}' has weights that are not finite numbers ({bad}): retrain it"
            )
        return cls(
            model,
            tuple(m["input_size"]),
            float(meta["threshold"]),
            readout=m.get("readout", "global"),
            readout_radius=int(m.get("readout_radius", 2)),
            name=meta.get("name"),
            metadata=meta,
            tta=bool(m.get("tta", False)),  # files from before tta: plain readout
        )
