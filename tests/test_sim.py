"""The MuJoCo demo world: camera model, ground truth against segmentation, GL errors."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

from lfd_nemo.errors import InputError  # noqa: E402
from lfd_nemo.sim.render import (  # noqa: E402
    VISIBLE_FRACTION,
    SceneRenderer,
    pixels_to_table,
    project,
    table_to_pixels,
)
from lfd_nemo.sim.scene import HEIGHT, REST_Z, TABLETOP_OBJECTS, WIDTH, SceneSpec  # noqa: E402
from lfd_nemo.sim.world import World  # noqa: E402

LAYOUT = {
    "cable": (-0.15, 0.20),
    "cow": (0.00, 0.05),
    "cube": (0.16, 0.22),
    "marker": (-0.14, -0.08),
    "phone": (0.15, -0.07),
}


@pytest.fixture(scope="module")
def tabletop() -> tuple[World, SceneRenderer]:
    try:
        world = World(SceneSpec("tabletop", TABLETOP_OBJECTS))
        renderer = SceneRenderer(world)
    except InputError as err:  # pragma: no cover - machines without EGL/OSMesa
        pytest.skip(f"no GL backend: {err}")
    yield world, renderer
    renderer.close()


def _reset(world: World) -> None:
    for k, (name, xy) in enumerate(LAYOUT.items()):
        world.place(name, xy, 0.4 * k)
    world.release()
    world.step_frame(np.array([0.42, -0.18, 0.30]))  # hand out of view
    world.settle(0.3)


def _on_own_pixels(seg: np.ndarray, xy: np.ndarray, k: int) -> bool:
    col, row = int(round(xy[0])), int(round(xy[1]))
    return bool(seg[row, col] == k)


@pytest.mark.parametrize(("px", "py"), [(160.0, 120.0), (3.0, 200.0), (316.0, 10.0), (40.0, 60.0)])
def test_table_pixel_round_trip(tabletop, px: float, py: float) -> None:
    world, _ = tabletop
    xy = pixels_to_table(world, np.array([[px, py]]))
    back = table_to_pixels(world, xy)
    np.testing.assert_allclose(back, [[px, py]], atol=1e-6)


def test_projection_centre_pixel_is_the_optical_axis(tabletop) -> None:
    world, _ = tabletop
    cam = world.camera_id
    ahead = world.data.cam_xpos[cam] - 0.5 * world.data.cam_xmat[cam].reshape(3, 3)[:, 2]
    x, y = project(world, ahead[None])[0]
    # the optical axis passes between the four central pixels (W/2 - 0.5, H/2 - 0.5)
    assert x == pytest.approx(WIDTH / 2 - 0.5, abs=1e-6)
    assert y == pytest.approx(HEIGHT / 2 - 0.5, abs=1e-6)


def test_unoccluded_objects_truth_on_their_own_pixels(tabletop) -> None:
    world, renderer = tabletop
    _reset(world)
    truth = renderer.truth()
    seg = renderer.segmentation()
    for k, name in enumerate(world.spec.objects):
        assert truth.visible[k], name
        # ~1: a resting object sinks a fraction of a mm into the table (soft contact),
        # which can hide one or two of its boundary pixels
        assert truth.visible_fraction[k] > 0.98, name
        assert _on_own_pixels(seg, truth.xy[k], k), name
        x0, y0, x1, y1 = truth.box[k]
        assert x0 <= truth.xy[k][0] <= x1 and y0 <= truth.xy[k][1] <= y1, name
        assert truth.visible_px[k] == int((seg == k).sum())


def test_hand_over_object_makes_it_invisible(tabletop) -> None:
    world, renderer = tabletop
    _reset(world)
    k = world.spec.objects.index("cube")
    cube = world.object_pos("cube")
    cam = world.data.cam_xpos[world.camera_id]
    # put the palm on the line of sight, 60% of the way from the camera to the cube
    palm_centre = cam + 0.6 * (cube - cam)
    quat = world.hand_quat(palm_centre)
    offset = np.zeros(3)
    world._mj.mju_rotVecQuat(offset, np.array([-0.060, 0.0, 0.036]), quat)
    world.step_frame(palm_centre - offset)
    truth = renderer.truth()
    assert truth.visible_fraction[k] < VISIBLE_FRACTION
    assert not truth.visible[k]
    # the others are untouched and still on their own pixels
    seg = renderer.segmentation()
    for j, name in enumerate(world.spec.objects):
        if name != "cube" and truth.visible_fraction[j] > 0.99:
            assert _on_own_pixels(seg, truth.xy[j], j), name


@pytest.mark.parametrize(("px", "py"), [(7.0, 130.0), (312.0, 150.0), (160.0, 8.0), (150.0, 233.0)])
def test_truth_near_frame_edges(tabletop, px: float, py: float) -> None:
    world, renderer = tabletop
    _reset(world)
    k = world.spec.objects.index("cube")
    xy = pixels_to_table(world, np.array([[px, py]]), z=REST_Z["cube"])[0]
    world.place("cube", (xy[0], xy[1]), 0.0)
    truth = renderer.truth()
    seg = renderer.segmentation()
    assert truth.xy[k] == pytest.approx([px, py], abs=0.5)
    assert truth.visible[k]
    assert _on_own_pixels(seg, truth.xy[k], k)


def test_object_centre_outside_the_frame_is_not_visible(tabletop) -> None:
    world, renderer = tabletop
    _reset(world)
    k = world.spec.objects.index("cube")
    xy = pixels_to_table(world, np.array([[-4.0, 120.0]]), z=REST_Z["cube"])[0]
    world.place("cube", (xy[0], xy[1]), 0.0)
    truth = renderer.truth()
    assert truth.xy[k][0] < -0.5
    assert truth.visible_px[k] > 0  # part of it is in the frame ...
    assert truth.box[k] is not None and truth.box[k][0] == 0
    assert not truth.visible[k]  # ... but its centre is not


def test_grasped_object_follows_the_hand(tabletop) -> None:
    world, _ = tabletop
    _reset(world)
    from lfd_nemo.sim import motion

    rng = np.random.default_rng(0)
    for target in motion.pick(world, "cube", rng):
        world.step_frame(target)
    assert world.held == "cube"
    start = world.object_pos("cube")
    goal = np.array([-0.05, 0.25])
    for target in motion.carry_and_place(world, goal, rng):
        world.step_frame(target)
    assert world.held is None
    world.settle(0.5)
    end = world.object_pos("cube")
    assert np.linalg.norm(end[:2] - goal) < 0.01
    assert np.linalg.norm(end[:2] - start[:2]) > 0.05
    assert end[2] == pytest.approx(REST_Z["cube"], abs=0.003)  # resting on the table


def test_forearm_reaches_out_of_the_frame(tabletop) -> None:
    world, _ = tabletop
    _reset(world)
    world.step_frame(np.array([-0.2, 0.25, 0.08]))  # the far corner of the workspace
    mj = world._mj
    g = mj.mj_name2id(world.model, mj.mjtObj.mjOBJ_GEOM, "forearm_g")
    centre = world.data.geom_xpos[g]
    axis = world.data.geom_xmat[g].reshape(3, 3)[:, 2]
    half = world.model.geom_size[g][1]
    ends = project(world, np.stack([centre - half * axis, centre + half * axis]))
    inside = (ends[:, 0] >= 0) & (ends[:, 0] < WIDTH) & (ends[:, 1] >= 0) & (ends[:, 1] < HEIGHT)
    assert sorted(inside.tolist()) == [False, True]  # from the wrist in view to beyond the edge


def _run_cli(env_updates: dict[str, str | None], tmp_path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    for key, value in env_updates.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    code = "import sys; from lfd_nemo.cli import main; sys.exit(main(sys.argv[1:]))"
    args = ["-q", "render-demos", str(tmp_path), "--only", "cow_top/demo_01", "--ground-truth-only"]
    return subprocess.run(
        [sys.executable, "-c", code, *args], env=env, capture_output=True, text=True, timeout=120
    )


@pytest.mark.parametrize(
    "env",
    [
        {"MUJOCO_GL": "bogus", "DISPLAY": None},
        {"MUJOCO_GL": "glfw", "DISPLAY": None},  # no display: no GL context
    ],
)
def test_no_gl_backend_is_a_one_line_input_error(env, tmp_path) -> None:
    proc = _run_cli(env, tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "OpenGL" in lines[0] and "MUJOCO_GL" in lines[0]
    assert "Traceback" not in proc.stderr
