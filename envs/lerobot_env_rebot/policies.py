"""Baseline policies: a scripted oracle on privileged state, and a random policy.

Both act through the env's own action space (Bridge end-effector deltas + gripper, 1 = open; for the
Panda, DROID's joint positions + gripper, solved by the twin's IK), so the oracle is also a
demonstration generator with the data's interface. The oracle reads the
source's pose, the target and the controller's commanded pose from the env (privileged state), and
moves in phases: above the source with the fingers across its narrow side, down, close, lift, over
the target, down, open, up. Each step moves at most :data:`MAX_STEP_M` and :data:`MAX_TURN_RAD`
towards the phase's goal; a phase ends when the commanded pose is there (hold phases last a fixed
number of steps).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from lerobot_env_rebot.env import TabletopEnv
from rebot_lerobot.geometry import matrix_to_rpy, rpy_to_matrix
from rebot_lerobot.replay.controller import PoseIK
from rebot_lerobot.twin.scene import CONTAINER_BODY, OBJECT_BODY

MAX_STEP_M = 0.02
MAX_TURN_RAD = 0.15
REACHED_M = 0.003
REACHED_RAD = 0.03
HOVER_M = 0.06
GRASP_CLEARANCE_M = 0.008
"""Lowest grasp centre above the surface the source rests on (the fingertips reach below it)."""
GRASP_FRACTION = 0.4
"""Grasp centre height as a fraction of the source's height."""
RELEASE_DROP_M = 0.01
HOLD_STEPS = 3


def _rotation_step(current: np.ndarray, goal: np.ndarray, max_angle: float) -> np.ndarray:
    """Relative rotation (3, 3) from ``current`` towards ``goal``, at most ``max_angle`` rad."""
    quat, velocity = np.zeros(4), np.zeros(3)
    mujoco.mju_mat2Quat(quat, (current.T @ goal).ravel())
    mujoco.mju_quat2Vel(velocity, quat, 1.0)
    angle = float(np.linalg.norm(velocity))
    if angle < 1e-9:
        return np.eye(3)
    step_quat, matrix = np.zeros(4), np.zeros(9)
    mujoco.mju_axisAngle2Quat(step_quat, velocity / angle, min(angle, max_angle))
    mujoco.mju_quat2Mat(matrix, step_quat)
    return matrix.reshape(3, 3)


@dataclass
class _Phase:
    name: str
    tcp_goal: np.ndarray
    gripper_open: bool
    hold_steps: int = 0


