"""The bundled demo data: which videos exist, and rendering each to `.mp4` + ground-truth `.json`.

Each video is a `VideoJob` (path under the demo folder, scene, script). Its seed is
`base_seed * 1000 + job.index`, so one video can be re-rendered alone (`only=`) and gives
exactly the same ground truth as in a full run. Videos are H.264 (yuv420p) written through
imageio-ffmpeg's bundled ffmpeg; ground truth is JSON in the format of docs/architecture.md.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lfd_nemo.errors import InputError
from lfd_nemo.fileio import StagedFiles
from lfd_nemo.sim import scripts
from lfd_nemo.sim.render import VISIBLE_FRACTION, SceneRenderer, project
from lfd_nemo.sim.scene import BIN_OBJECTS, FPS, HEIGHT, TABLETOP_OBJECTS, WIDTH, SceneSpec
from lfd_nemo.sim.world import World

logger = logging.getLogger(__name__)

GT_SCHEMA = "lfd-nemo/ground-truth/1"
CRF = 23  # x264 constant rate factor: keeps all of demos/ well under 40 MB
CAMERA_JITTER_POS = 0.008  # m, uniform +- on the camera position, per video
CAMERA_JITTER_LOOKAT = 0.006  # m, uniform +- on the look-at point, per video
OBJECT_SECONDS = 75.0
HAND_ONLY_SECONDS = 50.0
REARRANGE_SECONDS = 60.0
BIN_OBJECT_SECONDS = 90.0
BIN_TEST_SECONDS = 50.0
NUM_DEMOS = 8


@dataclass(frozen=True)
class VideoJob:
    """One bundled video.

    Attributes:
        path: relative path of the `.mp4` under the demo folder, e.g. "cow_top/demo_01.mp4".
        scene: scene kind and the objects in it.
        script: what the hand/robot does (see `scripts.py`).
        index: stable number of the job, part of its seed.
        relation: for a relational task, ``(object, reference, offset (2,) m on the table)``:
            the demo puts `object` that far from `reference` (written into the ground truth).
    """

    path: str
    scene: SceneSpec
    script: scripts.Script
    index: int
    relation: tuple[str, str, tuple[float, float]] | None = None

    @property
    def name(self) -> str:
        """The path without `.mp4`, as `--only` takes it (e.g. "objects/cow")."""
        return self.path.removesuffix(".mp4")

    def seed(self, base_seed: int) -> int:
        """The seed of this video for a given base seed."""
        return base_seed * 1000 + self.index


def all_jobs() -> list[VideoJob]:
    """Every bundled video, in rendering order."""
    top, bin_ = TABLETOP_OBJECTS, BIN_OBJECTS
    jobs: list[VideoJob] = []

    def add(path: str, scene: SceneSpec, script: scripts.Script, relation=None) -> None:
        jobs.append(VideoJob(path, scene, script, len(jobs), relation))

    for name in top:
        add(
            f"objects/{name}.mp4",
            SceneSpec("tabletop", (name,)),
            scripts.object_video(OBJECT_SECONDS),
        )
    add(
        "objects/hand_only.mp4",
        SceneSpec("tabletop", ()),
        scripts.hand_only_video(HAND_ONLY_SECONDS),
    )
    add(
        "test/rearrange.mp4", SceneSpec("tabletop", top), scripts.rearrange_video(REARRANGE_SECONDS)
    )
    for i in range(NUM_DEMOS):
        add(f"cow_top/demo_{i + 1:02d}.mp4", SceneSpec("tabletop", top), scripts.cow_top_demo())
    for i in range(NUM_DEMOS):
        add(
            f"all_top_left/demo_{i + 1:02d}.mp4",
            SceneSpec("tabletop", top),
            scripts.all_top_left_demo(),
        )
    for name in bin_:
        add(
            f"bin/objects/{name}.mp4",
            SceneSpec("bin", (name,)),
            scripts.bin_sweep_video(BIN_OBJECT_SECONDS),
        )
    add("bin/test/sweep.mp4", SceneSpec("bin", bin_), scripts.bin_sweep_video(BIN_TEST_SECONDS))
    # appended last: the seeds of the videos above stay as they were (a seed is the job index)
    for i in range(NUM_DEMOS):
        add(
            f"cow_right_of_cube/demo_{i + 1:02d}.mp4",
            SceneSpec("tabletop", top),
            scripts.cow_right_of_cube_demo(),
            ("cow", "cube", tuple(float(v) for v in scripts.COW_RIGHT_OF_CUBE)),
        )
    return jobs


def select_jobs(only: Sequence[str] | None = None) -> list[VideoJob]:
    """The jobs named by `only` (a video name like "cow_top/demo_01" or a folder like
    "cow_top"); all of them when `only` is empty.

    Raises:
        InputError: a name matches no video.
    """
    jobs = all_jobs()
    if not only:
        return jobs
    chosen: list[VideoJob] = []
    for sel in only:
        sel = sel.strip("/").removesuffix(".mp4")
        hits = [j for j in jobs if j.name == sel or j.name.startswith(sel + "/")]
        if not hits:
            folders = sorted({j.name.rsplit("/", 1)[0] for j in jobs})
            raise InputError(
                f"no bundled video named {sel!r}: use a name like 'cow_top/demo_01' or one of "
                f"the folders {', '.join(folders)}"
            )
        chosen += [j for j in hits if j not in chosen]
    return chosen


def make_world(job: VideoJob, seed: int) -> tuple[World, np.random.Generator]:
    """A fresh world for `job` with its per-video camera jitter, and the script's generator."""
    rng = np.random.default_rng(seed)
    offset = np.concatenate(
        [
            rng.uniform(-CAMERA_JITTER_POS, CAMERA_JITTER_POS, 3),
            rng.uniform(-CAMERA_JITTER_LOOKAT, CAMERA_JITTER_LOOKAT, 3),
        ]
    )
    return World(job.scene, camera_offset=offset), rng


