"""Write small LeRobot datasets the way LeRobot's own code writes them (tests and benchmarks).

The ``lerobot`` package does not install next to torch 2.13, so this follows its source
(huggingface/lerobot, ``src/lerobot/datasets/``, read at commit 7427f318):

- **v3.0** (`write_v30`): ``dataset_writer.py`` / ``dataset_metadata.py``. Each episode is
  encoded to its own mp4 (``video_utils.encode_video_frames``: ``libsvtav1``, ``yuv420p``,
  ``g=2``, ``crf=30``, ``preset=12``, the ``VideoEncoderConfig`` defaults), then appended to
  ``videos/<camera>/chunk-000/file-000.mp4`` with ffmpeg's concat demuxer and stream copy
  (``concatenate_video_files``); the episode's ``from_timestamp`` is the summed duration of
  the episodes before it (``get_video_duration_in_s``). ``meta/episodes/chunk-000/
  file-000.parquet`` holds ``episode_index, tasks, length, data/chunk_index, data/file_index,
  dataset_from_index, dataset_to_index, videos/<camera>/{chunk_index, file_index,
  from_timestamp, to_timestamp}, meta/episodes/{chunk_index, file_index}``; frames go to
  ``data/chunk-000/file-000.parquet``. Per-episode ``stats/*`` columns are left out (nothing
  here reads them).
- **v2.1** (`write_v21`): the layout that ``scripts/convert_dataset_v21_to_v30.py`` reads:
  ``videos/chunk-000/<camera>/episode_000000.mp4``, ``data/chunk-000/episode_000000.parquet``,
  ``meta/episodes.jsonl`` (``episode_index, tasks, length``), ``meta/tasks.jsonl``.

Frames are streamed to the encoder, so a dataset larger than memory can be written.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its config on every encode otherwise

TASK = "Move the cow to the top centre of the table."
V30_VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
V30_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V21_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
V21_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
# video_utils.encode_video_frames' options per codec (VideoEncoderConfig defaults)
CODEC_OPTIONS = {
    "libsvtav1": {"g": "2", "crf": "30", "preset": "12"},
    "libx264": {"g": "2", "crf": "30"},
    "h264": {"g": "2", "crf": "30"},
}


def encode_episode(
    frames: Iterable[np.ndarray], path: Path, fps: int, vcodec: str
) -> tuple[int, int, int]:
    """Encode ``(H, W, 3) uint8`` RGB frames to an mp4 as ``encode_video_frames`` does.

    Returns:
        ``(frames written, width, height)``.
    """
    import av

    n, w, h = 0, 0, 0
    with av.open(str(path), "w") as out:
        stream = None
        for f in frames:
            if stream is None:
                h, w = f.shape[:2]
                stream = out.add_stream(vcodec, fps, options=CODEC_OPTIONS.get(vcodec, {}))
                stream.pix_fmt = "yuv420p"
                stream.width, stream.height = w, h
            for packet in stream.encode(
                av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="rgb24")
            ):
                out.mux(packet)
            n += 1
        if stream is not None:
            for packet in stream.encode():
                out.mux(packet)
    return n, w, h


def video_duration_s(path: Path) -> float:
    """``video_utils.get_video_duration_in_s``."""
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        if s.duration is not None:
            return float(s.duration * s.time_base)
        return float(c.duration / av.time_base)


def concatenate(paths: list[Path], output: Path) -> None:
    """``video_utils.concatenate_video_files``: ffconcat demuxer, packets copied, faststart."""
    import av

    with tempfile.TemporaryDirectory() as tmp:
        listing = Path(tmp) / "list.ffconcat"
        listing.write_text(
            "ffconcat version 1.0\n" + "".join(f"file '{p.resolve()}'\n" for p in paths)
        )
        src = av.open(str(listing), mode="r", format="concat", options={"safe": "0"})
        tmp_out = Path(tmp) / "out.mp4"
        dst = av.open(str(tmp_out), mode="w", options={"movflags": "faststart"})
        stream_map = {}
        for s in src.streams:
            if s.type == "video":
                stream_map[s.index] = dst.add_stream_from_template(template=s, opaque=True)
                stream_map[s.index].time_base = s.time_base
        for packet in src.demux():
            if packet.stream.index not in stream_map or packet.dts is None:
                continue
            packet.stream = stream_map[packet.stream.index]
            dst.mux(packet)
        src.close()
        dst.close()
        output.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(tmp_out), str(output))


def _video_feature(w: int, h: int, fps: int, codec: str) -> dict:
    return {
        "dtype": "video",
        "shape": [h, w, 3],
        "names": ["height", "width", "channels"],
        "info": {
            "video.height": h,
            "video.width": w,
            "video.codec": codec,
            "video.pix_fmt": "yuv420p",
            "video.is_depth_map": False,
            "video.fps": fps,
            "video.channels": 3,
            "has_audio": False,
        },
    }


_DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


def _frame_table(episode: int, start: int, length: int, fps: int):
    import pyarrow as pa

    fi = np.arange(length, dtype=np.int64)
    return pa.table(
        {
            "timestamp": (fi / fps).astype(np.float32),
            "frame_index": fi,
            "episode_index": np.full(length, episode, dtype=np.int64),
            "index": start + fi,
            "task_index": np.zeros(length, dtype=np.int64),
        }
    )


def _info(version: str, fps: int, episodes: int, frames: int, camera: str, feature: dict) -> dict:
    info = {
        "codebase_version": version,
        "robot_type": "lfd-nemo-demo-world",
        "total_episodes": episodes,
        "total_frames": frames,
        "total_tasks": 1,
        "chunks_size": 1000,
        "fps": fps,
        "splits": {"train": f"0:{episodes}"},
        "features": {camera: feature, **_DEFAULT_FEATURES},
    }
    if version == "v3.0":
        info.update(
            data_files_size_in_mb=100,
            video_files_size_in_mb=200,
            data_path=V30_DATA_PATH,
            video_path=V30_VIDEO_PATH,
        )
    else:
        info.update(
            total_chunks=1,
            total_videos=episodes,
            data_path=V21_DATA_PATH,
            video_path=V21_VIDEO_PATH,
        )
    return info


def write_v30(
    root: Path,
    episodes: Iterable[Iterable[np.ndarray]],
    camera: str = "observation.images.top",
    fps: int = 15,
    vcodec: str = "libsvtav1",
) -> Path:
    """A LeRobot v3.0 dataset at `root`: one video file per camera, every episode in it."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    rows, tables, parts = [], [], []
    start, t0, size = 0, 0.0, (0, 0)
    with tempfile.TemporaryDirectory(dir=root) as tmp:
        for e, frames in enumerate(episodes):
            part = Path(tmp) / f"{camera}_{e:03d}.mp4"
            n, w, h = encode_episode(frames, part, fps, vcodec)
            size = (w, h)
            dur = video_duration_s(part)
            rows.append(
                {
                    "episode_index": e,
                    "tasks": [TASK],
                    "length": n,
                    "data/chunk_index": 0,
                    "data/file_index": 0,
                    "dataset_from_index": start,
                    "dataset_to_index": start + n,
                    f"videos/{camera}/chunk_index": 0,
                    f"videos/{camera}/file_index": 0,
                    f"videos/{camera}/from_timestamp": t0,
                    f"videos/{camera}/to_timestamp": t0 + dur,
                    "meta/episodes/chunk_index": 0,
                    "meta/episodes/file_index": 0,
                }
            )
            tables.append(_frame_table(e, start, n, fps))
            parts.append(part)
            start, t0 = start + n, t0 + dur
        concatenate(
            parts, root / V30_VIDEO_PATH.format(video_key=camera, chunk_index=0, file_index=0)
        )
    (root / "data" / "chunk-000").mkdir(parents=True)
    pq.write_table(
        pa.concat_tables(tables), root / V30_DATA_PATH.format(chunk_index=0, file_index=0)
    )
    pq.write_table(pa.Table.from_pylist(rows), root / "meta/episodes/chunk-000/file-000.parquet")
    pq.write_table(pa.table({"task": [TASK], "task_index": [0]}), root / "meta" / "tasks.parquet")
    codec = "av1" if "av1" in vcodec else "h264"
    info = _info("v3.0", fps, len(rows), start, camera, _video_feature(*size, fps, codec))
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    return root