class OraclePolicy:
    """Scripted pick-and-place on privileged state; call :meth:`reset` after each ``env.reset``.

    Args:
        env: The env (its ``unwrapped`` is read).
    """

    def __init__(self, env: object) -> None:
        self.env: TabletopEnv = env.unwrapped  # type: ignore[attr-defined]
        self.ik = PoseIK(self.env.scene)
        self.phases: list[_Phase] = []
        self.yaw = 0.0
        self.index = 0
        self.steps_in_phase = 0

    def _grasp_yaw(self) -> float:
        """End-effector yaw (rpy (pi, 0, yaw)) that puts the fingers across the source's narrow side."""
        scene, source = self.env.scene, self.env.task_scene.source
        body = scene.object_body_ids[OBJECT_BODY]
        rotation = scene.data.xmat[body].reshape(3, 3)
        psi = float(np.arctan2(rotation[1, 0], rotation[0, 0]))
        if source.size_m[1] > source.size_m[0]:
            psi += np.pi / 2  # long side along the object's y
        ee_rotation = scene.data.site_xmat[scene.ee_site_id].reshape(3, 3)
        tcp_rotation = scene.data.site_xmat[scene.tcp_site_id].reshape(3, 3)
        closing = rpy_to_matrix([np.pi, 0.0, 0.0]) @ (ee_rotation.T @ tcp_rotation)[:, 1]
        alpha0 = float(np.arctan2(closing[1], closing[0]))
        period = np.pi / 2 if abs(source.size_m[0] - source.size_m[1]) < 0.005 else np.pi
        yaw = psi + np.pi / 2 - alpha0
        return float((yaw + period / 2) % period - period / 2)

    def reset(self) -> None:
        """Plan the phases of this episode from the env's state after its reset."""
        env, scene = self.env, self.env.scene
        task_scene = env.task_scene
        target = task_scene.target
        assert target is not None
        height = float(task_scene.source.size_m[2])
        body = scene.object_body_ids[OBJECT_BODY]
        source_xy = scene.data.xipos[body][:2].copy()
        source_bottom = float(scene.data.xpos[body][2])
        grasp_z = source_bottom + max(height * GRASP_FRACTION, GRASP_CLEARANCE_M)
        tops = [source_bottom + height, target.top_z_m + height]
        if CONTAINER_BODY in scene.object_body_ids and task_scene.container is not None:
            container = scene.object_body_ids[CONTAINER_BODY]
            tops.append(float(scene.data.xpos[container][2] + task_scene.container.size_m[2]))
        travel_z = max(tops) + HOVER_M
        release_z = target.top_z_m + RELEASE_DROP_M + (grasp_z - source_bottom)
        over_source, over_target = np.array([*source_xy, travel_z]), np.array([*target.center_xy_m, travel_z])
        self.yaw = self._grasp_yaw()
        self.phases = [
            _Phase("above source", over_source, True),
            _Phase("descend", np.array([*source_xy, grasp_z]), True),
            _Phase("close", np.array([*source_xy, grasp_z]), False, HOLD_STEPS),
            _Phase("lift", over_source, False),
            _Phase("carry", over_target, False),
            _Phase("lower", np.array([*target.center_xy_m, release_z]), False),
            _Phase("open", np.array([*target.center_xy_m, release_z]), True, HOLD_STEPS),
            _Phase("retreat", over_target, True),
        ]
        self.index = 0
        self.steps_in_phase = 0

    @property
    def phase(self) -> str:
        """Name of the current phase."""
        return self.phases[min(self.index, len(self.phases) - 1)].name

    def __call__(self, observation: object = None) -> np.ndarray:
        """The next action in the env's action space (float32: Bridge ``(7,)`` or DROID ``(8,)``)."""
        if not self.phases:
            self.reset()
        env, scene = self.env, self.env.scene
        position, rotation = env.commanded_pose()
        goal_rotation = rpy_to_matrix([np.pi, 0.0, self.yaw])
        # the ee site relative to the grasp centre, in the end-effector frame (constant)
        ee_rotation = scene.data.site_xmat[scene.ee_site_id].reshape(3, 3)
        offset = ee_rotation.T @ (scene.data.site_xpos[scene.tcp_site_id] - scene.data.site_xpos[scene.ee_site_id])
        while True:
            phase = self.phases[min(self.index, len(self.phases) - 1)]
            goal = phase.tcp_goal - goal_rotation @ offset
            delta = goal - position
            turn = _rotation_step(rotation, goal_rotation, np.inf)
            reached = (
                np.linalg.norm(delta) < REACHED_M and np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1)) < REACHED_RAD
            )
            done = self.steps_in_phase >= phase.hold_steps if phase.hold_steps else reached
            if done and self.index < len(self.phases) - 1:
                self.index += 1
                self.steps_in_phase = 0
                continue
            break
        self.steps_in_phase += 1
        distance = float(np.linalg.norm(delta))
        if distance > MAX_STEP_M:
            delta = delta * (MAX_STEP_M / distance)
        step_rotation = _rotation_step(rotation, goal_rotation, MAX_TURN_RAD)
        gripper = env.interface.gripper_action(phase.gripper_open)
        if env.interface.action_space == "ee_delta":
            return np.array([*(rotation.T @ delta), *matrix_to_rpy(step_rotation), gripper], dtype=np.float32)
        joints = self.ik.solve(position + delta, rotation @ step_rotation, env.commanded_qpos).qpos
        return np.array([*joints, gripper], dtype=np.float32)


class RandomPolicy:
    """Uniform samples of the env's action box (seeded)."""

    def __init__(self, env: object, seed: int | None = None) -> None:
        self.space = env.action_space  # type: ignore[attr-defined]
        self.space.seed(seed)

    def reset(self) -> None:
        """Nothing to plan."""

    def __call__(self, observation: object = None) -> np.ndarray:
        """A uniform sample of the action box."""
        return np.asarray(self.space.sample(), dtype=np.float32)


POLICIES = {"oracle": OraclePolicy, "random": RandomPolicy}