class _Mp4Writer:
    """H.264 mp4 through imageio-ffmpeg's bundled ffmpeg (OpenCV's wheels only write mp4v)."""

    def __init__(self, path: Path) -> None:
        try:
            import imageio_ffmpeg
        except ImportError:
            raise InputError(
                "imageio-ffmpeg is not installed: install the 'sim' extra: pip install -e '.[sim]'"
            ) from None
        self._gen = imageio_ffmpeg.write_frames(
            str(path),
            (WIDTH, HEIGHT),
            fps=FPS,
            codec="libx264",
            pix_fmt_out="yuv420p",
            quality=None,
            macro_block_size=16,
            # the format by name: the file is a temporary one (fileio.StagedFiles), no .mp4
            output_params=["-crf", str(CRF), "-preset", "slow", "-threads", "1", "-f", "mp4"],
            ffmpeg_log_level="error",
        )
        self._gen.send(None)

    def write(self, frame: np.ndarray) -> None:
        self._gen.send(np.ascontiguousarray(frame))

    def close(self) -> None:
        self._gen.close()


def render_video(
    job: VideoJob,
    out_dir: Path,
    base_seed: int = 0,
    ground_truth_only: bool = False,
    on_frame: Callable[[int], None] | None = None,
) -> Path:
    """Render one video (`.mp4`, unless `ground_truth_only`) and its ground truth `.json`.

    Args:
        job: the video.
        out_dir: the demo folder; the files go to `out_dir / job.path` (and `.json`).
        base_seed: the base seed (the video's seed is `job.seed(base_seed)`).
        ground_truth_only: skip RGB rendering and encoding (same ground truth, much faster).
        on_frame: called with the number of frames done after each frame.

    Returns:
        The path of the ground-truth JSON.
    """
    seed = job.seed(base_seed)
    world, rng = make_world(job, seed)
    mp4 = out_dir / job.path
    mp4.parent.mkdir(parents=True, exist_ok=True)
    objs = job.scene.objects
    xy: list[list[list[float]]] = [[] for _ in objs]
    vis: list[list[bool]] = [[] for _ in objs]
    frac: list[list[float]] = [[] for _ in objs]
    box: list[list[list[int] | None]] = [[] for _ in objs]
    held: list[list[bool]] = [[] for _ in objs]
    hand_xy: list[list[float]] = []
    # the video and its ground truth land together (renamed at the end of the block), or
    # neither: an interrupted render leaves the previous pair and no temporary file
    with StagedFiles(f"demo video '{job.path}'") as stage:
        writer = None if ground_truth_only else _Mp4Writer(stage.path(mp4))
        renderer = SceneRenderer(world)
        n = 0
        try:
            for target in job.script(world, rng):
                world.step_frame(target)
                if writer is not None:
                    writer.write(renderer.rgb())
                t = renderer.truth()
                for k, name in enumerate(objs):
                    xy[k].append([round(float(v), 3) for v in t.xy[k]])
                    vis[k].append(bool(t.visible[k]))
                    frac[k].append(round(float(t.visible_fraction[k]), 4))
                    box[k].append(t.box[k])
                    held[k].append(world.held == name)
                hand_xy.append(
                    [round(float(v), 3) for v in project(world, world.hand_pos[None])[0]]
                )
                n += 1
                if on_frame is not None:
                    on_frame(n)
        finally:
            renderer.close()
            if writer is not None:
                writer.close()
        gt = {
            "schema": GT_SCHEMA,
            "video": mp4.name,
            "fps": FPS,
            "frame_size": {"width": WIDTH, "height": HEIGHT},
            "num_frames": n,
            "seed": seed,
            "scene": job.scene.kind,
            "visible_rule": f"visible_fraction >= {VISIBLE_FRACTION}, >= 6 px, centre in frame",
            "camera": {
                "pos": [round(float(v), 6) for v in world.camera_pos],
                "lookat": [round(float(v), 6) for v in world.camera_lookat],
                "fovy_deg": float(world.model.cam_fovy[world.camera_id]),
            },
            "objects": {
                name: {
                    "xy": xy[k],
                    "visible": vis[k],
                    "visible_fraction": frac[k],
                    "box": box[k],
                    "held": held[k],
                }
                for k, name in enumerate(objs)
            },
            "hand": {"xy": hand_xy},
        }
        if job.relation is not None:
            gt["relation"] = _relation(job, world, xy, objs)
        json_path = mp4.with_suffix(".json")
        text = json.dumps(gt, separators=(",", ":")) + "\n"
        stage.path(json_path).write_text(text, encoding="utf-8")
    logger.debug("rendered %s: %d frames, seed %d", job.path, n, seed)
    return json_path


