"""Per-frame rewards for a whole LeRobot dataset: a sidecar parquet, and a labelled copy.

`label_dataset` evaluates a `RewardFunction` on every frame of every episode of one camera
and writes a parquet keyed like LeRobot's own per-frame sidecars (``index``,
``episode_index``, ``frame_index``, as ``lerobot.rewards.*.compute_rabc_weights`` writes):

    index  episode_index  frame_index  reward  success  term_<object> ...
    int64  int64          int64        float64 bool     float64

``reward`` and ``term_*`` are the reward of the frame itself (`RewardFunction.evaluate`).

- **Bounded memory**: frames are decoded and evaluated `batch` at a time; only the per-frame
  numbers are kept.
- **Resumable**: each finished episode is written atomically to a part file in
  ``.<output name>.parts/<key>/`` next to the output, where ``key`` digests the reward spec,
  its detectors, the dataset and the camera. A rerun after Ctrl-C (or a kill) keeps those
  episodes and labels the rest; the parts are merged into the output at the end and removed.

`write_labelled_copy` writes a new dataset with ``next.reward``, ``next.success`` and
``next.done`` columns in its frame parquet files, in LeRobot's RL convention (what
``lerobot_eval`` records): the reward of frame t+1, i.e. after the action of frame t; the
last frame of an episode repeats its own and is ``next.done``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lfd_nemo.errors import InputError
from lfd_nemo.fileio import atomic_target, check_folder, output_error, write_text_atomic
from lfd_nemo.lerobot import INSTALL_HINT, Episode, LeRobotDataset, iter_episode

if TYPE_CHECKING:
    from lfd_nemo.ray_backend import RayOptions

logger = logging.getLogger(__name__)

BATCH = 32  # frames decoded and evaluated at a time
KEY_COLUMNS = ("index", "episode_index", "frame_index")
DEFAULT_OUTPUT = "lfd_nemo_rewards.parquet"  # at the dataset root, as LeRobot's sidecars


def _pa() -> tuple[Any, Any]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise InputError(f"writing reward parquet files needs pyarrow: {INSTALL_HINT}") from None
    return pa, pq


@dataclass(frozen=True)
class LabelResult:
    """What `label_dataset` did.

    Attributes:
        output: The sidecar parquet written.
        frames: Rows in it.
        episodes: Episodes in it.
        resumed: Episodes kept from an interrupted run (not evaluated again).
    """

    output: Path
    frames: int
    episodes: int
    resumed: int


def run_key(spec_path: Path, dataset: Path, camera: str, graph: Path | None = None) -> str:
    """A digest of what the labels depend on: reward spec, its detectors (the ``.pt`` files
    there are, and the ONNX `graph` of the onnx backend), dataset, camera."""
    from lfd_nemo.spec import RewardSpec

    h = hashlib.sha256()
    h.update(spec_path.read_bytes())
    for rel in sorted(RewardSpec.load(spec_path).detectors.values()):
        if (spec_path.parent / rel).is_file():  # the onnx backend needs no .pt
            h.update((spec_path.parent / rel).read_bytes())
    if graph is not None:
        h.update(Path(graph).read_bytes())
    h.update(str(dataset.resolve()).encode() + b"\0" + camera.encode())
    return h.hexdigest()[:16]


def remove_parts(output: Path) -> None:
    """Remove the finished episodes' part files of `output` (its labels are complete)."""
    shutil.rmtree(parts_dir(output), ignore_errors=True)


def parts_dir(output: Path) -> Path:
    """Where finished episodes of an unfinished run are kept."""
    return output.parent / f".{output.name}.parts"


def _episode_table(rf: Any, ep: Episode, fps: float, batch: int, on_frames: Callable[[int], None]):
    pa, _ = _pa()
    rewards, success = [], []
    terms: dict[str, list[np.ndarray]] = {k: [] for k in rf.objects}
    for frames in iter_episode(ep, fps, chunk=batch, what=f"episode {ep.index}"):
        res = rf.evaluate(frames)
        rewards.append(res.reward)
        success.append(res.success)
        for k in rf.objects:
            terms[k].append(res.terms[k])
        on_frames(len(frames))
    fi = np.arange(ep.length, dtype=np.int64)
    cols = {
        "index": ep.dataset_from_index + fi,
        "episode_index": np.full(ep.length, ep.index, dtype=np.int64),
        "frame_index": fi,
        "reward": np.concatenate(rewards).astype(np.float64),
        "success": np.concatenate(success).astype(bool),
    }
    cols.update({f"term_{k}": np.concatenate(v).astype(np.float64) for k, v in terms.items()})
    return pa.table(cols)


