"""Frames in: video files and image-frame folders as RGB uint8 arrays, resized and cached.

A *video* is a file OpenCV can decode (``.mp4``, ``.avi``, ...) or a folder of ``.jpg`` /
``.png`` frames sorted by name, numbers by value (``frame_2.png`` before ``frame_10.png``, as
``ffmpeg -i x.mp4 frame_%d.png`` numbers them). Every reader returns RGB.

- `read_video`: a whole video as one array (training needs every frame, at network size).
  Decoded once per process: a small in-memory cache keyed by the resolved path, its
  modification time and byte size, and the requested size.
- `iter_video` and `read_ends`: streaming readers whose memory does not grow with the
  video's length (detection and reward over long videos; the ends of demonstrations).
"""

from __future__ import annotations

import hashlib
import logging
import re
import threading
from collections import OrderedDict, deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lfd_nemo.coords import other_aspect
from lfd_nemo.errors import InputError
from lfd_nemo.fileio import check_readable, refuse_special_input

logger = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
# Decoded videos kept in memory; the oldest are dropped beyond this many bytes.
CACHE_BYTES = 3 * 1024**3


@dataclass(frozen=True, eq=False)
class Video:
    """A decoded video.

    Attributes:
        frames: ``(N, H, W, 3) uint8`` RGB frames, at the original size or at the size asked
            for in `read_video`.
        original_size: ``(width, height)`` in pixels of the frames in the file.
        fps: Frames per second of the file (``0.0`` when unknown, e.g. for a frame folder).
        path: The path the video was read from.
    """

    frames: np.ndarray
    original_size: tuple[int, int]
    fps: float
    path: Path

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        """``(height, width)`` of `frames`."""
        return int(self.frames.shape[1]), int(self.frames.shape[2])


_cache: OrderedDict[tuple, Video] = OrderedDict()
_cache_lock = threading.Lock()


def clear_cache() -> None:
    """Forget every decoded video (tests; memory)."""
    with _cache_lock:
        _cache.clear()


def _check_path(path: str | Path) -> Path:
    p = Path(path)
    refuse_special_input(p, "video", folder_ok=True)  # a pipe would hang the decoder
    if not p.exists():
        raise InputError(f"video '{p}' not found: check the path")
    return p


def _opencv_path(path: Path, what: str = "video") -> str:
    """`path` as the string OpenCV opens; a name that is not UTF-8 is an `InputError`, and
    so is a file that cannot be read (`check_readable`: OpenCV would call it undecodable).

    Such a name (bytes that Python keeps as surrogates) crashes OpenCV's file functions
    with a segmentation fault instead of failing.
    """
    name = str(path)
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        shown = name.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
        raise InputError(
            f"{what} '{shown}' has a file name that is not valid UTF-8, which OpenCV cannot "
            f"open: rename it (or its folder)"
        ) from None
    if not path.is_dir():
        check_readable(path, what)
    return name


def frame_order(name: str) -> tuple:
    """Sort key of a frame's file name: runs of digits by value, the rest as text, so
    ``frame_9.png`` comes before ``frame_10.png``; zero-padded names keep their plain order
    (a tie in value, ``01`` against ``1``, goes by the text)."""
    parts = re.split(r"(\d+)", name)  # text, digits, text, ...: each position one kind
    return tuple((int(p), p) if i % 2 else p for i, p in enumerate(parts))


def _frame_files(folder: Path) -> list[Path]:
    """The folder's images in frame order; hidden files are none of them (macOS writes a
    ``._frame_0.png`` of metadata beside each image it copies to another file system)."""
    files = sorted(
        (f for f in folder.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES and f.name[0] != "."),
        key=lambda f: frame_order(f.name),
    )
    for f in files:
        refuse_special_input(f, "frame", fix="make it an image file or move it out of the folder")
    _refuse_same_number(files, folder)
    if not files:
        raise InputError(
            f"video folder '{folder}' has no .jpg/.png frames: "
            "point to a video file or a frame folder"
        )
    return files


def _refuse_same_number(files: list[Path], folder: Path) -> None:
    """Two names that number alike (``img1.png``, ``img01.png``) are two sequences mixed in one
    folder (two exports, two cameras), not one frame order: say which."""
    seen: dict[tuple, Path] = {}
    for f in files:
        parts = re.split(r"(\d+)", f.stem.lower())
        key = tuple(int(p) if i % 2 else p for i, p in enumerate(parts))
        if key in seen:
            raise InputError(
                f"video folder '{folder}' has two frames numbered alike, '{seen[key].name}' and "
                f"'{f.name}': keep one naming of the frames (move the other sequence out)"
            )
        seen[key] = f


