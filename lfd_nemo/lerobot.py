"""LeRobot datasets in: list a dataset's episodes and decode one camera's frames per episode.

A LeRobot dataset is a folder with ``meta/info.json``. Two layouts are read, without the
``lerobot`` package (pyarrow for parquet, PyAV for video; the ``lerobot`` extra):

- **v3.0** (``codebase_version: v3.0``): many episodes per file. ``meta/episodes/chunk-*/
  file-*.parquet`` gives each episode's ``length``, ``dataset_from_index`` and, per camera,
  ``videos/<camera>/chunk_index``, ``file_index``, ``from_timestamp`` and ``to_timestamp``
  inside the file that ``info["video_path"]`` names.
- **v2.1** (``codebase_version: v2.1``): one video per episode and camera;
  ``meta/episodes.jsonl`` gives each episode's ``length``; ``info["video_path"]`` is formatted
  with ``episode_chunk = episode_index // chunks_size``.

Frame ``i`` of an episode is the video frame at ``from_timestamp + i / fps`` (LeRobot's own
rule). LeRobot encodes AV1 by default, which OpenCV's pip wheels open and return no frames
for; PyAV's wheels decode it (dav1d). A stream that cannot be decoded is an `InputError`,
never an empty demonstration.
"""

from __future__ import annotations

import json
import logging
import math
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lfd_nemo.errors import InputError
from lfd_nemo.fileio import refuse_special_input

logger = logging.getLogger(__name__)

INFO_PATH = "meta/info.json"
EPISODES_DIR = "meta/episodes"  # v3.0
LEGACY_EPISODES_PATH = "meta/episodes.jsonl"  # v2.1
VERSIONS = ("v2.1", "v3.0")
INSTALL_HINT = "pip install 'lfd-nemo[lerobot]' (PyAV and pyarrow)"


def _import_av() -> Any:
    try:
        import av
    except ImportError:
        raise InputError(f"reading LeRobot dataset videos needs PyAV: {INSTALL_HINT}") from None
    return av


@dataclass(frozen=True)
class Episode:
    """Where one episode's frames of one camera are.

    Attributes:
        index: ``episode_index``.
        length: Frames in the episode.
        dataset_from_index: Global ``index`` of the episode's frame 0.
        video: The video file holding the episode (absolute path).
        from_timestamp: Seconds into `video` of the episode's frame 0.
        to_timestamp: Seconds into `video` where the episode ends (exclusive).
    """

    index: int  # episode_index
    length: int  # frames
    dataset_from_index: int  # global index of frame 0
    video: Path  # the file with this episode's frames of the camera
    from_timestamp: float  # s, frame 0 in `video`
    to_timestamp: float  # s, end (exclusive) in `video`


