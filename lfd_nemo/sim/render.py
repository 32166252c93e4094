"""Rendering a `World`: RGB frames, the camera model, and per-frame ground truth.

Ground truth of one object in one frame (the contract of docs/architecture.md):
- `xy`: the projection of the object's body origin (inside one of its geoms) through the
  pinhole camera, in original pixels, x = column, y = row, origin at the top-left pixel's
  centre. Given for every frame, also when the object is hidden or out of view.
- `visible_fraction`: pixels of the object in the segmentation of the full scene divided by
  its pixels when rendered alone (same camera, every other geom hidden), both counted inside
  the frame; 0 when it has no pixels at all.
- `visible`: `visible_fraction >= VISIBLE_FRACTION` and at least `MIN_VISIBLE_PX` pixels,
  and `xy` inside the frame.
- `box`: [x0, y0, x1, y1], the min/max column and row of its visible pixels (inclusive), or
  None when none is visible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfd_nemo.sim.gl import import_mujoco, make_renderer
from lfd_nemo.sim.scene import BIN_OBJECTS, HEIGHT, TABLETOP_OBJECTS, WIDTH
from lfd_nemo.sim.world import World

VISIBLE_FRACTION = 0.25  # an object is visible when at least this share of it is unoccluded
MIN_VISIBLE_PX = 6  # ... and at least this many of its pixels are seen


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one frame for K objects (in the order of `World.spec.objects`).

    Attributes:
        xy: (K, 2) float64 px, projected body origins (x = column, y = row).
        visible: (K,) bool.
        visible_fraction: (K,) float64 in [0, 1].
        visible_px: (K,) int, visible pixel counts.
        box: K entries, [x0, y0, x1, y1] int px (inclusive) or None.
    """

    xy: np.ndarray
    visible: np.ndarray
    visible_fraction: np.ndarray
    visible_px: np.ndarray
    box: list[list[int] | None]


def project(world: World, points: np.ndarray) -> np.ndarray:
    """Project world points through the scene camera.

    Args:
        world: the scene (its current camera pose).
        points: (N, 3) float, metres, world frame.

    Returns:
        (N, 2) float64 pixels, x = column, y = row, origin at the top-left pixel's centre.
    """
    cam = world.camera_id
    pos = world.data.cam_xpos[cam]
    rot = world.data.cam_xmat[cam].reshape(3, 3)  # columns: camera axes in world
    pc = (np.asarray(points, float) - pos) @ rot  # (N, 3) in camera frame, looking along -z
    f = 0.5 * HEIGHT / np.tan(np.deg2rad(world.model.cam_fovy[cam]) / 2)  # px
    depth = np.maximum(-pc[:, 2], 1e-9)
    x = WIDTH / 2 + f * pc[:, 0] / depth - 0.5
    y = HEIGHT / 2 - f * pc[:, 1] / depth - 0.5
    return np.stack([x, y], axis=1)


def table_to_pixels(world: World, xy: np.ndarray, z: float = 0.0) -> np.ndarray:
    """(N, 2) table positions (m) at height `z` -> (N, 2) pixels."""
    xy = np.atleast_2d(np.asarray(xy, float))
    pts = np.concatenate([xy, np.full((len(xy), 1), z)], axis=1)
    return project(world, pts)


def pixels_to_table(world: World, px: np.ndarray, z: float = 0.0) -> np.ndarray:
    """(N, 2) pixels -> (N, 2) table positions (m) on the plane at height `z` (ray cast)."""
    px = np.atleast_2d(np.asarray(px, float))
    cam = world.camera_id
    pos = world.data.cam_xpos[cam]
    rot = world.data.cam_xmat[cam].reshape(3, 3)
    f = 0.5 * HEIGHT / np.tan(np.deg2rad(world.model.cam_fovy[cam]) / 2)
    dirs_c = np.stack(
        [
            (px[:, 0] + 0.5 - WIDTH / 2) / f,
            -(px[:, 1] + 0.5 - HEIGHT / 2) / f,
            -np.ones(len(px)),
        ],
        axis=1,
    )
    dirs = dirs_c @ rot.T  # (N, 3) world
    t = (z - pos[2]) / dirs[:, 2]
    return (pos[None, :2] + t[:, None] * dirs[:, :2]).astype(float)


