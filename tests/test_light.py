"""Fitting the key light to the real robot's shadow: a lab scene's light is found, no shadow gives none."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from rebot_lerobot.calibrate.light import (
    CameraShade,
    LightEstimate,
    LightFitConfig,
    ShadowEvidence,
    core_strength,
    shadow_reference,
)
from rebot_lerobot.episode import Episode
from rebot_lerobot.frames import ArrayFrames
from rebot_lerobot.labscene import ORIGINAL_OBJECTS, WIDOWX, lab_episode, lab_layout, render_lab_episode, scaled_layout
from rebot_lerobot.replay.env import plan_replay
from rebot_lerobot.synth.lighting import episode_light, fit_states, video_frame
from tests.helpers import lab_widowx

pytestmark = pytest.mark.robot_models


@pytest.fixture(scope="module")
def lab() -> tuple[object, Episode, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """A WidowX lab episode at 160x120: its layout, episode (frames with the key light's shadows) and the
    true robot-free, object-free background."""
    return lab_widowx(0.25, 0)


def angle_deg(light: LightEstimate, truth_m: tuple[float, float, float]) -> float:
    found, true = np.subtract(light.position_m, light.target_m), np.subtract(truth_m, light.target_m)
    return float(np.degrees(np.arccos(found @ true / np.linalg.norm(found) / np.linalg.norm(true))))


def test_the_lab_key_light_is_found_and_cached(lab, tmp_path) -> None:
    layout, episode, frames, backgrounds = lab
    light = episode_light(episode, frames, backgrounds, layout.cameras, plan_replay(episode), cache_dir=tmp_path)
    assert light.position_m is not None, light.reason
    assert angle_deg(light, layout.key_light_m) < 8.0
    shade = light.shade("image_0")
    assert light.explained > 0.5 and shade is not None and 0.15 < shade.strength < 0.8
    (entry,) = tmp_path.rglob("*.json")
    assert LightEstimate.from_json(json.loads(entry.read_text())) == light
    entry.write_text(json.dumps({**light.to_json(), "explained": 0.123}))  # what the cache holds is what is read
    again = episode_light(episode, frames, backgrounds, layout.cameras, plan_replay(episode), cache_dir=tmp_path)
    assert again.explained == 0.123


def test_a_larger_video_is_fitted_at_the_working_size(lab) -> None:
    """At 320x240 the twin is drawn and the frames are shrunk to the fit's 160 px: the light is found as at
    160x120 (0.60 / 0.63 degrees from the truth when written) and its penumbra is given in the larger
    video's pixels (the working size's softness, scaled by the camera's width)."""
    layout, episode, frames, backgrounds = lab
    small = episode_light(episode, frames, backgrounds, layout.cameras, plan_replay(episode))
    layout2, episode2, frames2, backgrounds2 = lab_widowx(0.5, 0)
    assert frames2["image_0"].shape[1:3] == (240, 320)
    large = episode_light(episode2, frames2, backgrounds2, layout2.cameras, plan_replay(episode2))
    assert large.position_m is not None and angle_deg(large, layout2.key_light_m) < 2.0
    shade_small, shade_large = small.shade("image_0"), large.shade("image_0")
    assert shade_small is not None and shade_large is not None
    assert shade_large.softness_px == pytest.approx(2 * shade_small.softness_px)
    assert abs(shade_large.strength - shade_small.strength) < 0.05


def test_no_darkening_gives_no_light(lab) -> None:
    layout, episode, frames, _ = lab
    # The frames as their own background: nothing is darker than it, so no light explains anything.
    light = episode_light(episode, frames, frames, layout.cameras, plan_replay(episode))
    assert light.position_m is None and light.shade("image_0") is None
    assert "no light explains the darkening" in light.reason


def test_a_shadow_off_the_robot_is_not_taken_for_its_shadow(lab) -> None:
    layout, episode, frames, backgrounds = lab
    # The same darkening moved by a third of the image: no light puts the twin's shadow there.
    moved = backgrounds.copy()
    ratio = frames["image_0"].astype(np.float32) / np.maximum(backgrounds["image_0"].astype(np.float32), 1.0)
    shifted = np.roll(np.clip(ratio, 0.0, 1.0), frames["image_0"].shape[2] // 3, axis=2)
    moved_frames = {"image_0": (backgrounds["image_0"] * shifted).astype(np.uint8)}
    light = episode_light(episode, moved_frames, moved, layout.cameras, plan_replay(episode))
    assert light.position_m is None and light.explained < 0.3


def test_evidence_and_config_are_checked() -> None:
    frames = np.zeros((2, 8, 8, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="differ in number"):
        ShadowEvidence(frames, frames[:1], np.zeros((2, 8, 8), dtype=bool))
    with pytest.raises(ValueError, match="differ in size"):
        ShadowEvidence(frames, frames, np.zeros((2, 4, 8), dtype=bool))
    with pytest.raises(ValueError, match="width_px"):
        LightFitConfig(width_px=8)


def test_fit_frames_and_video_times() -> None:
    assert fit_states(40, 4).tolist() == [8, 16, 23, 31]
    from rebot_lerobot.twin.camera import camera_preset

    camera = camera_preset("simplerenv_bridge")
    camera.extra["time_offset_frames"] = 1.6  # video frame t shows state t + 1.6
    assert video_frame(10, camera, 40) == 8 and video_frame(0, camera, 40) == 0


def test_estimate_round_trips_through_json() -> None:
    light = LightEstimate((0.1, -0.6, 1.5), (0.3, 0.0, 0.0), 0.52, 0.8, {"image_0": CameraShade(0.4, 6.0, 0.8)})
    assert LightEstimate.from_json(json.loads(json.dumps(light.to_json()))) == light
    assert LightEstimate(None, (0.3, 0.0, 0.0), 0.5, reason="none").shade("image_0") is None
    # the background a synthetic episode used is found again from the light its provenance records
    from rebot_lerobot.synth.lighting import recorded_shadow_tag, shadow_tag

    recorded = json.loads(json.dumps(light.to_json()))
    assert recorded_shadow_tag(recorded, "image_0") == shadow_tag(light)
    assert recorded_shadow_tag(recorded, "image_1") is None and recorded_shadow_tag(None, "image_0") is None
    moved = dataclasses.replace(light, position_m=(0.2, -0.6, 1.5))
    assert shadow_tag(moved) != shadow_tag(light)


def test_cast_shadows_bring_the_composite_closer_to_the_truth(lab, tmp_path) -> None:
    from rebot_lerobot.config import SynthConfig
    from rebot_lerobot.synth.variant import Variant, synthesize_variant
    from tests.helpers import psnr

    options = SynthConfig(source=str(tmp_path), objects=["green_cube"], out=str(tmp_path / "out"))  # push's defaults
    layout, episode, frames, backgrounds = lab
    plan = plan_replay(episode)
    light = episode_light(episode, frames, backgrounds, layout.cameras, plan)
    variant = Variant(0, "green_cube", None, seed=5)
    # The ground truth: the same motion and lights with the new object where the variant puts it.
    truth = render_lab_episode(layout, lab_episode(layout, 0), "green_cube", jitter_seed=variant.seed)
    scores = []
    for used in (None, light):
        synthetic, _, metadata = synthesize_variant(episode, variant, layout.cameras, backgrounds, frames, options,
                                                    plan=plan, light=used)  # fmt: skip
        assert synthetic is not None
        scores.append(psnr(np.stack(list(synthetic.cameras["image_0"])), truth.frames["image_0"]))
    assert metadata["light"] == light.to_json()
    assert scores[1] > scores[0] + 2.0, scores  # 21.8 -> 26.3 dB when written


def test_the_real_robots_shadow_is_removed_from_the_background() -> None:
    from rebot_lerobot.background.episode import compute_backgrounds, remove_cast_shadows
    from rebot_lerobot.replay.twin_render import render_robot_twin
    from rebot_lerobot.synth.lighting import real_shadows, shadow_tag
    from tests.helpers import psnr

    # Lab scene 0, episode 1 at 320x240: the arm's shadow lies on part of the table in every frame where
    # the arm does not, so the temporal fill keeps it (26.9 dB against the true background when written).
    layout = scaled_layout(lab_layout(WIDOWX, 0, 0), 0.5)
    motion = lab_episode(layout, 1)
    render = render_lab_episode(layout, motion, ORIGINAL_OBJECTS[WIDOWX])
    episode = dataclasses.replace(motion, cameras={n: ArrayFrames(f) for n, f in render.frames.items()})
    frames, truth = render.frames, np.broadcast_to(render.background["image_0"], render.frames["image_0"].shape)
    plan, cameras = plan_replay(episode), layout.cameras
    removed = compute_backgrounds(episode, frames, cameras, lambda: render_robot_twin(episode, cameras, "state", plan),
                                  None)  # fmt: skip
    light = episode_light(episode, frames, {n: b.background for n, b in removed.items()}, cameras, plan)
    assert light.position_m is not None, light.reason
    shadows = real_shadows(episode, {n: len(f) for n, f in frames.items()}, cameras, plan, light)
    shadow = shadows["image_0"]
    assert set(shadows) == {"image_0"} and shadow.masks.shape == frames["image_0"].shape[:3]
    darkest = min(float(box[1].min()) for box in shadow.shading if box is not None)
    assert len(shadow.shading) == len(frames["image_0"]) and 0.0 < darkest < 0.9
    # What the segmenter left of the shadow (the background darker than the true one) lies in the masks
    left = removed["image_0"].background.astype(np.float32).mean(-1) < 0.92 * truth.astype(np.float32).mean(-1)
    assert left.mean() > 0.01 and (shadow.masks | removed["image_0"].masks)[left].mean() > 0.95
    clean = remove_cast_shadows(episode, frames, removed, lambda: shadows, light.cameras, shadow_tag(light), None)
    before, after = psnr(removed["image_0"].background, truth), psnr(clean["image_0"].background, truth)
    assert after > before + 4.0, (before, after)  # 26.9 -> 33.0 dB when written
    # No light, no shadow
    no_light = dataclasses.replace(light, position_m=None)
    assert real_shadows(episode, {"image_0": len(frames["image_0"])}, cameras, plan, no_light) == {}


def test_a_shadow_the_background_kept_is_darkening_against_the_reference() -> None:
    rng = np.random.default_rng(0)
    T, H, W = 10, 40, 60
    scene = rng.integers(60, 200, size=(H, W, 3)).astype(np.uint8)
    frames = np.repeat(scene[None], T, axis=0)
    frames[:8, 10:20, 10:30] = (frames[:8, 10:20, 10:30] * 0.6).astype(np.uint8)  # shadowed in 8 of 10 frames
    removed = np.zeros((T, H, W), dtype=bool)
    removed[:, 25:35, 40:50] = True  # the robot, in every frame
    removed[:9, 0:6, 0:6] = True  # a corner shown by one frame only
    background = np.median(frames, axis=0).astype(np.uint8)  # the temporal fill keeps the shadow
    backgrounds = np.repeat(background[None], T, axis=0)
    reference = shadow_reference(frames, backgrounds, removed, margin_fraction=0.0)
    assert reference.shape == frames.shape and reference.dtype == np.uint8
    assert np.array_equal(reference[3, 12:18, 12:28], scene[12:18, 12:28])  # lit again: the shadow darkens
    assert np.array_equal(reference[:, 25:35, 40:50], backgrounds[:, 25:35, 40:50])  # never shown: as given
    assert np.array_equal(reference[:, 0:6, 0:6], backgrounds[:, 0:6, 0:6])  # shown once: too few to raise
    assert np.array_equal(reference[:, 30:, :30], backgrounds[:, 30:, :30])  # unshadowed pixels unchanged
    assert np.all(reference >= backgrounds)  # it only raises
    with pytest.raises(ValueError, match="differ"):
        shadow_reference(frames, backgrounds[:5], removed)


def test_the_strength_is_the_darkened_core_not_the_average_with_what_is_not_seen() -> None:
    """A shadow of strength 0.4 whose core the evidence sees on 18 of its 40 columns (the rest: a static link's
    shadow the reference kept, darkening 0): least squares gives 0.19, the core's darkened pixels 0.4."""
    rng = np.random.default_rng(1)
    n, h, w = 4, 60, 80
    coverage = np.zeros((n, h, w), dtype=np.float32)
    coverage[:, 20:40, 20:60] = 1.0
    coverage[:, 18:20, 20:60] = 0.5  # a penumbra rim, outside the core
    darkening = np.clip(rng.normal(0.0, 0.01, (n, h, w)), 0, 1).astype(np.float32)
    seen = coverage > 0
    seen[:, 20:40, 20:42] = False  # 22 of the core's 40 columns hold a shadow the reference kept
    darkening[seen] = np.clip(0.4 * coverage[seen] + rng.normal(0.0, 0.02, int(seen.sum())), 0, 1)
    valid = np.ones((n, h, w), dtype=bool)
    least_squares = float((darkening * coverage).sum() / (coverage * coverage).sum())
    assert least_squares < 0.25
    assert core_strength(darkening, valid, coverage, 0.05, 0.9, 50) == pytest.approx(0.4, abs=0.01)
    # Too few darkened core pixels (outside the valid ones): no answer, the caller keeps least squares
    few = np.zeros_like(valid)
    few[0, 20:25, 50:55] = True
    assert core_strength(darkening, few, coverage, 0.05, 0.9, 50) is None
    assert core_strength(np.zeros_like(darkening), valid, coverage, 0.05, 0.9, 50) is None
