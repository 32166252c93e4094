"""Per-frame results over long videos in bounded memory: detections and rewards chunk by chunk.

`Detector.detect_video` and `lfd_nemo.video.read_video` hold a whole video in memory, which
is right for training and short clips; a ten-minute 720p video is 18,000 frames of 2.8 MB.
These generators decode a video once, a chunk of frames at a time (`video.iter_video`), so
the peak memory of ``lfd-nemo detect`` and ``lfd-nemo reward`` is the same for a minute of
video as for an hour.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from lfd_nemo.video import iter_video, video_size

if TYPE_CHECKING:
    from lfd_nemo.detector import Detections, Detector
    from lfd_nemo.reward import RewardFunction, RewardResult

# Frames per chunk. Detection: at the network's input size (~19 KB each at 60x107); 64 keeps
# the network's activations small (with 256 the peak memory wandered by ~60 MB from run to
# run, benchmarks/memory.py). Reward: at the original size (2.8 MB each at 1280x720).
DETECT_CHUNK = 64
REWARD_CHUNK = 16


def detect_chunks(
    detector: Detector, video: str | Path, chunk: int = DETECT_CHUNK
) -> Iterator[Detections]:
    """`Detector.detect` over every frame of a video, one chunk of frames at a time.

    Frames are resized to the detector's input size as they are decoded, exactly as
    `Detector.detect_video` does, so the concatenated results equal its result.

    Yields:
        `Detections` of consecutive frames (in pixels of the original frames), in order.

    Raises:
        InputError: Missing or undecodable video.
    """
    original = video_size(video)  # (width, height) of the file's frames
    for frames in iter_video(video, detector.input_size, chunk):
        yield detector.detect(frames, original)


def reward_chunks(
    reward: RewardFunction, video: str | Path, chunk: int = REWARD_CHUNK
) -> Iterator[RewardResult]:
    """`RewardFunction.evaluate` over every frame of a video, one chunk at a time.

    Yields:
        `RewardResult` of consecutive frames, in order.

    Raises:
        InputError: Missing or undecodable video.
    """
    for frames in iter_video(video, None, chunk):
        yield reward.evaluate(frames)