def _cache_key(path: Path, size: tuple[int, int] | None) -> tuple:
    resolved = path.resolve()
    if resolved.is_dir():
        files = _frame_files(resolved)
        stamp = tuple((f.name, f.stat().st_mtime_ns, f.stat().st_size) for f in files)
    else:
        st = resolved.stat()
        stamp = (st.st_mtime_ns, st.st_size)
    return (str(resolved), stamp, size)


def _iter_file_frames(path: Path) -> Iterator[np.ndarray]:
    """Yield the frames of a video file as ``(H, W, 3) uint8`` RGB."""
    cap = cv2.VideoCapture(_opencv_path(path))
    if not cap.isOpened():
        raise InputError(f"video '{path}' cannot be decoded: use a format OpenCV reads (e.g. .mp4)")
    try:
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


def _read_image(path: Path) -> np.ndarray:
    bgr = cv2.imread(_opencv_path(path, "frame"), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"frame '{path}' cannot be decoded: use .jpg or .png images")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _iter_frames(path: Path) -> Iterator[np.ndarray]:
    if path.is_dir():
        for f in _frame_files(path):
            yield _read_image(f)
    else:
        yield from _iter_file_frames(path)


def _fps(path: Path) -> float:
    if path.is_dir():
        return 0.0
    cap = cv2.VideoCapture(_opencv_path(path))
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS))
    finally:
        cap.release()
    return fps if np.isfinite(fps) and fps > 0 else 0.0


