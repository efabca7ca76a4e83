"""ReplayEnv: Gymnasium API conformance, determinism, and replays that really carry (or drop) objects."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rebot_lerobot.replay  # noqa: F401 - registers the envs
from rebot_lerobot.replay.env import ReplayEnv, ReplayError
from rebot_lerobot.replay.scripted import scripted_pick_place
from rebot_lerobot.sources.samples import SamplesSource
from tests.conftest import shared_path

pytestmark = pytest.mark.robot_models

REBOT_ENV_IDS = [env_id for env_id in gym.registry if env_id.startswith("rebot/")]


@pytest.fixture(scope="module")
def scripted():  # type: ignore[no-untyped-def]
    return scripted_pick_place()


def test_envs_are_registered() -> None:
    assert "rebot/Replay-v0" in REBOT_ENV_IDS


@pytest.mark.parametrize("env_id", REBOT_ENV_IDS)
@pytest.mark.parametrize("obs_mode", ["pixels", "state"])
def test_check_env_and_seeded_determinism(env_id: str, obs_mode: str) -> None:
    env = gym.make(env_id, object="green_cube", image_scale=0.25, obs_mode=obs_mode, randomize_object=True)
    check_env(env.unwrapped)
    first, _ = env.reset(seed=7)
    second, _ = env.reset(seed=7)
    third, _ = env.reset(seed=8)
    assert np.array_equal(first["agent_pos"], second["agent_pos"])
    action = env.action_space.sample()
    step_a = env.step(action)[0]
    env.reset(seed=7)
    step_b = env.step(action)[0]
    assert np.array_equal(step_a["agent_pos"], step_b["agent_pos"])
    if obs_mode == "pixels":
        assert all(np.array_equal(first["pixels"][k], second["pixels"][k]) for k in first["pixels"])
        assert any(not np.array_equal(first["object_mask"][k], third["object_mask"][k]) for k in first["pixels"])
        assert env.render().shape == next(iter(first["pixels"].values())).shape
    env.close()


def test_scripted_pick_place_carries_a_cube_and_rejects_what_cannot_work(scripted) -> None:  # type: ignore[no-untyped-def]
    carried = ReplayEnv(scripted, object="green_cube", obs_mode="state").replay()
    assert carried.validation.accepted, carried.validation.reason
    assert carried.validation.max_lift_m > 0.05
    assert np.median(carried.position_error_m) < 0.005
    too_big = ReplayEnv(scripted, object="box:0.25x0.25x0.1", obs_mode="state").replay()
    assert not too_big.validation.accepted
    # validation is not vacuous: the same cube 10 cm from the grasp point is not carried
    shifted = ReplayEnv(scripted, object="green_cube", obs_mode="state", object_offset_m=(0.1, 0.0)).replay()
    assert not shifted.validation.accepted and "left the gripper" in shifted.validation.reason
    # stopped at its first failing frame, a rejected replay is rejected alike and plays fewer frames
    frames: list[int] = []
    stopped = ReplayEnv(scripted, object="green_cube", obs_mode="state", object_offset_m=(0.1, 0.0)).replay(
        frame_callback=lambda t, obs: frames.append(t), stop_when_rejected=True
    )
    assert not stopped.validation.accepted and stopped.validation.reason == shifted.validation.reason.replace(
        f"{shifted.validation.max_distance_m * 100:.1f}", f"{stopped.validation.max_distance_m * 100:.1f}"
    )
    assert frames == list(range(len(frames))) and len(frames) == len(stopped.object_center_m) < scripted.length
    # an accepted one plays to the end, as without
    again = ReplayEnv(scripted, object="green_cube", obs_mode="state").replay(stop_when_rejected=True)
    assert again.validation.accepted and np.array_equal(again.object_center_m, carried.object_center_m)


def test_policy_rollout_reports_success(scripted) -> None:  # type: ignore[no-untyped-def]
    env = ReplayEnv(scripted, object="green_cube", obs_mode="state")
    env.reset(seed=0)
    successes = []
    for t in range(scripted.length - 1):
        *_, truncated, info = env.step(scripted.action[t])
        successes.append(info["is_success"])
    assert truncated and successes[-1] and not successes[0]
    assert set(info) >= {"distance_m", "grasped", "is_success"}


def test_bad_actions_and_options(scripted) -> None:  # type: ignore[no-untyped-def]
    env = ReplayEnv(scripted, object=None, obs_mode="state")
    env.reset(seed=0)
    with pytest.raises(ReplayError, match="non-finite"):
        env.step(np.full(7, np.nan))
    with pytest.raises(ReplayError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ReplayError, match="tracking"):
        ReplayEnv(scripted, tracking="teleport")


def test_real_bridge_episode_state_tracking_and_replay() -> None:
    episode = SamplesSource(shared_path("data", "bridge_v2"), "bridge").load(0)
    result = ReplayEnv(episode, object="green_cube", obs_mode="state", tracking="state").replay()
    assert np.median(result.position_error_m) < 0.005 and np.degrees(np.median(result.rotation_error_rad)) < 3
    assert result.plan.events.t_grasp == 10 and result.validation.accepted


def test_droid_object_mask_matches_its_projection_in_both_exterior_views() -> None:
    from rebot_lerobot.replay.env import default_cameras

    episode = SamplesSource(shared_path("data", "droid"), "droid").load(3)
    cameras = default_cameras(episode)
    assert set(cameras) == {"exterior_1_left", "exterior_2_left"}
    env = ReplayEnv(episode, object="green_cube", cameras=cameras, tracking="state", obs_mode="state")
    checked = 0
    env.reset(seed=0)
    for t in range(episode.length - 1):
        if t in (0, env.plan.events.t_grasp + 8):
            center = env.object_center()
            for name, camera in cameras.items():
                mask = env.scene.render(name)["object_mask"]
                if mask.sum() < 20:
                    continue  # hidden behind the gripper in this view
                ys, xs = np.nonzero(mask)
                u, v = camera.project(center[None])[0]
                assert np.hypot(xs.mean() - u, ys.mean() - v) < 4.0, (name, t)
                checked += 1
        env.step(episode.action[t])
    assert checked >= 3
