"""A sample dataset the project renders itself, for machines without the shared real data.

Each episode is a scripted WidowX pick-and-place (``rebot_lerobot.replay.scripted``) replayed in the
twin with a red cube that the gripper really carries, filmed from the Bridge camera over a textured
table, with Bridge's conventions for actions, state and gripper. Written as a LeRobot v3 dataset, it
is a stand-in "real" source: the whole pipeline (background removal, replay with new objects,
compositing) runs on it exactly as on real data.

    python -m rebot_lerobot.sample --out outputs/sample
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rebot_lerobot.episode import Episode, Provenance
from rebot_lerobot.frames import ArrayFrames
from rebot_lerobot.replay.env import ReplayEnv
from rebot_lerobot.replay.scripted import scripted_pick_place
from rebot_lerobot.sinks.lerobot import LeRobotSink, VideoSettings
from rebot_lerobot.twin.camera import camera_preset

SAMPLE_OBJECT = "red_cube"
SAMPLE_IMAGE_SIZE = (320, 240)
SAMPLE_SCENE = "rebot_sample/simplerenv_bridge"
"""Every sample episode is filmed by the same camera: one scene."""


def sample_episode(index: int, seed: int = 0) -> Episode:
    """Sample episode ``index``: pick and place positions vary with ``(seed, index)``."""
    rng = np.random.default_rng([seed, index])
    pick = (float(rng.uniform(0.28, 0.34)), float(rng.uniform(-0.04, 0.06)))
    place = (float(rng.uniform(0.24, 0.30)), float(rng.uniform(-0.14, -0.08)))
    scripted = scripted_pick_place(pick_xy_m=pick, place_xy_m=place)
    camera = camera_preset("simplerenv_bridge").scaled(*SAMPLE_IMAGE_SIZE)
    env = ReplayEnv(scripted, object=SAMPLE_OBJECT, cameras={"image_0": camera}, tracking="state",
                    obs_mode="state", table_height_m=0.0, table_texture=True)  # fmt: skip
    frames: list[np.ndarray] = []
    env.replay(seed=index, frame_callback=lambda t, obs: frames.append(env.scene.render("image_0")["rgb"]))
    env.close()
    return dataclasses.replace(
        scripted,
        episode_id=f"rebot_sample/episode_{index}",
        cameras={"image_0": ArrayFrames(np.stack(frames))},
        instruction="put the red cube on the table",
        provenance=Provenance("rebot_lerobot.sample", index, "synthetic", {"pick_xy_m": pick, "place_xy_m": place}),
        calibration={"image_0": camera},
        scene_id=SAMPLE_SCENE,
        warnings=[],
    )


def write_sample_dataset(out: str | Path, num_episodes: int = 2, seed: int = 0, overwrite: bool = False) -> Path:
    """Render ``num_episodes`` sample episodes into a LeRobot dataset at ``out``."""
    sink = LeRobotSink(out, mode="overwrite" if overwrite else "new", video=VideoSettings(vcodec="h264", crf=18))
    for index in range(num_episodes):
        sink.write(sample_episode(index, seed), index)
    return sink.finalize()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rebot_lerobot.sample", description=__doc__)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    from rebot_lerobot.cli import quiet_libraries

    quiet_libraries()  # lerobot's writer prints a "Map:" bar per episode otherwise
    print(write_sample_dataset(args.out, args.episodes, args.seed, args.overwrite))
    return 0


if __name__ == "__main__":
    sys.exit(main())