def resize_frames(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize frames with area interpolation.

    Args:
        frames: ``(N, H, W, 3) uint8``.
        size: ``(height, width)`` wanted.

    Returns:
        ``(N, height, width, 3) uint8``; `frames` itself when the size already matches.
    """
    h, w = size
    if frames.shape[1:3] == (h, w):
        return frames
    out = np.empty((frames.shape[0], h, w, 3), dtype=np.uint8)
    for i, f in enumerate(frames):
        out[i] = cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA)
    return out


def _sized_frames(
    p: Path, size: tuple[int, int] | None
) -> Iterator[tuple[tuple[int, int], np.ndarray]]:
    """``(original (width, height), frame)`` for every frame, resized to ``size`` (INTER_AREA).

    Raises:
        InputError: The frames differ in size.
    """
    original: tuple[int, int] | None = None
    for f in _iter_frames(p):
        if original is None:
            original = (int(f.shape[1]), int(f.shape[0]))
        elif (f.shape[1], f.shape[0]) != original:
            raise InputError(
                f"video '{p}' has frames of different sizes: resize all frames to one size"
            )
        if size is not None and f.shape[:2] != size:
            f = cv2.resize(f, (size[1], size[0]), interpolation=cv2.INTER_AREA)
        yield original, f


def read_video(path: str | Path, size: tuple[int, int] | None = None) -> Video:
    """Decode a whole video (once per process; later calls hit the cache).

    Args:
        path: A video file or a folder of image frames.
        size: ``(height, width)`` to resize every frame to (``cv2.INTER_AREA``), or None for
            the original size.

    Returns:
        The decoded `Video`.

    Raises:
        InputError: The path is missing, cannot be decoded, has no frames, or its frames
            differ in size.
    """
    p = _check_path(path)
    size = None if size is None else (int(size[0]), int(size[1]))
    key = _cache_key(p, size)
    with _cache_lock:
        if key in _cache:
            _cache.move_to_end(key)
            return _cache[key]
    sized = list(_sized_frames(p, size))
    if not sized:
        raise InputError(f"video '{p}' has no frames that can be decoded: check the file")
    video = Video(np.stack([f for _, f in sized]), sized[0][0], _fps(p), p)
    logger.debug("decoded %s: %d frames %s", p, len(video), video.frames.shape[1:3])
    with _cache_lock:
        _cache[key] = video
        total = sum(v.frames.nbytes for v in _cache.values())
        while len(_cache) > 1 and total > CACHE_BYTES:
            _, old = _cache.popitem(last=False)
            total -= old.frames.nbytes
    return video


def require_frames(video: Video, needed: int, role: str = "video") -> None:
    """Raise `InputError` when `video` has fewer than `needed` frames.

    Args:
        video: The decoded video.
        needed: Minimum number of frames.
        role: What the video is for, named in the message (e.g. ``"positive video"``).
    """
    if len(video) < needed:
        raise InputError(
            f"{role} '{video.path}' has {len(video)} frames but at least {needed} are needed "
            f"(the variation loss compares frames that far apart): use a longer video or "
            f"lower d_max"
        )


def require_same_camera(
    negative: str | Path,
    size: tuple[int, int],
    positive: str | Path,
    positive_size: tuple[int, int],
) -> None:
    """Raise `InputError` when a negative video has another aspect ratio than the positive.

    A negative shows the positive's scene without the object, so it comes from the same
    camera; one of another aspect ratio (another camera, a phone held the other way) would
    reach the network squashed (`coords.other_aspect`).

    Args:
        negative, positive: The videos, named in the message.
        size, positive_size: Their ``(width, height)``.
    """
    if other_aspect(size, positive_size):
        raise InputError(
            f"negative video '{negative}' is {size[0]}x{size[1]} but the positive video "
            f"'{positive}' is {positive_size[0]}x{positive_size[1]} (another aspect ratio: "
            f"another camera, or turned?): film the negatives with the positive's camera, "
            f"held the same way"
        )


def require_same_cameras(
    positive: str | Path | Video,
    positive_size: tuple[int, int],
    negatives: Sequence[str | Path | Video],
    size_of: Callable[[Path], tuple[int, int]] | None = None,
) -> None:
    """`require_same_camera` of every negative, from its first frame (`video_size`, or
    `size_of` where the caller keeps the sizes) or, decoded, its ``original_size``: before
    the long decoding, and before anything trains in `extract`.

    Raises:
        InputError: A negative of another aspect ratio, or one that cannot be read.
    """
    name = positive.path if isinstance(positive, Video) else positive
    for v in negatives:
        if isinstance(v, Video):
            require_same_camera(v.path, v.original_size, name, positive_size)
            continue
        try:
            size = (size_of or video_size)(Path(v))
        except InputError as err:
            raise InputError(f"negative video: {err}") from None
        require_same_camera(v, size, name, positive_size)


def read_frames(path: str | Path, indices: Sequence[int]) -> np.ndarray:
    """Read a few frames of a video at its original size.

    Args:
        path: A video file or a folder of image frames.
        indices: Frame indices; negative ones count from the end (``-1`` is the last frame).

    Returns:
        ``(K, H, W, 3) uint8`` RGB frames in the order of `indices`.

    Raises:
        InputError: Missing or undecodable video, or an index out of range.
    """
    p = _check_path(path)
    n = frame_count(p)
    wanted = []
    for i in indices:
        j = int(i) + n if int(i) < 0 else int(i)
        if not 0 <= j < n:
            raise InputError(f"frame {i} is out of range for video '{p}' with {n} frames")
        wanted.append(j)
    if p.is_dir():
        files = _frame_files(p)
        return np.stack([_read_image(files[j]) for j in wanted])
    found: dict[int, np.ndarray] = {}
    targets = set(wanted)
    last = max(wanted) if wanted else -1
    for j, f in enumerate(_iter_file_frames(p)):
        if j in targets:
            found[j] = f
        if j >= last:
            break
    return np.stack([found[j] for j in wanted])


def iter_video(
    path: str | Path, size: tuple[int, int] | None = None, chunk: int = 64
) -> Iterator[np.ndarray]:
    """Stream a video in chunks of frames, resized as they are decoded (bounded memory).

    For long videos where a whole decoded video is not needed (detection, reward): at most
    `chunk` frames (and one decoded frame at the original size) are in memory at a time,
    whatever the video's length. Nothing is cached.

    Args:
        path: A video file or a folder of image frames.
        size: ``(height, width)`` to resize every frame to (``cv2.INTER_AREA``, as
            `read_video`), or None for the original size.
        chunk: Frames per yielded array (>= 1).

    Yields:
        ``(K, H, W, 3) uint8`` RGB, ``1 <= K <= chunk``, in video order.

    Raises:
        InputError: The path is missing, cannot be decoded, has no frames, or its frames
            differ in size.
    """
    p = _check_path(path)
    size = None if size is None else (int(size[0]), int(size[1]))
    chunk = max(1, int(chunk))
    buf: list[np.ndarray] = []
    decoded = False
    for _, f in _sized_frames(p, size):
        decoded = True
        buf.append(f)
        if len(buf) == chunk:
            yield np.stack(buf)
            buf = []
    if buf:
        yield np.stack(buf)
    if not decoded:
        raise InputError(f"video '{p}' has no frames that can be decoded: check the file")


@dataclass(frozen=True, eq=False)
class VideoEnds:
    """The frames at both ends of a video, read in one pass with bounded memory.

    Attributes:
        first: ``(K, H, W, 3) uint8`` frames ``0, 1, ..., K-1`` at the original size.
        last: ``(K, H, W, 3) uint8`` frames ``n-1, n-2, ..., n-K`` (nearest the end first).
        num_frames: ``n``, the number of decodable frames.
        original_size: ``(width, height)`` of the frames.
    """

    first: np.ndarray
    last: np.ndarray
    num_frames: int
    original_size: tuple[int, int]


def read_ends(path: str | Path, window: int) -> VideoEnds:
    """The first and last `window` frames of a video (fewer when it is shorter).

    Decodes the video once and keeps only ``2 * window`` frames, so memory does not grow with
    the video's length (a frame folder reads just those files).

    Raises:
        InputError: Missing or undecodable video, no frames, frames of different sizes.
    """
    p = _check_path(path)
    window = max(1, int(window))
    if p.is_dir():
        files = _frame_files(p)
        n = len(files)
        k = min(window, n)
        first = [_read_image(f) for f in files[:k]]
        last = [_read_image(files[n - 1 - i]) for i in range(k)]
    else:
        first, tail, n = [], deque(maxlen=window), 0
        for f in _iter_file_frames(p):
            if len(first) < window:
                first.append(f)
            tail.append(f)
            n += 1
        last = list(reversed(tail))
        _warn_if_truncated(p, n)
    if n == 0 or not first:
        raise InputError(f"video '{p}' has no frames that can be decoded: check the file")
    original = (int(first[0].shape[1]), int(first[0].shape[0]))
    if any((f.shape[1], f.shape[0]) != original for f in first + last):
        raise InputError(
            f"video '{p}' has frames of different sizes: resize all frames to one size"
        )
    return VideoEnds(np.stack(first), np.stack(last), n, original)


def _warn_if_truncated(path: Path, decoded: int) -> None:
    """Warn when a video decodes some frames but fewer than its header declares (a cut-off
    file: its last decodable frame is not the recording's last; none decoded is an error of
    its own). Headers that estimate their count (from duration and rate) are allowed 2 % or
    one frame of slack."""
    declared = declared_frame_count(path) if decoded else 0.0
    if declared > 0 and decoded < declared - max(1.0, 0.02 * declared):
        logger.warning(
            "video '%s' decodes %d of the %d frames its header declares: it may be cut off "
            "(its last frame here is frame %d); check the file",
            path,
            decoded,
            int(declared),
            decoded - 1,
        )


def declared_frame_count(path: Path) -> float:
    """The frame count a video file's header declares, without decoding (0: none declared;
    an estimate in some containers: `frame_count` decodes to be exact)."""
    cap = cv2.VideoCapture(_opencv_path(path))
    try:
        n = float(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0.0
    finally:
        cap.release()
    return n if np.isfinite(n) else 0.0


def video_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of a video's frames, from its first frame only.

    Raises:
        InputError: Missing, undecodable or empty video.
    """
    p = _check_path(path)
    for f in _iter_frames(p):
        return int(f.shape[1]), int(f.shape[0])
    raise InputError(f"video '{p}' has no frames that can be decoded: check the file")


