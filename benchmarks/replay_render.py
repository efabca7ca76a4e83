"""Render time of the twin per frame and camera, and replay time per episode (prints figures).

MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl .venv/bin/python benchmarks/replay_render.py
"""

from __future__ import annotations

import statistics
import time

from rebot_lerobot.replay.env import ReplayEnv
from rebot_lerobot.replay.scripted import scripted_pick_place
from rebot_lerobot.twin.camera import camera_preset, look_at_camera


def time_renders(robot_episode, camera, label: str, frames: int = 20) -> None:  # type: ignore[no-untyped-def]
    env = ReplayEnv(robot_episode, object="green_cube", cameras={"cam": camera}, obs_mode="state")
    env.reset(seed=0)
    scene = env.scene
    started = time.perf_counter()
    scene.render("cam")
    first = time.perf_counter() - started
    rgb_seg, with_depth = [], []
    for _ in range(frames):
        started = time.perf_counter()
        scene.render("cam")
        rgb_seg.append(time.perf_counter() - started)
        started = time.perf_counter()
        scene.render("cam", depth=True)
        with_depth.append(time.perf_counter() - started)
    print(
        f"{label}: {camera.width}x{camera.height} first render (renderer creation) {first * 1e3:.0f} ms; "
        f"RGB + segmentation median {statistics.median(rgb_seg) * 1e3:.1f} ms/frame/camera; "
        f"+ depth {statistics.median(with_depth) * 1e3:.1f} ms"
    )
    env.close()


def main() -> None:
    episode = scripted_pick_place()
    time_renders(episode, camera_preset("simplerenv_bridge"), "WidowX 640x480")
    from rebot_lerobot.sources.samples import SamplesSource

    try:
        droid = SamplesSource("../shared/data/droid", "droid").load(3)
    except Exception:  # shared data absent
        droid = None
    if droid is not None:
        camera = look_at_camera([1.2, 0.6, 0.8], [0.5, 0.0, 0.1], 640, 480, 55.0)
        time_renders(droid, camera, "Panda+2F-85 640x480")
    started = time.perf_counter()
    result = ReplayEnv(episode, object="green_cube", obs_mode="state").replay()
    print(
        f"replay without rendering: {episode.length} frames in {time.perf_counter() - started:.2f} s "
        f"({result.validation.reason})"
    )


if __name__ == "__main__":
    main()