def _relation(job: VideoJob, world: World, xy: list, objs: Sequence[str]) -> dict:
    """The true relation of a relational demo: the script's offset and where it ended up."""
    assert job.relation is not None
    obj, ref, offset = job.relation
    a, b = objs.index(obj), objs.index(ref)
    table = world.object_pos(obj)[:2] - world.object_pos(ref)[:2]
    return {
        "object": obj,
        "relative_to": ref,
        "offset_m": [round(v, 6) for v in offset],  # what the hand aims for, table x / y
        "last_offset_m": [round(float(v), 4) for v in table],  # where it was put
        "last_offset_px": [round(xy[a][-1][k] - xy[b][-1][k], 3) for k in (0, 1)],
    }


def render_demos(
    out_dir: Path,
    base_seed: int = 0,
    only: Sequence[str] | None = None,
    ground_truth_only: bool = False,
    on_video: Callable[[VideoJob], None] | None = None,
    on_frame: Callable[[int], None] | None = None,
) -> list[Path]:
    """Render the bundled demo videos (all, or those named in `only`) into `out_dir`.

    Returns:
        The ground-truth JSON paths written, in rendering order.
    """
    out = []
    for job in select_jobs(only):
        if on_video is not None:
            on_video(job)
        out.append(render_video(job, Path(out_dir), base_seed, ground_truth_only, on_frame))
    return out