def _part_path(parts: Path, ep: Episode) -> Path:
    return parts / f"episode_{ep.index:06d}.parquet"


def _read_part(path: Path, length: int):
    """A finished episode's part file, or None when it is missing or not whole."""
    _, pq = _pa()
    if not path.is_file():
        return None
    try:
        table = pq.read_table(path)
    except Exception:  # noqa: BLE001 - a damaged part is labelled again
        logger.warning("part file %s cannot be read: labelling that episode again", path)
        return None
    return table if table.num_rows == length else None


def label_dataset(
    spec_path: str | Path,
    dataset: str | Path,
    camera: str,
    output: str | Path | None = None,
    *,
    episodes: Sequence[int] | None = None,
    batch: int = BATCH,
    rf: Any = None,
    on_start: Callable[[int], None] | None = None,
    on_frames: Callable[[int], None] | None = None,
    keep_parts: bool = False,
    ray: RayOptions | None = None,
) -> LabelResult:
    """Write the reward of every frame of a LeRobot dataset's episodes to a sidecar parquet.

    Args:
        spec_path: ``reward.json`` (its detectors are loaded from its folder).
        dataset: The LeRobot dataset root (v2.1 or v3.0).
        camera: The video feature to read, e.g. ``observation.images.top``.
        output: The parquet to write; default ``<dataset>/lfd_nemo_rewards.parquet``.
        episodes: Episode indices to label (default all).
        batch: Frames decoded and evaluated at a time (memory ~ batch frames).
        rf: A loaded `RewardFunction` for `spec_path` (default: loaded here).
        on_start: Called once with the total number of frames to go through.
        on_frames: Called with the number of frames just labelled (or kept from a part).
        keep_parts: Keep the finished episodes' part files after writing the sidecar (a
            caller with more to do, e.g. the dataset copy, removes them with `remove_parts`
            when done, so that a Ctrl-C in between loses nothing).
        ray: Label the episodes on Ray Data, an actor pool over episodes
            (`lfd_nemo.ray_label`); the sidecar is the same. None (default): here, without
            importing Ray.

    Returns:
        The `LabelResult`.

    Raises:
        InputError: Bad spec, dataset, camera or episode; undecodable video.
        OutputError: The output or its parts folder cannot be written.
    """
    from lfd_nemo.reward import RewardFunction

    _, pq = _pa()
    if ray is not None:
        from lfd_nemo.ray_backend import import_ray

        import_ray()  # a missing extra fails now, before anything is labelled
    spec_path, root = Path(spec_path), Path(dataset)
    ds = LeRobotDataset.open(root)
    if episodes is not None and len(set(episodes)) != len(episodes):
        raise InputError(f"episodes {list(episodes)} name an episode twice: list each once")
    eps = sorted(ds.episodes(camera, episodes), key=lambda ep: ep.index)  # episode, frame order
    out = Path(output) if output is not None else ds.root / DEFAULT_OUTPUT
    rf = rf if rf is not None else RewardFunction.from_spec(spec_path)
    graph = getattr(getattr(rf, "graph", None), "path", None)
    key = run_key(spec_path, ds.root, camera, graph)
    parts = parts_dir(out) / key
    check_folder(parts, what="label parts folder")
    if on_start is not None:
        on_start(sum(ep.length for ep in eps))
    tick = on_frames or (lambda n: None)
    tables: dict[int, Any] = {}
    try:
        for ep in eps:
            table = _read_part(_part_path(parts, ep), ep.length)
            if table is not None:
                tables[ep.index] = table
                tick(ep.length)
        resumed = len(tables)
        todo = [ep for ep in eps if ep.index not in tables]
        if ray is not None:
            from lfd_nemo.ray_label import label_on_ray

            done = label_on_ray(spec_path, ds, camera, todo, max(1, int(batch)), rf, ray, tick)
        else:
            done = ((ep, _episode_table(rf, ep, ds.fps, max(1, int(batch)), tick)) for ep in todo)
        for ep, table in done:  # each finished episode is kept at once
            part = _part_path(parts, ep)
            with atomic_target(part, what="label part") as tmp:
                try:
                    pq.write_table(table, tmp)
                except OSError as err:  # pyarrow's message names no path
                    raise output_error(part, err, "label part") from None
            tables[ep.index] = table
    except InputError:
        if not any(parts_dir(out).rglob("*.parquet")):  # nothing to resume: leave no folder
            shutil.rmtree(parts_dir(out), ignore_errors=True)
        raise
    tables_in_order = [tables[ep.index] for ep in eps]
    _write_sidecar(tables_in_order, out, spec_path, ds, camera)
    if not keep_parts:
        remove_parts(out)
    n = sum(t.num_rows for t in tables_in_order)
    logger.debug("labelled %d frames of %d episodes -> %s (%d kept)", n, len(eps), out, resumed)
    return LabelResult(output=out, frames=n, episodes=len(eps), resumed=resumed)


