"""Folder names from ids."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rebot_lerobot.paths import content_key, episode_folder, pixels_key, safe_component


def test_safe_component_replaces_what_a_file_system_may_not_hold() -> None:
    assert safe_component("exterior_1_left") == "exterior_1_left"
    assert safe_component("a b:c*?") == "a_b_c__"
    assert safe_component("..") == "_"
    assert safe_component("") == "_"


def test_episode_folder_keeps_one_level_per_part() -> None:
    assert episode_folder("bridge_v2/episode_0") == Path("bridge_v2/episode_0")
    assert episode_folder("/droid//ep 3/") == Path("droid/ep_3")
    assert episode_folder("/") == Path("_")


def test_content_key_names_the_meta_and_the_bytes() -> None:
    frames = np.zeros((2, 4, 4, 3), np.uint8)
    key = content_key({"version": 1, "cameras": ["a"]}, [frames])
    assert len(key) == 16 and key == content_key({"cameras": ["a"], "version": 1}, [frames.copy()])  # key order
    assert key != content_key({"version": 2, "cameras": ["a"]}, [frames])
    changed = frames.copy()
    changed[1, 2, 3, 0] = 1
    assert key != content_key({"version": 1, "cameras": ["a"]}, [changed])


def test_pixels_key_names_every_camera_frame_and_background() -> None:
    real = {"b": np.zeros((2, 4, 4, 3), np.uint8), "a": np.ones((2, 4, 4, 3), np.uint8)}
    backgrounds = {name: frames.copy() for name, frames in real.items()}
    key = pixels_key(real, backgrounds, ["a", "b"])
    assert key == pixels_key(real, backgrounds, ["b", "a"])  # cameras in name order
    for which in ("real", "background"):
        changed = {name: frames.copy() for name, frames in (real if which == "real" else backgrounds).items()}
        changed["b"][1, 3, 3, 2] = 9
        args = (changed, backgrounds) if which == "real" else (real, changed)
        assert pixels_key(*args, ["a", "b"]) != key, which
    swapped = {"a": real["b"], "b": real["a"]}  # the same arrays under the other names
    assert pixels_key(swapped, {"a": backgrounds["b"], "b": backgrounds["a"]}, ["a", "b"]) != key
    extra = {**real, "wrist": np.full((2, 4, 4, 3), 7, np.uint8)}  # a camera not asked for is not read
    assert pixels_key(extra, backgrounds, ["a", "b"]) == key != pixels_key(real, backgrounds, ["a"])