_count_cache: dict[tuple, int] = {}


def frame_count(path: str | Path) -> int:
    """Number of decodable frames of a video (counted by decoding, so it is exact).

    Raises:
        InputError: Missing, undecodable or empty video.
    """
    p = _check_path(path)
    key = _cache_key(p, None)
    if key in _count_cache:
        return _count_cache[key]
    if p.is_dir():
        n = len(_frame_files(p))
    else:
        cap = cv2.VideoCapture(_opencv_path(p))
        if not cap.isOpened():
            raise InputError(
                f"video '{p}' cannot be decoded: use a format OpenCV reads (e.g. .mp4)"
            )
        n = 0
        try:
            while cap.grab():
                n += 1
        finally:
            cap.release()
        _warn_if_truncated(p, n)
    if n == 0:
        raise InputError(f"video '{p}' has no frames that can be decoded: check the file")
    _count_cache[key] = n
    return n


def file_digest(path: str | Path) -> str:
    """SHA-256 hex digest of a video's content.

    For a file, the digest of its bytes; for a frame folder, of every frame file's name and
    bytes in sorted order. The basis of detector fingerprints.
    """
    p = _check_path(path)
    h = hashlib.sha256()
    files = _frame_files(p) if p.is_dir() else [p]
    for f in files:
        if p.is_dir():
            h.update(f.name.encode() + b"\0")
        with open(f, "rb") as fh:
            for chunk in iter(lambda fh=fh: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()
