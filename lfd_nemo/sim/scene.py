"""MJCF of the two demo scenes: the tabletop (section IV-B) and the bin (section IV-C).

All lengths are metres, the table top is the plane z = 0, world x points to the right of the
image and world y away from the camera. Each object is one free body whose frame origin lies
inside one of its geoms, so the projected origin (the ground-truth point) always falls on the
object's own pixels when it is unoccluded. Object k's geoms are in geom group k + 1 (groups
1..5) and everything else in group 0: the ground truth renders one object alone by switching
groups (see `render.py`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lfd_nemo.sim.gl import import_mujoco

TABLETOP_OBJECTS: tuple[str, ...] = ("cable", "cow", "cube", "marker", "phone")
BIN_OBJECTS: tuple[str, ...] = ("ball", "bottle", "bowl", "cup", "big_bowl")

# Camera: fixed, looking down at the table at about 45 degrees from the front.
CAMERA_POS = (0.0, -0.40, 0.56)  # m
CAMERA_LOOKAT = (0.0, 0.06, 0.0)  # m
CAMERA_FOVY = 45.0  # degrees
WIDTH, HEIGHT = 320, 240  # px
FPS = 15.0  # frames per second

# Where objects are placed and carried (table coordinates, m); all of it is in view.
WORKSPACE_X = (-0.25, 0.25)
WORKSPACE_Y = (-0.14, 0.32)

# Half-heights of each object's origin above the table when resting (m).
REST_Z = {
    "cable": 0.006,
    "cow": 0.042,
    "cube": 0.022,
    "marker": 0.010,
    "phone": 0.006,
    "ball": 0.028,
    "bottle": 0.024,
    "bowl": 0.015,
    "cup": 0.030,
    "big_bowl": 0.018,
}

# Height of each object's top above its origin (m): where the hand's fingers rest.
TOP_Z = {"cable": 0.006, "cow": 0.020, "cube": 0.022, "marker": 0.011, "phone": 0.007}

# Footprint radius of each object (m), for placing objects apart.
RADIUS = {
    "cable": 0.055,
    "cow": 0.055,
    "cube": 0.035,
    "marker": 0.055,
    "phone": 0.050,
    "ball": 0.030,
    "bottle": 0.060,
    "bowl": 0.045,
    "cup": 0.040,
    "big_bowl": 0.065,
}

SKIN = "0.87 0.67 0.55 1"


@dataclass(frozen=True)
class SceneSpec:
    """What a video's scene contains.

    Attributes:
        kind: "tabletop" or "bin".
        objects: names of the objects present, a subset of the scene's five.
    """

    kind: str
    objects: tuple[str, ...]


def look_at_quat(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """MuJoCo camera quaternion (w, x, y, z) that looks from `pos` at `target`, world z up.

    A MuJoCo camera looks along its local -z with local y up in the image.
    """
    fwd = np.asarray(target, float) - np.asarray(pos, float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    rot = np.stack([right, up, -fwd], axis=1)  # columns: camera x, y, z in world
    quat = np.zeros(4)
    import_mujoco().mju_mat2Quat(quat, rot.reshape(-1))
    return quat


def _tabletop_object(name: str, group: int) -> str:
    g = f'group="{group}"'
    fr = 'friction="0.9 0.01 0.001" condim="4"'
    if name == "cube":
        return (
            f'<geom name="cube_g" type="box" size=".022 .022 .022" rgba=".85 .12 .12 1" '
            f'mass=".05" {fr} {g}/>'
        )
    if name == "marker":
        return (
            f'<geom name="marker_barrel" type="cylinder" size=".010 .042" euler="0 90 0" '
            f'rgba=".10 .25 .85 1" mass=".015" {fr} {g}/>'
            f'<geom name="marker_cap" type="cylinder" size=".011 .016" pos=".056 0 0" '
            f'euler="0 90 0" rgba=".95 .95 .95 1" mass=".004" {fr} {g}/>'
        )
    if name == "phone":
        return (
            f'<geom name="phone_case" type="box" size=".040 .021 .006" rgba=".95 .55 .10 1" '
            f'mass=".08" {fr} {g}/>'
            f'<geom name="phone_screen" type="box" size=".034 .017 .0008" pos="0 0 .0062" '
            f'rgba=".05 .07 .12 1" contype="0" conaffinity="0" mass="0.001" {g}/>'
        )
    if name == "cow":
        s = [
            f'<geom name="cow_body" type="box" size=".040 .021 .018" rgba=".96 .96 .94 1" '
            f'mass=".05" {fr} {g}/>',
            f'<geom name="cow_head" type="box" size=".015 .014 .014" pos=".050 0 .012" '
            f'rgba=".96 .96 .94 1" mass=".008" {fr} {g}/>',
            f'<geom name="cow_snout" type="box" size=".006 .011 .007" pos=".067 0 .006" '
            f'rgba=".95 .60 .65 1" mass=".001" {fr} {g}/>',
            f'<geom name="cow_spot1" type="box" size=".014 .012 .001" pos="-.012 .004 .0185" '
            f'rgba=".08 .08 .08 1" contype="0" conaffinity="0" mass=".0001" {g}/>',
            f'<geom name="cow_spot2" type="box" size=".009 .008 .001" pos=".020 -.008 .0185" '
            f'rgba=".08 .08 .08 1" contype="0" conaffinity="0" mass=".0001" {g}/>',
            f'<geom name="cow_spot3" type="box" size=".010 .001 .008" pos="-.005 -.0212 .002" '
            f'rgba=".08 .08 .08 1" contype="0" conaffinity="0" mass=".0001" {g}/>',
        ]
        for i, (lx, ly) in enumerate([(0.028, 0.014), (0.028, -0.014), (-0.028, 0.014),
                                      (-0.028, -0.014)]):  # fmt: skip
            s.append(
                f'<geom name="cow_leg{i}" type="cylinder" size=".006 .012" '
                f'pos="{lx} {ly} -.030" rgba=".96 .96 .94 1" mass=".003" {fr} {g}/>'
            )
        return "".join(s)
    if name == "cable":
        # A gently S-bent cable of capsules in the table plane; the origin is in the middle
        # segment. A metal USB plug at one end.
        pts = []
        for t in np.linspace(-1.0, 1.0, 8):
            pts.append((0.05 * t, 0.022 * math.sin(math.pi * t)))
        s = []
        for i in range(len(pts) - 1):
            (x0, y0), (x1, y1) = pts[i], pts[i + 1]
            s.append(
                f'<geom name="cable_seg{i}" type="capsule" size=".0055" '
                f'fromto="{x0:.4f} {y0:.4f} 0 {x1:.4f} {y1:.4f} 0" rgba=".12 .12 .13 1" '
                f'mass=".004" {fr} {g}/>'
            )
        x1, y1 = pts[-1]
        s.append(
            f'<geom name="cable_plug" type="box" size=".011 .0065 .0045" '
            f'pos="{x1 + 0.010:.4f} {y1:.4f} 0" rgba=".75 .76 .78 1" mass=".003" {fr} {g}/>'
        )
        return "".join(s)
    raise ValueError(f"unknown tabletop object {name!r}")


def _bowl_mesh(name: str, r_top: float, r_bottom: float, height: float, wall: float) -> str:
    """A bowl as a surface of revolution (outer wall, rim, inner wall, floor).

    The origin is at mid-height on the axis."""
    n = 24
    profile = [  # (radius, z) from the outer bottom up and down the inside
        (r_bottom, 0.0),
        (r_top, height),
        (r_top - wall, height),
        (r_bottom - wall, wall),
        (0.001, wall),
    ]
    verts = []
    for r, z in profile:
        for k in range(n):
            a = 2 * math.pi * k / n
            verts.append((r * math.cos(a), r * math.sin(a), z - height / 2))
    faces = []
    for j in range(len(profile) - 1):
        for k in range(n):
            a, b = j * n + k, j * n + (k + 1) % n
            c, d = a + n, b + n
            faces += [(a, b, d), (a, d, c)]
    base = len(verts)
    verts.append((0.0, 0.0, -height / 2))
    for k in range(n):
        faces.append((base, (k + 1) % n, k))
    vs = " ".join(f"{x:.4f} {y:.4f} {z:.4f}" for x, y, z in verts)
    fs = " ".join(f"{a} {b} {c}" for a, b, c in faces)
    return f'<mesh name="{name}" inertia="convex" vertex="{vs}" face="{fs}"/>'


def _bin_object(name: str, group: int) -> str:
    g = f'group="{group}"'
    fr = 'friction="0.6 0.01 0.001" condim="4"'
    nocol = 'contype="0" conaffinity="0" mass="0.0001"'
    if name == "ball":
        return (
            f'<geom name="ball_g" type="sphere" size=".028" rgba=".10 .30 .90 1" mass=".04" '
            f"{fr} {g}/>"
        )
    if name == "bottle":
        return (
            f'<geom name="bottle_body" type="cylinder" size=".024 .040" euler="0 90 0" '
            f'rgba=".10 .65 .20 1" mass=".06" {fr} {g}/>'
            f'<geom name="bottle_neck" type="capsule" size=".010 .012" pos=".055 0 0" '
            f'euler="0 90 0" rgba=".10 .55 .18 1" mass=".005" {fr} {g}/>'
            f'<geom name="bottle_cap" type="cylinder" size=".011 .005" pos=".074 0 0" '
            f'euler="0 90 0" rgba=".92 .92 .92 1" mass=".002" {fr} {g}/>'
        )
    if name == "bowl":
        return (
            f'<geom name="bowl_g" type="mesh" mesh="bowl_mesh" rgba=".15 .45 .95 1" '
            f'mass=".04" {fr} {g}/>'
        )
    if name == "cup":
        return (
            f'<geom name="cup_body" type="cylinder" size=".025 .030" rgba=".55 .15 .70 1" '
            f'mass=".04" {fr} {g}/>'
            f'<geom name="cup_inside" type="cylinder" size=".020 .001" pos="0 0 .0295" '
            f'rgba=".30 .06 .38 1" {nocol} {g}/>'
            f'<geom name="cup_handle" type="capsule" size=".005" '
            f'fromto=".024 0 .016 .038 0 .004" rgba=".55 .15 .70 1" mass=".003" {fr} {g}/>'
            f'<geom name="cup_handle2" type="capsule" size=".005" '
            f'fromto=".038 0 .004 .038 0 -.012" rgba=".55 .15 .70 1" mass=".003" {fr} {g}/>'
            f'<geom name="cup_handle3" type="capsule" size=".005" '
            f'fromto=".038 0 -.012 .024 0 -.020" rgba=".55 .15 .70 1" mass=".003" {fr} {g}/>'
        )
    if name == "big_bowl":
        return (
            f'<geom name="big_bowl_g" type="mesh" mesh="big_bowl_mesh" '
            f'rgba=".45 .10 .55 1" mass=".08" {fr} {g}/>'
        )
    raise ValueError(f"unknown bin object {name!r}")


def _hand_bodies() -> str:
    """A skin-coloured hand (mocap) and its forearm (mocap, aimed at an off-screen shoulder).

    Hand frame: origin at the grip point (where a held object's centre sits), x along the
    fingers (away from the arm), z up. Hand geoms do not collide: objects are moved only by
    grasping (kinematic attachment in `world.py`) and rest on the table with real contacts.
    """
    col = f'contype="0" conaffinity="0" rgba="{SKIN}" group="0"'
    fingers = []
    for i, (fy, length) in enumerate([(0.025, 0.048), (0.008, 0.058), (-0.009, 0.055),
                                      (-0.025, 0.044)]):  # fmt: skip
        x0, z0 = -0.022, 0.030
        x1, z1 = x0 + length * 0.90, z0 - length * 0.40
        fingers.append(
            f'<geom name="finger{i}" type="capsule" size=".0080" '
            f'fromto="{x0} {fy} {z0} {x1:.4f} {fy} {z1:.4f}" {col}/>'
        )
    return (
        '<body name="hand" mocap="true" pos="0 -0.6 0.3">'
        f'<geom name="palm" type="box" size=".042 .037 .011" pos="-.060 0 .036" '
        f'euler="0 -8 0" {col}/>'
        + "".join(fingers)
        + f'<geom name="thumb" type="capsule" size=".010" fromto="-.070 .036 .030 -.030 .056 '
        f'.016" {col}/>'
        f'<geom name="wrist" type="capsule" size=".026" fromto="-.100 0 .040 -.125 0 .047" '
        f"{col}/>"
        "</body>"
        '<body name="forearm" mocap="true" pos="0 -0.6 0.4">'
        f'<geom name="forearm_g" type="capsule" size=".030" fromto="0 0 0 0 0 .70" {col}/>'
        "</body>"
    )


def _robot_bodies() -> str:
    """A simple grey robot gripper and its arm link (visual only).

    The gripper is a free body with real contacts, pulled by a soft weld to a mocap target
    ("hand") and gravity-compensated: it pushes objects but cannot crush them into the walls
    with unbounded force (a mocap body with contacts would launch squeezed objects).
    """
    grey = 'rgba=".55 .57 .60 1"'
    dark = 'rgba=".20 .21 .23 1"'
    fr = 'friction=".5 .01 .001" group="0"'
    return (
        '<body name="hand" mocap="true" pos="0 0.30 0.25"/>'
        '<body name="gripper" pos="0 0.30 0.25" gravcomp="1"><freejoint name="gripper_joint"/>'
        f'<geom name="gripper_base" type="box" size=".030 .045 .012" pos="0 0 .045" {grey} '
        f'mass=".3" {fr}/>'
        f'<geom name="finger_l" type="box" size=".012 .008 .025" pos="0 .036 .010" {dark} '
        f'mass=".05" {fr}/>'
        f'<geom name="finger_r" type="box" size=".012 .008 .025" pos="0 -.036 .010" {dark} '
        f'mass=".05" {fr}/>'
        f'<geom name="wrist" type="cylinder" size=".022 .025" pos="0 0 .080" {grey} '
        'contype="0" conaffinity="0" mass=".1" group="0"/>'
        "</body>"
        '<body name="forearm" mocap="true" pos="0 0 0.4">'
        f'<geom name="forearm_g" type="capsule" size=".030" fromto="0 0 0 0 0 .60" {grey} '
        'contype="0" conaffinity="0" group="0"/>'
        "</body>"
    )


ROBOT_EQUALITY = (
    '<equality><weld name="gripper_weld" body1="hand" body2="gripper" solref="0.03 1" '
    'solimp="0.9 0.95 0.001"/></equality>'
)


def build_mjcf(spec: SceneSpec) -> str:
    """The MJCF (XML string) of a scene with the given objects, hand/arm and camera."""
    if spec.kind not in ("tabletop", "bin"):
        raise ValueError(f"unknown scene kind {spec.kind!r}")
    all_names = TABLETOP_OBJECTS if spec.kind == "tabletop" else BIN_OBJECTS
    quat = look_at_quat(np.array(CAMERA_POS), np.array(CAMERA_LOOKAT))
    bodies = []
    for name in spec.objects:
        group = all_names.index(name) + 1
        geoms = (
            _tabletop_object(name, group) if spec.kind == "tabletop" else _bin_object(name, group)
        )
        bodies.append(
            f'<body name="{name}" pos="0 0 {REST_Z[name]}"><freejoint name="{name}_joint"/>'
            f"{geoms}</body>"
        )
    meshes = ""
    extra = ""
    if spec.kind == "bin":
        meshes = _bowl_mesh("bowl_mesh", 0.045, 0.028, 0.030, 0.004) + _bowl_mesh(
            "big_bowl_mesh", 0.066, 0.040, 0.036, 0.005
        )
        wall = 'type="box" material="bin" group="0"'
        # 45-degree ramps along the inside of the walls (3 cm wide and high, well below the
        # wall tops), so that objects pushed against a wall slide back towards the middle,
        # where the robot sweeps
        ramp = 'type="box" size="{} .0212 .003" material="bin" friction=".3 .01 .001" group="0"'
        ramps = (
            f'<geom name="bin_ramp_n" pos="0 .205 .019" euler="45 0 0" {ramp.format(".23")}/>'
            f'<geom name="bin_ramp_s" pos="0 -.125 .019" euler="-45 0 0" {ramp.format(".23")}/>'
            f'<geom name="bin_ramp_e" pos=".215 .04 .019" euler="0 -45 90" {ramp.format(".18")}/>'
            f'<geom name="bin_ramp_w" pos="-.215 .04 .019" euler="0 45 90" {ramp.format(".18")}/>'
        )
        extra = (
            f'<geom name="bin_floor" pos="0 .04 .002" size=".24 .18 .002" {wall}/>'
            f'<geom name="bin_wall_n" pos="0 .23 .03" size=".25 .01 .03" {wall}/>'
            f'<geom name="bin_wall_s" pos="0 -.15 .03" size=".25 .01 .03" {wall}/>'
            f'<geom name="bin_wall_e" pos=".24 .04 .03" size=".01 .18 .03" {wall}/>'
            f'<geom name="bin_wall_w" pos="-.24 .04 .03" size=".01 .18 .03" {wall}/>' + ramps
        )
    hand = _hand_bodies() if spec.kind == "tabletop" else _robot_bodies()
    cx, cy, cz = CAMERA_POS
    return f"""
<mujoco model="lfd_nemo_{spec.kind}">
  <compiler angle="degree"/>
  <option timestep="{1.0 / FPS / 32:.8f}" integrator="implicitfast" cone="elliptic"/>
  <visual>
    <quality shadowsize="2048"/>
    <global offwidth="{WIDTH}" offheight="{HEIGHT}"/>
    <headlight ambient=".35 .35 .35" diffuse=".25 .25 .25" specular="0 0 0"/>
    <map znear="0.02" zfar="5"/>
  </visual>
  <asset>
    <texture name="wood" type="2d" builtin="flat" rgb1=".62 .47 .33" mark="random"
             random="0.25" markrgb=".50 .37 .25" width="512" height="512"/>
    <material name="table" texture="wood" texrepeat="3 3" specular="0.1" shininess="0.2"/>
    <texture name="floor" type="2d" builtin="checker" rgb1=".35 .35 .38" rgb2=".30 .30 .33"
             width="256" height="256"/>
    <material name="floor" texture="floor" texrepeat="8 8"/>
    <texture name="bin" type="2d" builtin="flat" rgb1=".80 .80 .76" mark="random"
             random="0.15" markrgb=".70 .70 .66" width="256" height="256"/>
    <material name="bin" texture="bin" texrepeat="2 2" specular="0.05"/>
    {meshes}
  </asset>
  <worldbody>
    <light name="sun" pos="-0.3 -0.2 1.4" dir="0.25 0.15 -1" directional="true"
           castshadow="true" diffuse=".65 .65 .62" specular=".1 .1 .1"/>
    <geom name="floor" type="plane" size="3 3 .1" pos="0 0 -0.75" material="floor"
          group="0"/>
    <geom name="table" type="box" size=".90 .80 .02" pos="0 .20 -.02" material="table"
          friction="0.8 0.01 0.001" group="0"/>
    {extra}
    <camera name="cam" pos="{cx} {cy} {cz}" quat="{quat[0]:.6f} {quat[1]:.6f} {quat[2]:.6f}
            {quat[3]:.6f}" fovy="{CAMERA_FOVY}"/>
    {hand}
    {"".join(bodies)}
  </worldbody>
  {ROBOT_EQUALITY if spec.kind == "bin" else ""}
</mujoco>
"""