class SceneRenderer:
    """Renders RGB frames and ground truth of a `World` (one GL context, reused).

    Args:
        world: the scene to render.
    """

    def __init__(self, world: World) -> None:
        mj = import_mujoco()
        self.world = world
        self._renderer = make_renderer(world.model, HEIGHT, WIDTH)
        self._opt_all = mj.MjvOption()
        self._opt_all.geomgroup[:] = 1
        names = TABLETOP_OBJECTS if world.spec.kind == "tabletop" else BIN_OBJECTS
        self._opt_alone = []
        for name in world.spec.objects:
            opt = mj.MjvOption()
            opt.geomgroup[:] = 0
            opt.geomgroup[names.index(name) + 1] = 1
            self._opt_alone.append(opt)
        # geom id -> index of its object in world.spec.objects, -1 for anything else
        m = world.model
        self._geom_obj = np.full(m.ngeom + 1, -1, dtype=np.int64)
        for k, name in enumerate(world.spec.objects):
            self._geom_obj[:-1][m.geom_bodyid == world.body_id[name]] = k
        self._geom_type = int(mj.mjtObj.mjOBJ_GEOM)

    def close(self) -> None:
        """Free the GL context."""
        self._renderer.close()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def rgb(self) -> np.ndarray:
        """The camera image, (HEIGHT, WIDTH, 3) uint8 RGB."""
        r = self._renderer
        r.disable_segmentation_rendering()
        r.update_scene(self.world.data, self.world.camera_id, self._opt_all)
        return r.render().copy()

    def _segment(self, opt: object) -> np.ndarray:
        """(H, W) int object index per pixel (-1: not an object)."""
        r = self._renderer
        r.update_scene(self.world.data, self.world.camera_id, opt)
        seg = r.render()
        ids = np.where(seg[..., 1] == self._geom_type, seg[..., 0], -1)
        return self._geom_obj[ids]  # ids == -1 indexes the trailing -1

    def segmentation(self) -> np.ndarray:
        """(HEIGHT, WIDTH) int64: index into `world.spec.objects` per pixel, -1 elsewhere."""
        self._renderer.enable_segmentation_rendering()
        try:
            return self._segment(self._opt_all)
        finally:
            self._renderer.disable_segmentation_rendering()

    def truth(self) -> FrameTruth:
        """Ground truth of the current frame (see the module docstring)."""
        w = self.world
        objs = w.spec.objects
        if not objs:
            return FrameTruth(
                np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0), np.zeros(0, int), []
            )
        xy = project(w, np.stack([w.object_pos(n) for n in objs]))
        self._renderer.enable_segmentation_rendering()
        try:
            full = self._segment(self._opt_all)
            counts = np.bincount(full.reshape(-1) + 1, minlength=len(objs) + 1)[1:]
            alone = np.array(
                [int((self._segment(opt) == k).sum()) for k, opt in enumerate(self._opt_alone)]
            )
        finally:
            self._renderer.disable_segmentation_rendering()
        frac = np.where(alone > 0, counts / np.maximum(alone, 1), 0.0).clip(0.0, 1.0)
        inside = (xy[:, 0] >= -0.5) & (xy[:, 0] <= WIDTH - 0.5)
        inside &= (xy[:, 1] >= -0.5) & (xy[:, 1] <= HEIGHT - 0.5)
        visible = (frac >= VISIBLE_FRACTION) & (counts >= MIN_VISIBLE_PX) & inside
        boxes: list[list[int] | None] = []
        for k in range(len(objs)):
            if counts[k] == 0:
                boxes.append(None)
                continue
            rows, cols = np.nonzero(full == k)
            boxes.append([int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max())])
        return FrameTruth(xy, visible, frac, counts, boxes)
