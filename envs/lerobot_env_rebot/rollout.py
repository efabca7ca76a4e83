"""Rolling a policy out in an env, and the rollout as an :class:`~rebot_lerobot.episode.Episode`.

The episode follows this project's datasets (:mod:`lerobot_env_rebot.interface`): ``T`` frames per
camera with the state observed at each and the action taken from it (action ``t`` moves frame ``t``
to ``t + 1``); the last frame gets a padded action, as ``convert`` does: zero motion and the last
gripper command for Bridge deltas, the last command again for joint positions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from rebot_lerobot.episode import Episode, Provenance
from rebot_lerobot.frames import ArrayFrames
from rebot_lerobot.geometry import matrix_to_rpy


@dataclass
class Rollout:
    """One episode of a policy.

    Attributes:
        task: Task name.
        seed: Reset seed.
        frames: Camera name -> ``T`` uint8 observations (empty without pixels).
        states: ``T`` observed state vectors.
        actions: ``T`` actions (the last one padded).
        ee_poses: ``T`` end-effector poses ``(6,)``: xyz (m), roll, pitch, yaw (rad).
        success: ``info["is_success"]`` at the end.
        grasped: Whether the source was held by both fingers at some step.
        steps: Steps taken.
    """

    task: str
    seed: int
    frames: dict[str, list[np.ndarray]] = field(default_factory=dict)
    states: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    ee_poses: list[np.ndarray] = field(default_factory=list)
    success: bool = False
    grasped: bool = False
    steps: int = 0


def _record(rollout: Rollout, env: gym.Env, observation: dict) -> None:
    rollout.states.append(observation["agent_pos"].copy())
    position, rotation = env.unwrapped.scene.ee_pose()  # type: ignore[attr-defined]
    rollout.ee_poses.append(np.array([*position, *matrix_to_rpy(rotation)], dtype=np.float32))
    for name, frame in observation.get("pixels", {}).items():
        rollout.frames.setdefault(name, []).append(frame)


def run_episode(env: gym.Env, policy: Callable[[dict], np.ndarray], seed: int, max_steps: int | None = None) -> Rollout:
    """Reset ``env`` with ``seed`` and step ``policy`` until the episode ends.

    Args:
        env: An env made with ``gym.make`` (a ``TimeLimit`` ends it) or a bare ``TabletopEnv``.
        policy: Called with each observation; has ``reset()`` when it plans per episode.
        seed: Reset seed.
        max_steps: Step limit (default: the task's episode length).
    """
    unwrapped = env.unwrapped
    observation, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    limit = max_steps or unwrapped.spec_task.max_episode_steps  # type: ignore[attr-defined]
    rollout = Rollout(unwrapped.spec_task.name, seed)  # type: ignore[attr-defined]
    for _ in range(limit):
        action = np.asarray(policy(observation), dtype=np.float32)
        _record(rollout, env, observation)
        rollout.actions.append(action)
        observation, _, terminated, truncated, info = env.step(action)
        rollout.steps += 1
        if terminated or truncated:
            break
    _record(rollout, env, observation)
    last = rollout.actions[-1].copy()
    if unwrapped.interface.action_space == "ee_delta":  # type: ignore[attr-defined]
        last[:-1] = 0.0
    rollout.actions.append(last)
    rollout.success = bool(info["is_success"])
    rollout.grasped = bool(info["grasped_ever"])
    return rollout


def rollout_episode(rollout: Rollout, env: gym.Env, index: int, policy_name: str) -> Episode:
    """The rollout as an episode with this project's dataset keys for the robot type."""
    unwrapped = env.unwrapped
    interface = unwrapped.interface  # type: ignore[attr-defined]
    states = np.stack(rollout.states).astype(np.float32)
    episode_id = f"{rollout.task}/episode_{index}"
    bridge = interface.action_space == "ee_delta"
    cameras = {
        name: ArrayFrames(np.stack(frames), episode_id, f"observation.images.{name}")
        for name, frames in rollout.frames.items()
    }
    return Episode(
        episode_id=episode_id,
        cameras=cameras,
        action=np.stack(rollout.actions).astype(np.float32),
        state=states,
        gripper=(1.0 - states[:, -1] if bridge else states[:, -1]).astype(np.float32),
        instruction=unwrapped.task_description,  # type: ignore[attr-defined]
        fps=float(unwrapped.spec_task.fps),  # type: ignore[attr-defined]
        robot_type=unwrapped.spec_task.robot_type,  # type: ignore[attr-defined]
        provenance=Provenance(
            f"lerobot_env_rebot:{rollout.task}",
            index,
            "synthetic",
            {"seed": rollout.seed, "policy": policy_name, "success": rollout.success, "grasped": rollout.grasped},
        ),
        action_names=list(interface.action_names),
        state_names=list(interface.state_names),
        ee_pose=np.stack(rollout.ee_poses).astype(np.float32),
        joint_positions=None if bridge else states[:, :-1].copy(),
        calibration={name: unwrapped.look.cameras[name] for name in cameras},  # type: ignore[attr-defined]
    )


def frame_strip(frames: list[np.ndarray], count: int = 6) -> np.ndarray:
    """``count`` evenly spaced frames side by side, ``(H, count W, 3)`` uint8."""
    indices = np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int)
    return np.concatenate([frames[i] for i in indices], axis=1)
