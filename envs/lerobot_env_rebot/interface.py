"""The data interface of each robot type: what a policy trained on this project's datasets sees and sends.

* **Bridge** (``widowx_250s``): camera ``image_0``; state ``(7,)`` = end-effector xyz (m), roll,
  pitch, yaw (rad, static x-y-z) and gripper open (1 = open); action ``(7,)`` = end-effector delta in
  the end-effector frame (``dp = R_t^T (p_{t+1} - p_t)``, ``R_{t+1} = R_t Rpy(a[3:6])``) and the
  gripper command (1 = open; opens at >= 0.5).
* **DROID** (``franka_panda_robotiq_2f85``): cameras ``exterior_1_left``, ``exterior_2_left``; state
  ``(8,)`` = 7 arm joint positions (rad) and gripper position (0 = open .. 1 = closed); action
  ``(8,)`` = commanded joint positions and gripper (closes at > 0.5).

The gripper value in the state is the command the env executes (binarised), not a measured width.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rebot_lerobot.geometry import matrix_to_rpy
from rebot_lerobot.sources.samples import BRIDGE_ACTION_NAMES, BRIDGE_STATE_NAMES, DROID_JOINT_NAMES
from rebot_lerobot.twin.scene import Scene


@dataclass(frozen=True)
class RobotInterface:
    """Observation and action conventions of one robot type's datasets.

    Attributes:
        robot_type: Robot twin key.
        action_space: :class:`~rebot_lerobot.replay.controller.ActionExecutor` action space.
        cameras: Camera names (``observation.images.<name>``).
        state_names: Names of the state vector's entries.
        action_names: Names of the action vector's entries.
    """

    robot_type: str
    action_space: str
    cameras: tuple[str, ...]
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]

    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    @property
    def action_dim(self) -> int:
        return len(self.action_names)

    def action_bounds(self, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` float32 of the action box."""
        if self.action_space == "ee_delta":
            # Bridge's 5 Hz deltas stay within 5 cm and 0.25 rad (larger ones are executed too).
            return (
                np.array([-0.05] * 3 + [-0.25] * 3 + [0.0], dtype=np.float32),
                np.array([0.05] * 3 + [0.25] * 3 + [1.0], dtype=np.float32),
            )
        low, high = scene.arm_joint_range.T
        return np.array([*low, 0.0], dtype=np.float32), np.array([*high, 1.0], dtype=np.float32)

    def gripper_open(self, action: np.ndarray) -> bool:
        """Whether ``action`` opens the gripper."""
        if self.action_space == "ee_delta":
            return bool(action[-1] >= 0.5)  # Bridge: 1 = open
        return bool(action[-1] <= 0.5)  # DROID: 1 = closed

    def state(self, scene: Scene, gripper_open: bool) -> np.ndarray:
        """The dataset's state vector of the twin now, float32."""
        if self.action_space == "ee_delta":
            position, rotation = scene.ee_pose()
            return np.array([*position, *matrix_to_rpy(rotation), float(gripper_open)], dtype=np.float32)
        return np.array([*scene.arm_qpos(), 0.0 if gripper_open else 1.0], dtype=np.float32)

    def gripper_action(self, gripper_open: bool) -> float:
        """The action's last entry that opens (or closes) the gripper."""
        if self.action_space == "ee_delta":
            return 1.0 if gripper_open else 0.0
        return 0.0 if gripper_open else 1.0


INTERFACES: dict[str, RobotInterface] = {
    "widowx_250s": RobotInterface(
        "widowx_250s", "ee_delta", ("image_0",), tuple(BRIDGE_STATE_NAMES), tuple(BRIDGE_ACTION_NAMES)
    ),
    "franka_panda_robotiq_2f85": RobotInterface(
        "franka_panda_robotiq_2f85",
        "joint_position",
        ("exterior_1_left", "exterior_2_left"),
        (*DROID_JOINT_NAMES, "gripper"),
        (*DROID_JOINT_NAMES, "gripper"),
    ),
}
"""Robot type -> its datasets' interface."""
