"""Labelling a LeRobot dataset on Ray Data: an actor pool over episodes (issue 17).

`label_on_ray` is `label.label_dataset`'s Ray path: a Ray Data pipeline over the episode
indices still to label (``ray.data.from_items([{"episode_index": i}, ...])``) mapped by an
actor pool of `EpisodeLabeller`. Each actor loads the reward's detectors once, in its
constructor (torch, or the exported graph with onnxruntime), and decodes the frames of the
episode it is given itself (`lerobot.iter_episode`: PyAV, AV1 included, one episode at a
time; Ray's own ``read_videos`` ignores episode boundaries and cannot read AV1). It returns
the episode's label table, the same table `label._episode_table` computes here; the driver
keeps each finished episode in a part file and writes the same sidecar as without Ray.

The workers read the dataset and the reward at the driver's (absolute) paths: on a cluster
those must be on storage every node mounts.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from lfd_nemo.errors import InputError
from lfd_nemo.lerobot import Episode, LeRobotDataset
from lfd_nemo.ray_backend import RayOptions, connect, set_threads

logger = logging.getLogger(__name__)


class EpisodeLabeller:
    """A Ray Data actor: the reward loaded once; ``__call__`` labels the episodes of a batch."""

    def __init__(
        self,
        spec: str,
        root: str,
        camera: str,
        batch: int,
        backend: str,
        graph: str | None,
        threads: int,
    ) -> None:
        from lfd_nemo.reward import RewardFunction

        set_threads(threads)
        onnx_threads = threads if backend == "onnx" else None
        self.rf = RewardFunction.from_spec(spec, backend=backend, graph=graph, threads=onnx_threads)
        ds = LeRobotDataset.open(root)
        self.episodes = {ep.index: ep for ep in ds.episodes(camera)}
        self.fps, self.batch = ds.fps, batch

    def __call__(self, batch: Any) -> Any:
        """``{"episode_index": [...]}`` (pyarrow) -> the label table of those episodes."""
        import pyarrow as pa

        from lfd_nemo.label import _episode_table

        indices = batch.column("episode_index").to_pylist()
        tables = [
            _episode_table(self.rf, self.episodes[int(i)], self.fps, self.batch, lambda n: None)
            for i in indices
        ]
        return pa.concat_tables(tables)


def label_on_ray(
    spec_path: Path,
    ds: LeRobotDataset,
    camera: str,
    episodes: Sequence[Episode],
    batch: int,
    rf: Any,
    options: RayOptions,
    tick: Callable[[int], None],
) -> Iterator[tuple[Episode, Any]]:
    """``(episode, label table)`` of each of `episodes` as it is finished on Ray.

    Args:
        spec_path: ``reward.json``.
        ds: The open dataset (its root is read by the actors).
        camera: The video feature.
        episodes: The episodes of `camera` to label.
        batch: Frames decoded and evaluated at a time in an actor.
        rf: The driver's `RewardFunction` of `spec_path`: its backend and graph are used.
        options: The Ray settings (`cpus` per actor, `actors`).
        tick: Called with an episode's frame count when it is finished.

    Raises:
        InputError: An episode cannot be decoded (raised in an actor).
    """
    if not episodes:
        return
    graph = getattr(getattr(rf, "graph", None), "path", None)
    kwargs = {
        "spec": str(Path(spec_path).resolve()),
        "root": str(Path(ds.root).resolve()),
        "camera": camera,
        "batch": batch,
        "backend": getattr(rf, "backend", "torch"),
        "graph": None if graph is None else str(Path(graph).resolve()),
        "threads": options.cpus,
    }
    by_index = {ep.index: ep for ep in episodes}
    with connect(options) as ray:
        import ray.data

        ray.data.DataContext.get_current().enable_progress_bars = False  # ours is the driver's
        _ray_data_console_as_ours()
        actors = options.actors or _pool_size(ray, options.cpus, len(episodes))
        logger.info("labelling %d episodes on Ray Data with %d actors", len(episodes), actors)
        data = ray.data.from_items(
            [{"episode_index": ep.index} for ep in episodes], override_num_blocks=len(episodes)
        ).map_batches(
            EpisodeLabeller,
            fn_constructor_kwargs=kwargs,
            batch_size=1,
            batch_format="pyarrow",
            compute=ray.data.ActorPoolStrategy(size=actors),
            num_cpus=options.cpus,
        )
        try:
            yield from _finished_episodes(data, by_index, tick)
        except InputError:
            raise
        except Exception as err:  # an actor's error reaches here wrapped by Ray
            cause = _input_error(err)
            if cause is None:
                raise
            raise InputError(str(cause)) from None


def _pool_size(ray: Any, cpus: int, episodes: int) -> int:
    total = int(ray.cluster_resources().get("CPU", 1))
    return max(1, min(episodes, total // cpus))


def _ray_data_console_as_ours() -> None:
    """Ray Data's console lines follow lfd-nemo's rule (`cli._setup_logging`): its INFO
    (execution plans, "execution finished") only with ``-v``, i.e. while the root logger is
    at DEBUG; its warnings always, except the one our own ``enable_progress_bars = False``
    causes. Its ``ray.data`` logger does not propagate to the root logger: it has its own
    console handler, at INFO; its log files under the session directory keep the rest."""
    data = logging.getLogger("ray.data")
    verbose = logging.getLogger().getEffectiveLevel() <= logging.DEBUG
    for handler in data.handlers:  # the console's: a stream, not a file
        if isinstance(handler, logging.StreamHandler) and not isinstance(
            handler, logging.FileHandler
        ):
            handler.setLevel(logging.INFO if verbose else logging.WARNING)
    # "Progress bars disabled. To enable, set ...": we disabled them (from the files too)
    progress = logging.getLogger("ray.data._internal.progress")
    progress.setLevel(logging.NOTSET if verbose else logging.ERROR)


def _finished_episodes(
    data: Any, by_index: dict[int, Episode], tick: Callable[[int], None]
) -> Iterator[tuple[Episode, Any]]:
    """Regroup Ray Data's output blocks by episode; yield each episode once it is whole."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc

    pieces: dict[int, list[Any]] = {}
    for block in data.iter_batches(batch_size=None, batch_format="pyarrow"):
        for i in np.unique(np.asarray(block.column("episode_index"))):
            ep = by_index[int(i)]
            pieces.setdefault(ep.index, []).append(
                block.filter(pc.equal(block["episode_index"], i))
            )
            if sum(t.num_rows for t in pieces[ep.index]) == ep.length:
                tick(ep.length)
                yield ep, pa.concat_tables(pieces.pop(ep.index)).combine_chunks()


def _input_error(err: BaseException) -> InputError | None:
    """The `InputError` an actor raised, found in the exceptions Ray wraps it in."""
    seen: set[int] = set()
    todo: list[Any] = [err]
    while todo:
        e = todo.pop()
        if e is None or id(e) in seen:
            continue
        seen.add(id(e))
        if isinstance(e, InputError):
            return e
        todo += [getattr(e, "cause", None), e.__cause__, e.__context__]
    return None


__all__ = ["EpisodeLabeller", "label_on_ray"]
