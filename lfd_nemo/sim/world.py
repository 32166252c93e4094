"""A simulated scene you can step: MuJoCo model + data, the mocap hand (or robot), grasping.

The hand is a mocap body; its yaw always points away from an off-screen shoulder (the robot's
gripper away from its base), and a mocap forearm runs from the wrist to that point, so the
arm always enters from the frame edge. In the bin scene the mocap body is only the target of
the robot's gripper, a free body that follows it through a soft weld (see `scene.py`).
Grasping attaches the object kinematically to the hand (its pose follows the hand, its
contacts are off while held); released objects rest on the table with real contacts.
"""

from __future__ import annotations

import numpy as np

from lfd_nemo.sim.gl import import_mujoco
from lfd_nemo.sim.scene import (
    CAMERA_LOOKAT,
    CAMERA_POS,
    FPS,
    REST_Z,
    SceneSpec,
    build_mjcf,
    look_at_quat,
)

SUBSTEPS = 32  # physics steps per video frame (timestep = 1 / FPS / SUBSTEPS)
SHOULDER = np.array([0.62, -0.12, 0.50])  # m, the human's shoulder: right of the table, off-screen
ROBOT_BASE = np.array([0.0, 0.75, 0.55])  # m, the robot's base: beyond the top edge
HAND_WRIST = np.array([-0.125, 0.0, 0.047])  # m, wrist point in the hand frame
ROBOT_WRIST = np.array([0.0, 0.0, 0.105])  # m, wrist point in the gripper frame