def _write_sidecar(tables: list, out: Path, spec: Path, ds: LeRobotDataset, camera: str) -> None:
    pa, pq = _pa()
    table = pa.concat_tables(tables) if tables else None
    if table is None:
        raise InputError(f"LeRobot dataset '{ds.root}' has no episodes to label")
    meta = {
        b"lfd_nemo.reward_spec": str(spec.resolve()).encode(),
        b"lfd_nemo.dataset": str(ds.root).encode(),
        b"lfd_nemo.camera": camera.encode(),
    }
    table = table.replace_schema_metadata(meta)
    with atomic_target(out, what="reward parquet") as tmp:
        try:
            pq.write_table(table, tmp)
        except OSError as err:
            raise output_error(out, err, "reward parquet") from None


# --------------------------------------------------------------------------------------------
# a dataset copy with next.reward / next.success / next.done

NEXT_FEATURES = {
    "next.reward": {"dtype": "float32", "shape": [1], "names": None},
    "next.success": {"dtype": "bool", "shape": [1], "names": None},
    "next.done": {"dtype": "bool", "shape": [1], "names": None},
}


def next_columns(labels: Any) -> dict[str, np.ndarray]:
    """``index`` -> next.* values from a sidecar table (sorted by ``index``).

    Returns:
        ``{"index": (N,) int64, "episode_index": (N,) int64, "next.reward": (N,) float32,
        "next.success": (N,) bool, "next.done": (N,) bool}``: per frame t the reward and
        success of frame t+1 of its episode; an episode's last frame keeps its own and is done.
    """
    idx = np.asarray(labels.column("index"), dtype=np.int64)
    ep = np.asarray(labels.column("episode_index"), dtype=np.int64)
    reward = np.asarray(labels.column("reward"), dtype=np.float64)
    success = np.asarray(labels.column("success"), dtype=bool)
    order = np.lexsort((idx, ep))
    idx, ep, reward, success = idx[order], ep[order], reward[order], success[order]
    last = np.append(ep[1:] != ep[:-1], True)  # (N,) the last frame of each episode
    nxt = np.where(last, np.arange(len(idx)), np.arange(len(idx)) + 1)
    nxt = np.minimum(nxt, len(idx) - 1)
    return {
        "index": idx,
        "episode_index": ep,
        "next.reward": reward[nxt].astype(np.float32),
        "next.success": success[nxt],
        "next.done": last,
    }


