"""The simulated PA10: a MuJoCo model whose seven joints are velocity-command servos."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from server.sim.config import JOINT_NAMES

__all__ = ["DEFAULT_SCENE", "JOINT_NAMES", "MODELS_DIR", "Plant", "PlantError", "load_model"]


MODELS_DIR: Path = Path(
    os.environ.get("PA10_SERVO_MODELS_DIR") or Path(__file__).resolve().parents[2] / "models"
)
"""The repository's `models/` folder; ``PA10_SERVO_MODELS_DIR`` names a copy of it for an
installed (non-editable) package, such as the container image's."""

DEFAULT_SCENE: Path = MODELS_DIR / "pa10" / "scene.xml"
"""The PA10 with its hand camera, facing the target board."""

TARGET_BODY = "target"
"""Name of the mocap body carrying the target board."""

HAND_CAMERA = "hand_camera"
"""Name of the hand camera (the board follows it when the start posture changes)."""


_RAD_PER_DEG = math.pi / 180.0
_DEG_PER_RAD = 180.0 / math.pi


class PlantError(ValueError):
    """Invalid plant configuration or command; the message names the offending field."""


def load_model(scene: Path = DEFAULT_SCENE) -> mujoco.MjModel:
    """Compile an MJCF scene.

    Raises:
        PlantError: If the file is missing or does not compile.
    """
    scene = Path(scene)
    if not scene.is_file():
        raise PlantError(f"scene: no such file {scene}")
    try:
        return mujoco.MjModel.from_xml_path(str(scene))
    except ValueError as exc:
        raise PlantError(f"scene: cannot load {scene}: {exc}") from exc


