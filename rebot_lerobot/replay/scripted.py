"""A scripted pick-and-place episode for the WidowX twin, in the Bridge dataset's conventions.

Used where no real episode is at hand: the default ``rebot/Replay-v0`` env, tests, and the demo
without ``../shared``. The trajectory (approach, descend, close, lift, carry, lower, open, retreat)
is given as end-effector poses; actions, state and gripper signal are derived from it exactly as in
BridgeData (``dp = R_t^T (p_{t+1} - p_t)``, ``R_{t+1} = R_t Rpy(drpy)``, gripper command 1 = open).
It carries no video of its own: its camera frames are a plain grey image, which is all a replay
needs. ``rebot_lerobot.sample`` renders such episodes with a carried object into a real-looking
sample dataset.
"""

from __future__ import annotations

import numpy as np

from rebot_lerobot.episode import Episode, Provenance
from rebot_lerobot.frames import CallableFrames
from rebot_lerobot.geometry import matrix_to_rpy, rpy_to_matrix
from rebot_lerobot.sources.samples import BRIDGE_ACTION_NAMES, BRIDGE_STATE_NAMES
from rebot_lerobot.twin.camera import camera_preset


def _segment(start: np.ndarray, stop: np.ndarray, frames: int) -> np.ndarray:
    return start + (stop - start) * np.linspace(0, 1, frames + 1)[1:, None]


def scripted_pick_place(
    pick_xy_m: tuple[float, float] = (0.32, 0.02),
    place_xy_m: tuple[float, float] = (0.28, -0.12),
    grasp_height_m: float = 0.025,
    fps: float = 5.0,
    closed_level: float = 0.6,
) -> Episode:
    """A WidowX pick-and-place episode with the table top at z = 0.

    Args:
        pick_xy_m: Where the object is grasped (robot base frame, metres).
        place_xy_m: Where it is released.
        grasp_height_m: End-effector (``ee_gripper_link``) height when grasping, metres.
        fps: Frame rate, Hz.
        closed_level: Gripper closure reached on the object (0..1).
    """
    above = 0.12
    pick, place = np.array([*pick_xy_m, above]), np.array([*place_xy_m, above])
    start = np.array([0.22, 0.0, 0.16])
    low_pick, low_place = np.array([*pick_xy_m, grasp_height_m]), np.array([*place_xy_m, grasp_height_m + 0.01])
    waypoints = [
        (start, 1, 0.0),
        (pick, 5, 0.0),
        (low_pick, 4, 0.0),
        (low_pick, 3, 1.0),  # close
        (pick, 4, 1.0),
        (place, 6, 1.0),
        (low_place, 3, 1.0),
        (low_place, 3, 0.0),  # open
        (place, 3, 0.0),
    ]
    positions, closing = [start[None]], [0.0]
    for target, frames, close in waypoints[1:]:
        positions.append(_segment(positions[-1][-1], target, frames))
        closing.extend([close] * frames)
    position = np.concatenate(positions)
    command_closed = np.array(closing)
    length = len(position)
    yaw = np.linspace(0.0, 0.3, length)
    rotations = [rpy_to_matrix([np.pi, 0.0, y]) for y in yaw]
    rpy = np.array([matrix_to_rpy(r) for r in rotations])
    # The real gripper lags its command by about a frame and stops at the object's width.
    gripper = np.zeros(length)
    for t in range(1, length):
        gripper[t] = closed_level * command_closed[t - 1] if command_closed[t - 1] else 0.5 * gripper[t - 1]
    gripper[gripper < 0.02] = 0.0
    action = np.zeros((length, 7))
    for t in range(length - 1):
        action[t, :3] = rotations[t].T @ (position[t + 1] - position[t])
        action[t, 3:6] = matrix_to_rpy(rotations[t].T @ rotations[t + 1])
        action[t, 6] = 1.0 - command_closed[t + 1]
    action[-1, 6] = 1.0 - command_closed[-1]
    state = np.concatenate([position, rpy, (1.0 - command_closed)[:, None]], axis=1)
    camera = camera_preset("simplerenv_bridge").scaled(320, 240)
    grey = np.full((camera.height, camera.width, 3), 128, dtype=np.uint8)
    frames = CallableFrames(lambda index: grey, length, camera.height, camera.width)
    return Episode(
        episode_id="scripted/pick_place",
        cameras={"image_0": frames},
        action=action,
        state=state,
        gripper=gripper,
        instruction="put the green cube on the plate",
        fps=fps,
        robot_type="widowx_250s",
        provenance=Provenance(
            "scripted", 0, "synthetic", {"pick_xy_m": list(pick_xy_m), "place_xy_m": list(place_xy_m)}
        ),
        action_names=BRIDGE_ACTION_NAMES,
        state_names=BRIDGE_STATE_NAMES,
        ee_pose=np.concatenate([position, rpy], axis=1),
        calibration={"image_0": camera},
    )
