"""Test data made here: sample-layout episodes with real mp4 files, written with PyAV."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rebot_lerobot.video import write_mp4


def moving_square_frames(num_frames: int, height: int = 48, width: int = 64, seed: int = 0) -> np.ndarray:
    """``(T, H, W, 3)`` uint8 frames of a coloured square sliding over a gradient background."""
    rng = np.random.default_rng(seed)
    colour = rng.integers(64, 255, size=3, dtype=np.uint8)
    yy, xx = np.mgrid[0:height, 0:width]
    background = np.stack([xx * 255 // width, yy * 255 // height, np.full_like(xx, 96)], axis=-1).astype(np.uint8)
    frames = np.repeat(background[None], num_frames, axis=0)
    size = max(4, height // 4)
    for t in range(num_frames):
        x = int((width - size) * t / max(1, num_frames - 1))
        frames[t, height // 3 : height // 3 + size, x : x + size] = colour
    return frames


def write_video(path: Path, frames: np.ndarray, fps: int = 5) -> None:
    """Encode ``frames`` as an h264 mp4 (what the real samples use)."""
    write_mp4(path, frames, fps)


def bridge_annotation(num_frames: int, seed: int = 0, instruction: str = "put the green cube on the towel") -> dict:
    """An ``annotation.json`` in the Bridge sample layout: ``T`` states, ``T - 1`` actions."""
    rng = np.random.default_rng(seed)
    state = np.zeros((num_frames, 7))
    state[:, 0] = np.linspace(0.25, 0.35, num_frames)
    state[:, 1] = rng.uniform(-0.1, 0.1)
    state[:, 2] = 0.1 + 0.05 * np.sin(np.linspace(0, np.pi, num_frames))
    state[:, 3] = np.pi - 0.05
    closed = (np.arange(num_frames) >= num_frames // 3) & (np.arange(num_frames) < 2 * num_frames // 3)
    state[:, 6] = np.where(closed, 0.0, 1.0)
    action = np.zeros((num_frames - 1, 7))
    action[:, :6] = np.diff(state[:, :6], axis=0)
    action[:, 6] = state[1:, 6]
    return {
        "texts": [instruction],
        "episode_id": str(seed),
        "state": state.tolist(),
        "action": action.tolist(),
        "continuous_gripper_state": np.where(closed, 0.7, 0.0).tolist(),
    }


def write_bridge_samples(root: Path, num_episodes: int = 4, num_frames: int = 12) -> Path:
    """Write ``root/episode_<i>/{annotation.json, rgb.mp4}`` for ``num_episodes`` episodes."""
    for i in range(num_episodes):
        folder = root / f"episode_{i}"
        folder.mkdir(parents=True)
        length = num_frames + i
        (folder / "annotation.json").write_text(json.dumps(bridge_annotation(length, seed=i)))
        write_video(folder / "rgb.mp4", moving_square_frames(length, seed=i))
    return root


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """Peak signal-to-noise ratio in dB between two uint8 images."""
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0**2 / mse)


def lab_widowx(scale: float, episode_index: int) -> tuple[object, object, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """A WidowX lab scene 0 episode rendered at ``scale`` of 640x480: its layout, episode (frames with the key
    light's shadows), frames and the true robot-free, object-free background of every frame."""
    from rebot_lerobot.labscene import WIDOWX

    return lab_scene_episode(WIDOWX, 0, scale, episode_index)


def lab_scene_episode(
    robot_type: str, scene: int, scale: float, episode_index: int
) -> tuple[object, object, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """A lab scene's episode (``rebot_lerobot.labscene``, seed 0) rendered at ``scale`` of the robot's size: its
    layout, episode, frames and the true robot-free, object-free background of every frame, per camera."""
    import dataclasses

    from rebot_lerobot.frames import ArrayFrames
    from rebot_lerobot.labscene import ORIGINAL_OBJECTS, lab_episode, lab_layout, render_lab_episode, scaled_layout

    layout = scaled_layout(lab_layout(robot_type, scene, 0), scale)
    motion = lab_episode(layout, episode_index)
    render = render_lab_episode(layout, motion, ORIGINAL_OBJECTS[robot_type])
    episode = dataclasses.replace(motion, cameras={n: ArrayFrames(f) for n, f in render.frames.items()})
    backgrounds = {n: np.ascontiguousarray(np.broadcast_to(b, render.frames[n].shape))
                   for n, b in render.background.items()}  # fmt: skip
    return layout, episode, render.frames, backgrounds