class Plant:
    """The simulated PA10. Owns MjModel/MjData; use from one thread only.

    Every joint is driven by an `intvelocity` servo: the command is a joint
    velocity, integrated into a position target that a stiff PD loop tracks
    within the joint's torque limit. Joints outside `active_joints` are
    commanded zero velocity, i.e. held where they are.

    Attributes:
        model: The compiled MuJoCo model.
        data: Its simulation state.
        active_joints: 1-based PA10 joint numbers that `command_velocity` drives.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    active_joints: tuple[int, ...]

    def __init__(
        self,
        scene: Path = DEFAULT_SCENE,
        *,
        timestep_s: float = 0.001,
        active_joints: Sequence[int] = (2, 6),
        keyframe: str = "home",
        model: mujoco.MjModel | None = None,
    ) -> None:
        """Load the scene and reset it to `keyframe`.

        Args:
            scene: MJCF file containing the PA10 (joints and actuators named
                as in `JOINT_NAMES`).
            timestep_s: Physics timestep [s]; overrides the file's.
            active_joints: 1-based PA10 joint numbers moved by `command_velocity`.
            keyframe: Name of the keyframe to start from.
            model: An already compiled model of the scene to use instead of
                loading ``scene`` (a warm start: see `server.sim.resources`).
                The plant sets its timestep and makes a fresh `MjData`; the
                model must not be shared by two plants at the same time.

        Raises:
            PlantError: If the scene cannot be loaded, lacks a PA10 joint or
                actuator, or an argument is invalid.
        """
        if model is not None:
            self.model = model
        else:
            self.model = load_model(scene)
        if not (math.isfinite(timestep_s) and timestep_s > 0.0):
            raise PlantError(f"timestep_s: must be finite and > 0, got {timestep_s}")
        self.model.opt.timestep = timestep_s
        self.data = mujoco.MjData(self.model)

        self._joint_ids = np.array([self._id(mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES])
        self._actuator_ids = np.array(
            [self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in JOINT_NAMES]
        )
        self._qpos_adr = self.model.jnt_qposadr[self._joint_ids].copy()
        self._dof_adr = self.model.jnt_dofadr[self._joint_ids].copy()
        self._act_adr = self.model.actuator_actadr[self._actuator_ids].copy()
        self._qpos_adr_list = self._qpos_adr.tolist()
        self._actuator_id_list = self._actuator_ids.tolist()
        ctrl_range = self.model.actuator_ctrlrange[self._actuator_ids]
        self._qdot_max_rad_s = np.minimum(-ctrl_range[:, 0], ctrl_range[:, 1])
        self._qdot_max_rad_s.setflags(write=False)

        self.active_joints = self._validate_joints(active_joints)
        self._active_idx = np.array([j - 1 for j in self.active_joints], dtype=int)
        self._active_limit_rad_s = self._qdot_max_rad_s[self._active_idx]
        self._active_neg_limit_rad_s = -self._active_limit_rad_s
        self._active_actuators = self._actuator_ids[self._active_idx].tolist()
        self._limits = (self._active_neg_limit_rad_s.tolist(), self._active_limit_rad_s.tolist())

        body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, TARGET_BODY)
        self._target_mocap = int(self.model.body_mocapid[body_id]) if body_id >= 0 else -1
        self.reset(keyframe)

    def _id(self, obj: mujoco.mjtObj, name: str) -> int:
        """Look up a named object, raising PlantError if the scene lacks it."""
        index = mujoco.mj_name2id(self.model, obj, name)
        if index < 0:
            kind = "joint" if obj == mujoco.mjtObj.mjOBJ_JOINT else "actuator"
            raise PlantError(f"scene: no {kind} named {name!r}")
        return int(index)

    @staticmethod
    def _validate_joints(joints: Sequence[int]) -> tuple[int, ...]:
        """Check 1-based PA10 joint numbers: known, unique, at least one."""
        result = tuple(joints)
        if not result:
            raise PlantError("active_joints: at least one joint is required")
        for joint in result:
            if isinstance(joint, bool) or not isinstance(joint, int | np.integer):
                raise PlantError(f"active_joints: joint {joint!r} is not an integer")
            if not 1 <= joint <= len(JOINT_NAMES):
                raise PlantError(
                    f"active_joints: unknown PA10 joint {joint}; expected 1..{len(JOINT_NAMES)}"
                )
        if len(set(result)) != len(result):
            raise PlantError(f"active_joints: duplicate joints in {result}")
        return tuple(int(j) for j in result)

    def reset(self, keyframe: str = "home", start_deg: Mapping[str, float] | None = None) -> None:
        """Load a keyframe and start in static equilibrium at exactly its angles.

        Each servo's activation (its position target) is offset from the joint
        angle so that the servo torque balances gravity: the arm holds the
        keyframe without an initial sag.

        Args:
            keyframe: Name of the keyframe.
            start_deg: joint name → start angle [deg], replacing the keyframe's
                for those joints. The target board (if any) is then moved so
                that it sits in front of the hand camera exactly as at the
                keyframe: the first image is the keyframe's.

        Raises:
            PlantError: If the model has no such keyframe, or a start angle names
                an unknown joint or lies outside its range.
        """
        key_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, keyframe)
        if key_id < 0:
            raise PlantError(f"keyframe: no keyframe named {keyframe!r}")
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, key_id)
        d.qvel[:] = 0.0
        d.ctrl[:] = 0.0
        mujoco.mj_forward(m, d)
        if start_deg:
            self._move_start(start_deg)
        for i, act_id in enumerate(self._actuator_ids):
            # Servo force = gain * act + bias(q, qdot); make it equal the load.
            gear = m.actuator_gear[act_id, 0]
            dof = self._dof_adr[i]
            load = (d.qfrc_bias[dof] - d.qfrc_passive[dof]) / gear
            gain = m.actuator_gainprm[act_id, 0]
            bias_prm = m.actuator_biasprm[act_id]
            bias = (
                bias_prm[0]
                + bias_prm[1] * d.actuator_length[act_id]
                + bias_prm[2] * d.actuator_velocity[act_id]
            )
            act = (load - bias) / gain
            lo, hi = m.actuator_actrange[act_id]
            d.act[self._act_adr[i]] = np.clip(act, lo, hi)
        mujoco.mj_forward(m, d)

    def _move_start(self, start_deg: Mapping[str, float]) -> None:
        """Set the start angles and carry the board along with the hand camera."""
        m, d = self.model, self.data
        cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, HAND_CAMERA)
        keep_board = self._target_mocap >= 0 and cam >= 0
        if keep_board:
            r_cam, p_cam = d.cam_xmat[cam].reshape(3, 3).copy(), d.cam_xpos[cam].copy()
            p_rel = r_cam.T @ (d.mocap_pos[self._target_mocap] - p_cam)
            q_board = np.zeros(9)
            mujoco.mju_quat2Mat(q_board, d.mocap_quat[self._target_mocap])
            r_rel = r_cam.T @ q_board.reshape(3, 3)
        limits = self.joint_range_deg()
        for name, value in start_deg.items():
            if name not in JOINT_NAMES:
                raise PlantError(f"start_deg: unknown joint {name!r}")
            i = JOINT_NAMES.index(name)
            lo, hi = limits[i]
            if not (math.isfinite(value) and lo <= value <= hi):
                raise PlantError(f"start_deg: {name}={value} outside its range [{lo}, {hi}] deg")
            d.qpos[self._qpos_adr[i]] = math.radians(value)
        mujoco.mj_forward(m, d)
        if keep_board:
            r_cam, p_cam = d.cam_xmat[cam].reshape(3, 3), d.cam_xpos[cam]
            d.mocap_pos[self._target_mocap] = p_cam + r_cam @ p_rel
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, (r_cam @ r_rel).ravel())
            d.mocap_quat[self._target_mocap] = quat
            mujoco.mj_forward(m, d)

    @property
    def time_s(self) -> float:
        """Simulated time since the last reset [s]."""
        return float(self.data.time)

    def theta_deg(self) -> np.ndarray:
        """Joint angles of PA10 joints 1..7.

        Returns:
            Shape (7,) [deg].
        """
        return np.degrees(self.data.qpos[self._qpos_adr])

    def tau_Nm(self) -> np.ndarray:
        """Torque each servo applies (gravity load included).

        Returns:
            Shape (7,) [N·m].
        """
        return self.data.actuator_force[self._actuator_ids]  # a copy (fancy indexing)

    def state(self) -> tuple[list[float], list[float], list[float]]:
        """:meth:`theta_deg`, :meth:`tau_Nm` and ``data.qpos`` as Python floats: the
        per-cycle form (the same values: np.degrees is the product with 180/π)."""
        qpos = self.data.qpos.tolist()
        force = self.data.actuator_force.tolist()
        theta = [qpos[a] * _DEG_PER_RAD for a in self._qpos_adr_list]
        return theta, [force[i] for i in self._actuator_id_list], qpos

    def joint_range_deg(self) -> np.ndarray:
        """Mechanical joint ranges.

        Returns:
            Shape (7, 2), rows (min, max) [deg].
        """
        return np.degrees(self.model.jnt_range[self._joint_ids])

    def velocity_limit_deg_s(self) -> np.ndarray:
        """Servo velocity limits (commands are clipped to ±these).

        Returns:
            Shape (7,) [deg/s].
        """
        return np.degrees(self._qdot_max_rad_s)

    def torque_limit_Nm(self) -> np.ndarray:
        """Servo torque limits (the force range is ±these).

        Returns:
            Shape (7,) [N·m].
        """
        force_range = self.model.actuator_forcerange[self._actuator_ids]
        return np.minimum(-force_range[:, 0], force_range[:, 1])

    def command_velocity(self, qdot_deg_s: ArrayLike) -> None:
        """Set the velocity command of the active joints; all others are held.

        Args:
            qdot_deg_s: Shape (len(active_joints),) [deg/s], in the order of
                `active_joints`. Clipped to each joint's velocity limit.

        Raises:
            PlantError: If the shape is wrong or a value is not finite.
        """
        qdot = np.asarray(qdot_deg_s, dtype=float)
        expected = (len(self.active_joints),)
        if qdot.shape != expected:
            raise PlantError(f"qdot_deg_s: expected shape {expected}, got {qdot.shape}")
        if not np.all(np.isfinite(qdot)):
            raise PlantError(f"qdot_deg_s: values must be finite, got {qdot.tolist()}")
        ctrl = np.zeros(len(JOINT_NAMES))
        ctrl[self._active_idx] = self._clipped_rad_s(qdot)
        self.data.ctrl[self._actuator_ids] = ctrl

    def _clipped_rad_s(self, qdot_deg_s: np.ndarray) -> np.ndarray:
        """The active servos' commands [rad/s]: np.clip's values, without its overhead."""
        qdot = np.radians(qdot_deg_s)
        return np.minimum(np.maximum(qdot, self._active_neg_limit_rad_s), self._active_limit_rad_s)

    def _command(self, qdot_deg_s: Sequence[float]) -> None:
        """:meth:`command_velocity` of a checked command (finite floats, one per active
        joint) to a plant whose other servos are commanded 0 (as `reset` and
        `command_velocity` leave them, and as the cycle sets them when it is built): the
        per-cycle form, in Python floats (the values of :meth:`_clipped_rad_s`: np.radians
        is the product with π/180)."""
        ctrl = self.data.ctrl
        for i, qdot, lo, hi in zip(self._active_actuators, qdot_deg_s, *self._limits, strict=True):
            q = qdot * _RAD_PER_DEG
            ctrl[i] = lo if q < lo else hi if q > hi else q

    def begin_cycle(self) -> None:
        """Make what a control cycle reads current for the state in ``data``: positions and
        frames (sites, cameras, the Jacobians' ``cdof``), velocities and the servo torques.

        ``mj_step1`` (the position and velocity stages of the next step) and
        ``mj_fwdActuation`` (``actuator_force``, for the command still in force): what
        ``mj_forward`` gives a cycle, the same numbers, without the acceleration stage,
        which :meth:`finish_cycle`'s first step computes.
        """
        mujoco.mj_step1(self.model, self.data)
        mujoco.mj_fwdActuation(self.model, self.data)

    def finish_cycle(self, nstep: int) -> None:
        """Step the physics ``nstep`` (≥ 1) times after :meth:`begin_cycle` and a command:
        ``mj_step2`` completes the step ``mj_step1`` began (together they are one
        ``mj_step``, the same numbers), ``mj_step`` takes the others."""
        mujoco.mj_step2(self.model, self.data)
        if nstep > 1:
            mujoco.mj_step(self.model, self.data, nstep=nstep - 1)

    def advance(self, duration_s: float) -> None:
        """Step the physics for `duration_s`, at least one step.

        Args:
            duration_s: Time to simulate [s]; rounded to whole timesteps.

        Raises:
            PlantError: If the duration is negative or not finite.
        """
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise PlantError(f"duration_s: must be finite and >= 0, got {duration_s}")
        mujoco.mj_step(self.model, self.data, nstep=self.steps(duration_s))

    def steps(self, duration_s: float) -> int:
        """Physics steps that :meth:`advance` takes for ``duration_s`` [s] (at least one)."""
        return max(1, round(duration_s / self.model.opt.timestep))

    def set_target_position(self, xyz_m: ArrayLike) -> None:
        """Move the target board (a mocap body).

        Args:
            xyz_m: Shape (3,), position of the board's body frame, world frame [m].

        Raises:
            PlantError: If the scene has no target, or the position is invalid.
        """
        if self._target_mocap < 0:
            raise PlantError(f"xyz_m: the scene has no mocap body named {TARGET_BODY!r}")
        xyz = np.asarray(xyz_m, dtype=float)
        if xyz.shape != (3,) or not np.all(np.isfinite(xyz)):
            raise PlantError(f"xyz_m: expected 3 finite values, got {np.asarray(xyz_m).tolist()}")
        self.data.mocap_pos[self._target_mocap] = xyz
        mujoco.mj_forward(self.model, self.data)

    def joint_dof(self, joint: int) -> int:
        """Degree-of-freedom address of a PA10 joint, e.g. a Jacobian column.

        Args:
            joint: 1-based PA10 joint number.

        Returns:
            Index into `data.qvel` and the columns of `mj_jac*` Jacobians.

        Raises:
            PlantError: If the joint number is unknown.
        """
        if isinstance(joint, bool) or not 1 <= joint <= len(JOINT_NAMES):
            raise PlantError(f"joint: unknown PA10 joint {joint}; expected 1..{len(JOINT_NAMES)}")
        return int(self._dof_adr[joint - 1])

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised since the last reset.

        Returns:
            Warning name (e.g. "mjWARN_BADQACC") to count, non-zero ones only.
        """
        return {
            mujoco.mjtWarning(i).name: int(stat.number)
            for i, stat in enumerate(self.data.warning)
            if stat.number > 0
        }