class World:
    """One scene instance: model, data, hand state and the (jittered) camera.

    Args:
        spec: which scene and objects.
        camera_offset: (6,) metres, added to the camera position (0:3) and look-at point
            (3:6); zeros give the nominal camera.
    """

    def __init__(self, spec: SceneSpec, camera_offset: np.ndarray | None = None) -> None:
        mj = import_mujoco()
        self._mj = mj
        self.spec = spec
        self.model = mj.MjModel.from_xml_string(build_mjcf(spec))
        self.data = mj.MjData(self.model)
        m = self.model
        self.camera_id = mj.mj_name2id(m, mj.mjtObj.mjOBJ_CAMERA, "cam")
        self._hand_mocap = int(m.body_mocapid[mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, "hand")])
        self._arm_mocap = int(m.body_mocapid[mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, "forearm")])
        self.body_id: dict[str, int] = {}
        self._qadr: dict[str, int] = {}
        self._dadr: dict[str, int] = {}
        for name in spec.objects:
            b = mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, name)
            self.body_id[name] = b
            self._qadr[name] = int(m.jnt_qposadr[m.body_jntadr[b]])
            self._dadr[name] = int(m.jnt_dofadr[m.body_jntadr[b]])
        self._contype = m.geom_contype.copy()
        self._conaff = m.geom_conaffinity.copy()
        self.robot = spec.kind == "bin"
        self.shoulder = ROBOT_BASE if self.robot else SHOULDER
        self.held: str | None = None
        self._rel_pos = np.zeros(3)
        self._rel_quat = np.array([1.0, 0, 0, 0])
        off = np.zeros(6) if camera_offset is None else np.asarray(camera_offset, float)
        self.camera_pos = np.array(CAMERA_POS) + off[:3]
        self.camera_lookat = np.array(CAMERA_LOOKAT) + off[3:]
        m.cam_pos[self.camera_id] = self.camera_pos
        m.cam_quat[self.camera_id] = look_at_quat(self.camera_pos, self.camera_lookat)
        self.hand_pos = np.array([0.0, 0.30, 0.25] if self.robot else [0.42, -0.18, 0.30])
        self._set_mocap(self.hand_pos)
        mj.mj_forward(m, self.data)

    # ---------------------------------------------------------------------------- objects
    def place(self, name: str, xy: tuple[float, float], yaw: float) -> None:
        """Put an object at rest at table position `xy` (m) with heading `yaw` (rad)."""
        q = self._qadr[name]
        self.data.qpos[q : q + 3] = (xy[0], xy[1], REST_Z[name] + 0.0005)
        self.data.qpos[q + 3 : q + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        d = self._dadr[name]
        self.data.qvel[d : d + 6] = 0.0
        self._mj.mj_forward(self.model, self.data)

    def object_pos(self, name: str) -> np.ndarray:
        """(3,) world position of the object's origin (m)."""
        return self.data.xpos[self.body_id[name]].copy()

    def settle(self, seconds: float = 0.5) -> None:
        """Run physics with the hand still, so freshly placed objects come to rest."""
        for _ in range(int(round(seconds * FPS))):
            self.step_frame(self.hand_pos)

    # ------------------------------------------------------------------------------- hand
    def hand_quat(self, pos: np.ndarray) -> np.ndarray:
        """Hand orientation at `pos`: yaw along the horizontal shoulder -> hand direction."""
        d = np.asarray(pos, float)[:2] - self.shoulder[:2]
        yaw = float(np.arctan2(d[1], d[0]))
        return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])

    def _rotate(self, quat: np.ndarray, vec: np.ndarray) -> np.ndarray:
        out = np.zeros(3)
        self._mj.mju_rotVecQuat(out, np.asarray(vec, float), quat)
        return out

    def _set_mocap(self, pos: np.ndarray) -> None:
        mj = self._mj
        quat = self.hand_quat(pos)
        self.data.mocap_pos[self._hand_mocap] = pos
        self.data.mocap_quat[self._hand_mocap] = quat
        wrist = pos + self._rotate(quat, ROBOT_WRIST if self.robot else HAND_WRIST)
        arm_quat = np.zeros(4)
        mj.mju_quatZ2Vec(arm_quat, self.shoulder - wrist)
        self.data.mocap_pos[self._arm_mocap] = wrist
        self.data.mocap_quat[self._arm_mocap] = arm_quat
        if self.held is not None:
            q = self._qadr[self.held]
            self.data.qpos[q : q + 3] = pos + self._rotate(quat, self._rel_pos)
            obj_quat = np.zeros(4)
            mj.mju_mulQuat(obj_quat, quat, self._rel_quat)
            self.data.qpos[q + 3 : q + 7] = obj_quat
            d = self._dadr[self.held]
            self.data.qvel[d : d + 6] = 0.0

    def grasp(self, name: str) -> None:
        """Attach `name` to the hand at its current relative pose; its contacts go off."""
        mj = self._mj
        hq = self.hand_quat(self.hand_pos)
        inv = np.zeros(4)
        mj.mju_negQuat(inv, hq)
        self._rel_pos = self._rotate(inv, self.object_pos(name) - self.hand_pos)
        q = self._qadr[name]
        mj.mju_mulQuat(self._rel_quat, inv, self.data.qpos[q + 3 : q + 7].copy())
        self.held = name
        geoms = self.model.geom_bodyid == self.body_id[name]
        self.model.geom_contype[geoms] = 0
        self.model.geom_conaffinity[geoms] = 0

    def release(self) -> None:
        """Let go of the held object (it falls the last millimetres onto the table)."""
        if self.held is None:
            return
        geoms = self.model.geom_bodyid == self.body_id[self.held]
        self.model.geom_contype[geoms] = self._contype[geoms]
        self.model.geom_conaffinity[geoms] = self._conaff[geoms]
        self.held = None

    def hand_target_for(self, obj_target: np.ndarray) -> np.ndarray:
        """Hand position that puts the held object's origin at `obj_target` (3,) m."""
        h = np.asarray(obj_target, float) - self._rel_pos
        for _ in range(4):  # the hand's yaw depends on its position: fixed-point iteration
            h = obj_target - self._rotate(self.hand_quat(h), self._rel_pos)
        return h

    def step_frame(self, target: np.ndarray) -> None:
        """Advance one video frame (1 / FPS s), moving the hand linearly to `target` (3,) m."""
        mj = self._mj
        start = self.hand_pos
        target = np.asarray(target, float)
        for i in range(1, SUBSTEPS + 1):
            self._set_mocap(start + (target - start) * (i / SUBSTEPS))
            mj.mj_step(self.model, self.data)
        self.hand_pos = target.copy()
        self._set_mocap(self.hand_pos)
        mj.mj_forward(self.model, self.data)