def write_v21(
    root: Path,
    episodes: Iterable[Iterable[np.ndarray]],
    camera: str = "observation.images.top",
    fps: int = 15,
    vcodec: str = "libsvtav1",
) -> Path:
    """A LeRobot v2.1 dataset at `root`: one video and one data file per episode."""
    import pyarrow.parquet as pq

    root = Path(root)
    (root / "meta").mkdir(parents=True)
    (root / "data" / "chunk-000").mkdir(parents=True)
    lines, start, size = [], 0, (0, 0)
    for e, frames in enumerate(episodes):
        path = root / V21_VIDEO_PATH.format(episode_chunk=0, video_key=camera, episode_index=e)
        path.parent.mkdir(parents=True, exist_ok=True)
        n, w, h = encode_episode(frames, path, fps, vcodec)
        size = (w, h)
        pq.write_table(
            _frame_table(e, start, n, fps),
            root / V21_DATA_PATH.format(episode_chunk=0, episode_index=e),
        )
        lines.append(json.dumps({"episode_index": e, "tasks": [TASK], "length": n}))
        start += n
    (root / "meta" / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    (root / "meta" / "tasks.jsonl").write_text(json.dumps({"task_index": 0, "task": TASK}) + "\n")
    codec = "av1" if "av1" in vcodec else "h264"
    info = _info("v2.1", fps, len(lines), start, camera, _video_feature(*size, fps, codec))
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    return root


def mp4_frames(path: Path) -> Iterable[np.ndarray]:
    """The frames of a bundled demo mp4 (OpenCV), one at a time."""
    from lfd_nemo.video import iter_video

    for chunk in iter_video(path):
        yield from chunk
