"""Reading demonstrations: the frames at both ends of every demo (mission step 2's input).

A demonstration is a video file, a frame folder or a LeRobot episode; only the frames near
its two ends are kept (`goals.FALLBACK_WINDOW` at each), so memory does not grow with the
demos' length. `read_demo_ends` gives one `goals.DemoEnds` per demo and their common frame
size; `extract` (`lfd_nemo.pipeline`) calls it before training when anything is to be
trained, so that a bad demo is said then.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from lfd_nemo.config import LeRobotDemos
from lfd_nemo.errors import InputError
from lfd_nemo.goals import FALLBACK_WINDOW, DemoEnds, end_indices
from lfd_nemo.spec import EpisodeRef, FrameSize


def read_demo_ends(
    paths: list[Path],
    window: int = FALLBACK_WINDOW,
    datasets: Sequence[LeRobotDemos] = (),
) -> tuple[list[DemoEnds], FrameSize]:
    """Read the frames at both ends of every demonstration: videos, then LeRobot episodes.

    Each demo is decoded once and only ``2 * window`` frames are kept (`video.read_ends`), so
    memory does not grow with the demos' length; a LeRobot episode is decoded only near its
    ends (`lerobot.read_episode_ends`).

    Args:
        paths: Demonstration videos.
        window: Frames to keep at each end for the not-present fallback.
        datasets: LeRobot datasets whose episodes are demonstrations too.

    Returns:
        One `DemoEnds` per demo, and the common frame size.

    Raises:
        InputError: A demo cannot be read, or demos differ in frame size.
    """
    from lfd_nemo.video import read_ends

    demos: list[DemoEnds] = []
    size: tuple[int, int] | None = None
    first_name: str | None = None
    ends_of: list[tuple[str, Any, EpisodeRef | None]] = []
    for p in paths:
        try:
            ends_of.append((_display_path(p), read_ends(p, window), None))
        except InputError as err:
            raise InputError(f"demonstration: {err}") from None
        _same_size(ends_of[-1], size, first_name)
        size, first_name = size or ends_of[-1][1].original_size, first_name or ends_of[-1][0]
    for src in datasets:
        for item in _dataset_ends(src, window):
            _same_size(item, size, first_name)
            size, first_name = size or item[1].original_size, first_name or item[0]
            ends_of.append(item)
    for name, ends, ref in ends_of:
        n = ends.num_frames
        first, last = end_indices(n, "first", window), end_indices(n, "last", window)
        demos.append(
            DemoEnds(
                video=name,
                first_frames=ends.first[: len(first)],
                first_indices=first,
                last_frames=ends.last[: len(last)],
                last_indices=last,
                episode=ref,
            )
        )
    if size is None:
        raise InputError("no demonstrations: list videos or a LeRobot dataset")
    return demos, FrameSize(width=size[0], height=size[1])


def _same_size(item: tuple[str, Any, Any], size: tuple[int, int] | None, first: str | None) -> None:
    w, h = item[1].original_size
    if size is not None and (w, h) != size:
        raise InputError(
            f"demonstration '{item[0]}' is {w}x{h} but '{first}' is {size[0]}x{size[1]}: "
            f"record every demonstration at one size"
        )


def _dataset_ends(src: LeRobotDemos, window: int) -> Iterator[tuple[str, Any, EpisodeRef]]:
    """``(name, EpisodeEnds, EpisodeRef)`` of every chosen episode of a LeRobot dataset."""
    from lfd_nemo.lerobot import LeRobotDataset, read_episode_ends

    try:
        ds = LeRobotDataset.open(src.dataset)
        episodes = ds.episodes(src.camera, src.episodes)
    except InputError as err:
        raise InputError(f"demonstration '{src.key}': {err}") from None
    root = _display_path(src.dataset)
    for ep in episodes:
        what = f"demonstration '{src.key}' (LeRobot dataset '{root}')"
        ends = read_episode_ends(ep, ds.fps, window, what=what)
        ref = EpisodeRef(dataset=root, episode_index=ep.index, camera=src.camera)
        yield f"{root}/episode_{ep.index:06d}", ends, ref


def _display_path(p: Path) -> str:
    """A path as written in specs: relative to the working directory when inside it."""
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p.resolve())
