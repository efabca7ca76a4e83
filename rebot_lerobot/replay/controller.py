"""Driving the twin: 6D pose IK, state tracking, and delta-action integration.

Two ways to move the twin, both producing arm joint targets for the scene's position actuators:

* **State tracking** follows the recorded robot exactly, for alignment with the video: full 6D pose
  IK on the recorded end-effector poses (Bridge: position-only IK would leave the 6-DOF arm's
  posture free, and the twin would not look like the real arm), or the recorded joint positions
  directly (DROID).
* **Action replay** integrates the recorded actions through the same controller, as ReBot does, and
  is how a policy's actions are executed: Bridge actions are end-effector deltas in the end-effector
  frame, ``p' = p + R dp`` and ``R' = R Rpy(drpy)`` (exact on the shared Bridge episodes: the
  recorded states satisfy it to machine precision); DROID actions are absolute joint targets.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from rebot_lerobot.episode import Episode
from rebot_lerobot.errors import RebotError
from rebot_lerobot.geometry import rpy_to_matrix
from rebot_lerobot.twin.scene import Scene


class ControllerError(RebotError, ValueError):
    """An episode cannot drive the twin (missing poses/joints, unknown action space)."""


ACTION_SPACES: dict[str, str] = {
    "widowx_250s": "ee_delta",
    "franka_panda_robotiq_2f85": "joint_position",
}
"""Action space of each robot type's dataset: ``ee_delta`` (Bridge) or ``joint_position`` (DROID)."""


def rotation_error_rad(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation between two rotation matrices, radians."""
    return float(np.arccos(np.clip((np.trace(a.T @ b) - 1.0) / 2.0, -1.0, 1.0)))


@dataclass(frozen=True)
class IKResult:
    """Result of one IK solve: joints (rad) and the residual position (m) / orientation (rad) error."""

    qpos: np.ndarray
    position_error_m: float
    rotation_error_rad: float


class PoseIK:
    """Damped least-squares IK of the scene's end-effector site on a private ``MjData`` (kinematics only).

    Args:
        scene: The twin (its model, arm joints and ``ee`` site).
        rotation_weight_m: Metres of position error one radian of orientation error is worth.
        damping: Levenberg-Marquardt damping.
        max_iterations: Iterations per solve.
    """

    def __init__(
        self, scene: Scene, rotation_weight_m: float = 0.1, damping: float = 1e-4, max_iterations: int = 100
    ) -> None:
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(scene.model)
        self.rotation_weight_m = rotation_weight_m
        self.damping = damping
        self.max_iterations = max_iterations
        self._jac_pos = np.zeros((3, self.model.nv))
        self._jac_rot = np.zeros((3, self.model.nv))

    def forward(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (m) and rotation of the arm at ``qpos`` (rad)."""
        self.data.qpos[self.scene.arm_qpos_adr] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        site = self.scene.ee_site_id
        return self.data.site_xpos[site].copy(), self.data.site_xmat[site].reshape(3, 3).copy()

    def solve(self, position: np.ndarray, rotation: np.ndarray | None, q_init: np.ndarray) -> IKResult:
        """Joints that put the ``ee`` site at ``position`` (m) with ``rotation`` (3x3; None = any)."""
        q = np.array(q_init, dtype=np.float64)
        low, high = self.scene.arm_joint_range.T
        dof = self.scene.arm_dof_adr
        weight = self.rotation_weight_m
        error_quat, error_vel = np.zeros(4), np.zeros(3)
        position_error = rotation_error = np.inf
        for _ in range(self.max_iterations):
            current_position, current_rotation = self.forward(q)
            delta_position = np.asarray(position) - current_position
            position_error = float(np.linalg.norm(delta_position))
            if rotation is not None:
                mujoco.mju_mat2Quat(error_quat, (rotation @ current_rotation.T).ravel())
                mujoco.mju_quat2Vel(error_vel, error_quat, 1.0)
                rotation_error = float(np.linalg.norm(error_vel))
            else:
                rotation_error = 0.0
            if position_error < 1e-5 and rotation_error < 1e-4:
                break
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_jacSite(self.model, self.data, self._jac_pos, self._jac_rot, self.scene.ee_site_id)
            if rotation is not None:
                jacobian = np.vstack([self._jac_pos[:, dof], weight * self._jac_rot[:, dof]])
                error = np.concatenate([delta_position, weight * error_vel])
            else:
                jacobian, error = self._jac_pos[:, dof], delta_position
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + self.damping * np.eye(len(error)), error)
            q = np.clip(q + step, low, high)
        return IKResult(q, position_error, rotation_error)


@dataclass(frozen=True)
class TrackedTrajectory:
    """Arm joint targets for every frame and how well they follow the recording.

    Attributes:
        qpos: ``[T, J]`` arm joint targets (rad).
        position_error_m: ``[T]`` end-effector position error of the targets against the recording.
        rotation_error_rad: ``[T]`` orientation error (zeros when the recording has no orientation).
    """

    qpos: np.ndarray
    position_error_m: np.ndarray
    rotation_error_rad: np.ndarray


def _solve_sequence(ik: PoseIK, poses: list[tuple[np.ndarray, np.ndarray]], q_start: np.ndarray) -> TrackedTrajectory:
    q = q_start
    qs, position_errors, rotation_errors = [], [], []
    for position, rotation in poses:
        result = ik.solve(position, rotation, q)
        q = result.qpos
        qs.append(q)
        position_errors.append(result.position_error_m)
        rotation_errors.append(result.rotation_error_rad)
    return TrackedTrajectory(np.array(qs), np.array(position_errors), np.array(rotation_errors))