@dataclass(frozen=True)
class LeRobotDataset:
    """A local LeRobot dataset's metadata (v2.1 or v3.0).

    Attributes:
        root: The dataset folder (holds ``meta/info.json``).
        version: ``"v2.1"`` or ``"v3.0"``.
        fps: Frames per second of every episode.
        info: ``meta/info.json`` as read.
        cameras: Feature keys of dtype ``video`` (e.g. ``observation.images.top``).
    """

    root: Path
    version: str
    fps: float
    info: dict[str, Any]
    cameras: list[str]

    @classmethod
    def open(cls, root: str | Path) -> LeRobotDataset:
        """Read ``meta/info.json``.

        Raises:
            InputError: Not a LeRobot dataset, an unsupported version, or a malformed info.
        """
        r = Path(root)
        info_path = r / INFO_PATH
        refuse_special_input(info_path, f"LeRobot dataset '{r}': {INFO_PATH}")
        if not info_path.is_file():
            raise InputError(
                f"'{r}' is not a LeRobot dataset ({INFO_PATH} not found): point to the dataset "
                f"root, the folder that holds meta/"
            )
        try:
            info = json.loads(info_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
            raise InputError(f"LeRobot dataset '{r}': {INFO_PATH} cannot be read: {err}") from None
        if not isinstance(info, dict):
            raise InputError(f"LeRobot dataset '{r}': {INFO_PATH} is not a JSON object")
        version = str(info.get("codebase_version", ""))
        if version not in VERSIONS:
            raise InputError(
                f"LeRobot dataset '{r}' has codebase_version {version!r}: this version reads "
                f"{' and '.join(VERSIONS)} (convert older datasets with LeRobot's scripts)"
            )
        features = info.get("features")
        fps = info.get("fps")
        rate = isinstance(fps, int | float) and not isinstance(fps, bool)
        if not isinstance(features, dict) or not (rate and math.isfinite(fps) and fps > 0):
            raise InputError(
                f"LeRobot dataset '{r}': {INFO_PATH} needs 'features' (a mapping) and 'fps' "
                f"(a finite number > 0)"
            )
        if not isinstance(info.get("video_path"), str):
            raise InputError(f"LeRobot dataset '{r}' has no videos ('video_path' is not set)")
        cameras = [
            k for k, f in features.items() if isinstance(f, dict) and f.get("dtype") == "video"
        ]
        return cls(root=r.resolve(), version=version, fps=float(fps), info=info, cameras=cameras)

    def check_camera(self, camera: str) -> None:
        """Raise `InputError` unless `camera` is one of `cameras`."""
        if camera not in self.cameras:
            raise InputError(
                f"LeRobot dataset '{self.root}' has no video camera '{camera}': its cameras are "
                f"{', '.join(self.cameras) or 'none'}"
            )

    def frame_size(self, camera: str) -> tuple[int, int] | None:
        """``(width, height)`` of a camera from ``info.json``'s feature shape, if recorded."""
        ft = self.info["features"][camera]
        names, shape = ft.get("names"), ft.get("shape")
        if isinstance(names, list) and isinstance(shape, list) and len(shape) == 3:
            dims = dict(zip(names, shape, strict=False))
            if "height" in dims and "width" in dims:
                return int(dims["width"]), int(dims["height"])
        return None

    def episodes(self, camera: str, indices: Sequence[int] | None = None) -> list[Episode]:
        """The episodes of one camera, in `indices` order (default: every episode, sorted).

        Raises:
            InputError: Unknown camera, an index the dataset does not have, malformed
                episode metadata, a missing video file.
        """
        self.check_camera(camera)
        rows = self._v30_rows(camera) if self.version == "v3.0" else self._v21_rows(camera)
        self._check_rows(rows)
        by_index = {ep.index: ep for ep in rows}
        if indices is None:
            chosen = [by_index[i] for i in sorted(by_index)]
        else:
            missing = [i for i in indices if i not in by_index]
            if missing:
                raise InputError(
                    f"LeRobot dataset '{self.root}' has no episode {missing[0]} (it has "
                    f"{len(by_index)} episodes, {min(by_index, default=0)}-"
                    f"{max(by_index, default=0)}): fix 'episodes'"
                )
            chosen = [by_index[int(i)] for i in indices]
        for ep in chosen:
            if not ep.video.is_file():
                raise InputError(
                    f"LeRobot dataset '{self.root}': video '{ep.video}' of episode {ep.index} "
                    f"not found: is the dataset complete?"
                )
        return chosen

    def _check_rows(self, rows: list[Episode]) -> None:
        """Raise `InputError` for episode metadata that would lose or invent frames: an
        episode index below 0 or listed twice (one of the two would be dropped), a length
        below 1 (nothing to decode), a time span that is not finite."""
        seen: set[int] = set()
        for ep in rows:
            problem = None
            if ep.index < 0 or ep.index in seen:
                problem = "is listed twice" if ep.index in seen else "has a negative index"
            elif ep.length < 1:
                problem = f"has length {ep.length}"
            elif not (math.isfinite(ep.from_timestamp) and math.isfinite(ep.to_timestamp)):
                problem = "has a timestamp that is not a finite number"
            if problem is not None:
                raise InputError(
                    f"LeRobot dataset '{self.root}': episode {ep.index} {problem} in its "
                    f"episode metadata: fix or regenerate the dataset's meta/ folder"
                )
            seen.add(ep.index)

    def probe(
        self, camera: str, indices: Sequence[int] | None = None
    ) -> tuple[tuple[int, int], Path]:
        """Check camera and episodes and decode frame 0 of the first episode in each video file.

        Returns:
            ``((width, height), video)``: the frame size and the first episode's file.

        Raises:
            InputError: See `episodes`; no episodes; a stream that cannot be decoded.
        """
        episodes = self.episodes(camera, indices)
        if not episodes:
            raise InputError(f"LeRobot dataset '{self.root}' has no episodes")
        seen: set[Path] = set()
        size: tuple[int, int] | None = None
        for ep in episodes:
            if ep.video in seen:
                continue
            seen.add(ep.video)
            f = first_frame(ep, self.fps, what=f"LeRobot dataset '{self.root}'")
            size = size or (int(f.shape[1]), int(f.shape[0]))
        assert size is not None
        return size, episodes[0].video

    def _video_path(self, camera: str, **fields: int) -> Path:
        try:
            rel = self.info["video_path"].format(video_key=camera, **fields)
        except (KeyError, IndexError, ValueError) as err:
            raise InputError(
                f"LeRobot dataset '{self.root}': 'video_path' template "
                f"{self.info['video_path']!r} cannot be filled ({err}) for {self.version}"
            ) from None
        return self.root / rel

    def _v30_rows(self, camera: str) -> list[Episode]:
        try:
            import pyarrow.parquet as pq
        except ImportError:
            raise InputError(f"reading LeRobot datasets needs pyarrow: {INSTALL_HINT}") from None
        files = sorted((self.root / EPISODES_DIR).glob("chunk-*/file-*.parquet"))
        if not files:
            raise InputError(
                f"LeRobot dataset '{self.root}' (v3.0) has no {EPISODES_DIR}/chunk-*/file-*.parquet"
            )
        v = f"videos/{camera}/"
        cols = ["episode_index", "length", "dataset_from_index"]
        cols += [v + k for k in ("chunk_index", "file_index", "from_timestamp", "to_timestamp")]
        out = []
        for f in files:
            refuse_special_input(f, f"LeRobot dataset '{self.root}': episode metadata")
            try:
                table = pq.read_table(f, columns=cols)
            except Exception as err:  # noqa: BLE001 - pyarrow raises many kinds; name the file
                # its first line: pyarrow goes on with the whole schema
                reason = (str(err).strip().splitlines() or [type(err).__name__])[0]
                raise InputError(
                    f"LeRobot dataset '{self.root}': '{f}' cannot be read as episode metadata "
                    f"with columns {', '.join(cols)}: {reason}"
                ) from None
            d = table.to_pydict()
            for i in range(table.num_rows):
                out.append(
                    Episode(
                        index=int(d["episode_index"][i]),
                        length=int(d["length"][i]),
                        dataset_from_index=int(d["dataset_from_index"][i]),
                        video=self._video_path(
                            camera,
                            chunk_index=int(d[v + "chunk_index"][i]),
                            file_index=int(d[v + "file_index"][i]),
                        ),
                        from_timestamp=float(d[v + "from_timestamp"][i]),
                        to_timestamp=float(d[v + "to_timestamp"][i]),
                    )
                )
        return out

    def _v21_rows(self, camera: str) -> list[Episode]:
        path = self.root / LEGACY_EPISODES_PATH
        refuse_special_input(path, f"LeRobot dataset '{self.root}': {LEGACY_EPISODES_PATH}")
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except OSError as err:
            raise InputError(
                f"LeRobot dataset '{self.root}' (v2.1): {LEGACY_EPISODES_PATH} cannot be read: "
                f"{err.strerror or err}"
            ) from None
        chunks = int(self.info.get("chunks_size", 1000))
        raw = []
        for n, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                raw.append((int(rec["episode_index"]), int(rec["length"])))
            except (json.JSONDecodeError, KeyError, TypeError, ValueError, RecursionError):
                raise InputError(
                    f"LeRobot dataset '{self.root}': {LEGACY_EPISODES_PATH} line {n} needs "
                    f"'episode_index' and 'length'"
                ) from None
        out, start = [], 0
        for index, length in sorted(raw):  # global indices run over episodes in order
            video = self._video_path(camera, episode_chunk=index // chunks, episode_index=index)
            out.append(Episode(index, length, start, video, 0.0, length / self.fps))
            start += length
        return out


def _frame_time(frame: Any, stream: Any) -> float:
    if frame.pts is None:
        return float(frame.time or 0.0)
    return float(frame.pts * stream.time_base)


def _decode_from(
    video: Path, start_s: float, end_s: float, fps: float, what: str
) -> Iterator[tuple[float, np.ndarray]]:
    """``(time s, (H, W, 3) uint8 RGB)`` of every frame with ``start_s <= time < end_s``.

    Seeks to the keyframe before `start_s` and decodes forward (PyAV cannot seek exactly).
    Frame ``k`` must be ``k / fps`` after the first (`_check_rate`): a video of another rate
    than ``meta/info.json``'s ``fps`` (or with frames missing) is an `InputError`, since
    frame ``i`` is found at ``from_timestamp + i / fps`` and every episode would be read
    shifted.
    """
    av = _import_av()
    try:
        container = av.open(str(video))
    except av.error.FFmpegError as err:
        raise InputError(f"{what}: video '{video}' cannot be opened: {err}") from None
    try:
        if not container.streams.video:
            raise InputError(f"{what}: '{video}' has no video stream")
        stream = container.streams.video[0]
        codec = stream.codec_context.name if stream.codec_context is not None else "?"
        try:
            if start_s > 0:
                container.seek(
                    int(start_s / stream.time_base), stream=stream, backward=True, any_frame=False
                )
            first, k = None, 0  # the first frame's time; frames yielded so far
            for frame in container.decode(stream):
                t = _frame_time(frame, stream)
                if t < start_s:
                    continue
                if t >= end_s:
                    return
                first = t if first is None else first
                _check_rate(t, first, k, fps, video, what)
                k += 1
                yield t, frame.to_ndarray(format="rgb24")
        except av.error.FFmpegError as err:
            raise InputError(
                f"{what}: the {codec} stream of '{video}' cannot be decoded ({err}): this PyAV "
                f"build has no decoder for it; install a PyAV wheel with one (pip install -U av)"
            ) from None
    finally:
        container.close()


def _check_rate(t: float, first: float, k: int, fps: float, video: Path, what: str) -> None:
    """Raise `InputError` unless frame `k` after the one at `first` s is at ``first + k /
    fps`` (within a quarter frame: timestamps' rounding does not add up, a wrong rate does,
    25 against 30 frames/s after two frames)."""
    expected = first + k / fps
    if abs(t - expected) > 0.25 / fps:
        raise InputError(
            f"{what}: the frames of '{video}' are not {1 / fps:.4f} s apart as {INFO_PATH}'s "
            f"fps {fps:g} says (frame {k} after the one at {first:.3f} s is at {t:.3f} s, not "
            f"{expected:.3f} s): the dataset's video and metadata disagree"
        )


def _window(ep: Episode, fps: float) -> tuple[float, float]:
    """Decode window of an episode, seconds into its file: frames ``from + i / fps`` for
    ``0 <= i < length`` (LeRobot's rule), with half a frame of slack for rounding."""
    half = 0.5 / fps
    return ep.from_timestamp - half, ep.from_timestamp + ep.length / fps - half


def iter_episode(
    ep: Episode, fps: float, chunk: int = 32, what: str = "LeRobot episode"
) -> Iterator[np.ndarray]:
    """Stream an episode's frames in chunks (memory bounded by `chunk`, not the episode).

    Yields:
        ``(K, H, W, 3) uint8`` RGB, ``1 <= K <= chunk``; ``ep.length`` frames in all.

    Raises:
        InputError: The stream cannot be decoded, or holds fewer frames than ``ep.length``.
    """
    start, end = _window(ep, fps)
    buf: list[np.ndarray] = []
    n = 0
    for _, f in _decode_from(ep.video, start, end, fps, what):
        buf.append(f)
        n += 1
        if len(buf) == chunk or n == ep.length:
            yield np.stack(buf)
            buf = []
        if n == ep.length:
            break
    if n < ep.length:
        raise _short(ep, n, what)


def _short(ep: Episode, n: int, what: str) -> InputError:
    return InputError(
        f"{what}: episode {ep.index} has length {ep.length} but '{ep.video}' gives {n} frames "
        f"between {ep.from_timestamp:.3f} s and {ep.to_timestamp:.3f} s: the dataset's video "
        f"and metadata disagree (or the stream cannot be decoded)"
    )


@dataclass(frozen=True, eq=False)
class EpisodeEnds:
    """The frames at both ends of an episode (the `lfd_nemo.video.VideoEnds` of a file).

    Attributes:
        first: ``(K, H, W, 3) uint8`` frames ``0 .. K-1``.
        last: ``(K, H, W, 3) uint8`` frames ``n-1, n-2, .., n-K`` (nearest the end first).
        num_frames: ``n``, the episode's length.
        original_size: ``(width, height)``.
    """

    first: np.ndarray
    last: np.ndarray
    num_frames: int
    original_size: tuple[int, int]


def read_episode_ends(
    ep: Episode, fps: float, window: int, what: str = "LeRobot episode"
) -> EpisodeEnds:
    """The first and last `window` frames of an episode, decoding only near its ends.

    Two seeks: one to frame 0 and one to frame ``length - window`` (each decodes from the
    keyframe before), so a long episode in a long file is not decoded whole.

    Raises:
        InputError: Undecodable stream, too few frames.
    """
    window = max(1, min(int(window), ep.length))
    start, end = _window(ep, fps)
    first: list[np.ndarray] = []
    for _, f in _decode_from(ep.video, start, end, fps, what):
        first.append(f)
        if len(first) == window:
            break
    if len(first) < window:
        raise _short(ep, len(first), what)
    tail_start = ep.from_timestamp + (ep.length - window - 0.5) / fps
    tail: deque[np.ndarray] = deque(maxlen=window)
    count = 0
    for _, f in _decode_from(ep.video, tail_start, end, fps, what):
        tail.append(f)
        count += 1
    if count < window:
        raise _short(ep, ep.length - window + count, what)
    last = list(reversed(tail))
    size = (int(first[0].shape[1]), int(first[0].shape[0]))
    return EpisodeEnds(np.stack(first), np.stack(last), ep.length, size)


def first_frame(ep: Episode, fps: float, what: str = "LeRobot episode") -> np.ndarray:
    """Frame 0 of an episode, ``(H, W, 3) uint8`` (a decodability check).

    Raises:
        InputError: The stream cannot be decoded or has no frame there.
    """
    start, end = _window(ep, fps)
    for _, f in _decode_from(ep.video, start, end, fps, what):
        return f
    raise _short(ep, 0, what)


__all__ = [
    "Episode",
    "EpisodeEnds",
    "LeRobotDataset",
    "first_frame",
    "iter_episode",
    "read_episode_ends",
]