def write_labelled_copy(dataset: str | Path, sidecar: str | Path, out: str | Path) -> Path:
    """Copy a LeRobot dataset to `out` with ``next.reward``/``next.success``/``next.done``.

    Every frame parquet under ``data/`` gets the three columns (looked up by ``index``),
    ``meta/info.json`` declares them as features; ``meta/stats.json`` and v2.1's per-episode
    ``meta/episodes_stats.jsonl`` (each when present) get their statistics. Videos and the
    other metadata are copied unchanged. The copy is built in a temporary folder next to
    `out` and renamed into place, so `out` is whole or absent.

    Raises:
        InputError: `out` exists, or the sidecar does not cover every frame of the dataset.
    """
    pa, pq = _pa()
    ds = LeRobotDataset.open(dataset)
    out = Path(out)
    if out.exists():
        raise InputError(f"dataset copy '{out}' exists: give a new folder for the labelled copy")
    if out.resolve().is_relative_to(ds.root):
        raise InputError(
            f"dataset copy '{out}' lies inside the dataset '{ds.root}': choose a folder outside it"
        )
    cols = next_columns(pq.read_table(sidecar))
    lookup = {int(i): k for k, i in enumerate(cols["index"])}
    check_folder(out.parent, what="dataset copy folder")
    tmp = out.parent / f".{out.name}.{os.getpid()}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        shutil.copytree(ds.root, tmp, ignore=_sidecars_of(ds.root))
        for f in sorted((tmp / "data").rglob("*.parquet")):
            table = pq.read_table(f)
            idx = np.asarray(table.column("index"), dtype=np.int64)
            try:
                rows = np.array([lookup[int(i)] for i in idx], dtype=np.int64)
            except KeyError as err:
                raise InputError(
                    f"'{sidecar}' has no reward for frame index {err.args[0]} of '{dataset}': "
                    f"label every episode (no --episodes) before writing a copy"
                ) from None
            for name in NEXT_FEATURES:
                if name in table.column_names:
                    table = table.drop_columns([name])
                table = table.append_column(name, pa.array(cols[name][rows]))
            pq.write_table(table, f)
        _update_meta(tmp, cols)
        os.replace(tmp, out)
    except OSError as err:
        raise output_error(out, err, "dataset copy") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _sidecars_of(root: Path) -> Callable[[str, list[str]], list[str]]:
    """copytree's ignore: our own sidecar and its parts at the dataset root."""

    def ignore(folder: str, names: list[str]) -> list[str]:
        if Path(folder) != root:
            return []
        return [n for n in names if n == DEFAULT_OUTPUT or n.endswith(".parts")]

    return ignore


def _update_meta(root: Path, cols: dict[str, np.ndarray]) -> None:
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text(encoding="utf-8"))
    info["features"].update(NEXT_FEATURES)
    write_text_atomic(info_path, json.dumps(info, indent=4))
    stats_path = root / "meta" / "stats.json"
    if stats_path.is_file():
        stats = json.loads(stats_path.read_text(encoding="utf-8"))
        stats.update({name: _feature_stats(cols[name]) for name in NEXT_FEATURES})
        write_text_atomic(stats_path, json.dumps(stats, indent=4))
    # v2.1: LeRobot's loader aggregates its statistics from the per-episode ones
    episodes_path = root / "meta" / "episodes_stats.jsonl"
    if episodes_path.is_file():
        rows = []
        for line in episodes_path.read_text(encoding="utf-8").splitlines():
            if not line.strip():
                continue
            row = json.loads(line)
            mine = cols["episode_index"] == int(row["episode_index"])
            row.setdefault("stats", {}).update(
                {name: _feature_stats(cols[name][mine]) for name in NEXT_FEATURES}
            )
            rows.append(json.dumps(row))
        write_text_atomic(episodes_path, "".join(r + "\n" for r in rows))


def _feature_stats(values: np.ndarray) -> dict[str, list[float] | list[int]]:
    """LeRobot's statistics of a scalar feature: min, max, mean, std and count, as lists."""
    v = values.astype(np.float64)
    if not v.size:  # an episode the sidecar does not cover cannot be in a copy (checked)
        return {"min": [0.0], "max": [0.0], "mean": [0.0], "std": [0.0], "count": [0]}
    return {
        "min": [float(v.min())],
        "max": [float(v.max())],
        "mean": [float(v.mean())],
        "std": [float(v.std())],
        "count": [int(v.size)],
    }


__all__ = ["LabelResult", "label_dataset", "next_columns", "write_labelled_copy"]