def _seed_posture(ik: PoseIK, position: np.ndarray, rotation: np.ndarray, home: np.ndarray) -> np.ndarray:
    # The first frame decides the IK branch; solve it from a few postures and keep the best, so an
    # unlucky home pose does not put the elbow on the wrong side for the whole episode.
    candidates = [home, home * np.array([1, 1, 1, 0, 1, 0] + [1] * (len(home) - 6))[: len(home)]]
    candidates.append(np.zeros_like(home))
    results = [ik.solve(position, rotation, c) for c in candidates]
    return min(results, key=lambda r: r.position_error_m + 0.1 * r.rotation_error_rad).qpos


def track_states(scene: Scene, episode: Episode) -> TrackedTrajectory:
    """Joint targets that follow the recorded robot of ``episode`` frame by frame."""
    ik = PoseIK(scene)
    if episode.joint_positions is not None and episode.joint_positions.shape[1] == len(scene.arm_qpos_adr):
        qpos = episode.joint_positions.astype(np.float64)
        errors = np.zeros(len(qpos))
        if episode.ee_pose is not None:
            errors = np.array(
                [np.linalg.norm(ik.forward(q)[0] - p[:3]) for q, p in zip(qpos, episode.ee_pose, strict=True)]
            )
        return TrackedTrajectory(qpos, errors, np.zeros(len(qpos)))
    if episode.ee_pose is None:
        raise ControllerError(f"episode {episode.episode_id!r}: neither joint positions nor end-effector poses")
    poses = [(pose[:3].astype(np.float64), rpy_to_matrix(pose[3:6])) for pose in episode.ee_pose]
    start = _seed_posture(ik, *poses[0], np.asarray(scene.robot.home_qpos, dtype=np.float64))
    return _solve_sequence(ik, poses, start)


class ActionExecutor:
    """Turns dataset actions into arm joint targets and a gripper closure, frame after frame.

    Args:
        scene: The twin.
        action_space: ``"ee_delta"`` or ``"joint_position"`` (default: the robot type's).
        initial_qpos: Arm joints (rad) the integration starts from.
    """

    def __init__(self, scene: Scene, initial_qpos: np.ndarray, action_space: str | None = None) -> None:
        self.scene = scene
        self.action_space = action_space or ACTION_SPACES[scene.robot.robot_type]
        if self.action_space not in ("ee_delta", "joint_position"):
            raise ControllerError(f"unknown action space {self.action_space!r}")
        self.ik = PoseIK(scene)
        self.qpos = np.asarray(initial_qpos, dtype=np.float64).copy()
        self.target_position, self.target_rotation = self.ik.forward(self.qpos)

    @property
    def action_dim(self) -> int:
        return 7 if self.action_space == "ee_delta" else len(self.scene.arm_qpos_adr) + 1

    def gripper_closure(self, action: np.ndarray) -> float:
        """Commanded closure (0 open .. 1 closed) of an action."""
        if self.action_space == "ee_delta":
            return float(np.clip(1.0 - action[6], 0.0, 1.0))  # Bridge: 1 = open
        return float(np.clip(action[-1], 0.0, 1.0))

    def step(self, action: np.ndarray) -> IKResult:
        """Apply one action; returns the new arm joint targets with their IK residual."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.action_dim,):
            raise ControllerError(f"action must have shape ({self.action_dim},), got {action.shape}")
        if self.action_space == "joint_position":
            low, high = self.scene.arm_joint_range.T
            self.qpos = np.clip(action[:-1], low, high)
            self.target_position, self.target_rotation = self.ik.forward(self.qpos)
            return IKResult(self.qpos.copy(), 0.0, 0.0)
        # Integrate on the commanded pose, not the measured one: the real controller tracks its
        # targets too, and integrating measurements would accumulate the tracking lag.
        self.target_position = self.target_position + self.target_rotation @ action[:3]
        self.target_rotation = self.target_rotation @ rpy_to_matrix(action[3:6])
        result = self.ik.solve(self.target_position, self.target_rotation, self.qpos)
        self.qpos = result.qpos
        return result


def move_arm_to(scene: Scene, arm_target: np.ndarray, closure: float, substeps: int) -> None:
    """Step the physics over one frame period while the arm's joint targets ramp to ``arm_target`` (rad).

    The targets are interpolated over the period, as the real robot's controller does, instead of
    jumping: a jump would fling a held object. The ramp ends at 60 % of the period and the rest holds
    the target, so the PD loop has caught up by the time the frame is taken (a recording's state is
    measured then too).

    Args:
        scene: The twin.
        arm_target: Arm joint targets at the end of the period, radians.
        closure: Gripper command, 0 = open .. 1 = closed.
        substeps: Physics steps in one frame period.
    """
    start = scene.data.ctrl[scene.arm_actuator_ids].copy()
    scene.set_gripper(closure)
    chunks, ramp_chunks = 10, 6
    per_chunk = max(1, substeps // chunks)
    for k in range(1, chunks + 1):
        scene.set_arm_target(start + (arm_target - start) * min(1.0, k / ramp_chunks))
        mujoco.mj_step(scene.model, scene.data, nstep=per_chunk)
