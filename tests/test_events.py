"""Grasp/release detection: robust to noise, chatter, no grasp and several grasps."""

from __future__ import annotations

import numpy as np
import pytest

from rebot_lerobot.replay.events import detect_grasp_events
from rebot_lerobot.sources.samples import SamplesSource
from tests.conftest import shared_path


def pulse(length: int, start: int, stop: int, level: float = 0.7) -> np.ndarray:
    signal = np.zeros(length)
    signal[start:stop] = level
    return signal


def test_clean_grasp() -> None:
    events = detect_grasp_events(pulse(30, 10, 22))
    assert (events.t_grasp, events.t_release) == (10, 22) and events.reason == ""
    assert events.is_grasping(10) and not events.is_grasping(22)


def test_noise_and_chatter_do_not_split_a_grasp() -> None:
    rng = np.random.default_rng(0)
    signal = pulse(40, 12, 30, 0.65) + rng.normal(0, 0.03, 40)
    signal[20] = 0.2  # one-frame dropout
    events = detect_grasp_events(np.clip(signal, 0, 1))
    assert events.segments == [(12, 30)]


def test_no_grasp_is_reported() -> None:
    events = detect_grasp_events(np.full(20, 0.02))
    assert events.t_grasp is None and "never closes" in events.reason


def test_a_twitch_is_not_a_grasp() -> None:
    assert detect_grasp_events(pulse(20, 5, 6, 0.8)).t_grasp is None


def test_several_grasps_policies() -> None:
    signal = pulse(60, 5, 10) + pulse(60, 20, 40) + pulse(60, 50, 55)
    assert detect_grasp_events(signal).segments == [(5, 10), (20, 40), (50, 55)]
    assert (detect_grasp_events(signal).t_grasp, detect_grasp_events(signal).t_release) == (20, 40)
    assert detect_grasp_events(signal, policy="first").t_grasp == 5
    skipped = detect_grasp_events(signal, policy="skip")
    assert skipped.t_grasp is None and "3 grasps" in skipped.reason
    with pytest.raises(ValueError):
        detect_grasp_events(signal, policy="random")


def test_grasp_until_the_end() -> None:
    events = detect_grasp_events(pulse(20, 12, 20))
    assert (events.t_grasp, events.t_release) == (12, 20)


def test_shared_bridge_episodes_have_one_grasp() -> None:
    source = SamplesSource(shared_path("data", "bridge_v2"), "bridge")
    found = [detect_grasp_events(source.load(i).gripper) for i in source.episode_indices()]
    assert [(e.t_grasp, e.t_release) for e in found] == [(10, 22), (12, 24), (11, 24), (21, 36)]
