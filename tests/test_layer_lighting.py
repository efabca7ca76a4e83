"""Fitting the layer's light intensities: known intensities are recovered, a worse fit is refused."""

from __future__ import annotations

import copy
import dataclasses

import mujoco
import numpy as np
import pytest

from rebot_lerobot.calibrate.layer_lighting import LayerLighting, fit_layer_lighting, nonnegative_least_squares
from rebot_lerobot.synth.variant import layer_gain
from rebot_lerobot.twin.camera import camera_preset
from rebot_lerobot.twin.scene import TWIN_LIGHTING, Scene, SceneConfig


def test_nonnegative_least_squares_matches_the_constrained_optimum() -> None:
    rng = np.random.default_rng(0)
    basis = rng.random((200, 3))
    exact = np.array([0.3, 0.0, 1.2])
    np.testing.assert_allclose(nonnegative_least_squares(basis, basis @ exact), exact, atol=1e-9)
    # a target that wants a negative weight gets 0 there, and nothing better exists on the boundary
    target = basis @ np.array([0.5, -0.4, 0.8])
    x = nonnegative_least_squares(basis, target)
    assert (x >= 0).all() and x[1] == 0
    cost = np.sum((basis @ x - target) ** 2)
    for _ in range(200):
        other = np.abs(x + rng.normal(0, 0.05, 3))
        assert np.sum((basis @ other - target) ** 2) >= cost - 1e-9


@pytest.mark.robot_models
def test_the_intensities_a_robot_was_lit_with_are_found() -> None:
    camera = camera_preset("simplerenv_bridge").scaled(320, 240)
    scene = Scene(SceneConfig("widowx_250s", {"image_0": camera}, max_visual_faces=2000))
    key, target = np.array([0.1, -0.7, 1.5]), np.array([0.25, 0.0, 0.0])
    states, frames = [], []
    truth = (np.full(3, 0.15), np.full(3, 0.2), np.full(3, 0.75))  # grey lights, as the fit assumes
    for qpos in ([0.0, -0.5, 0.6, 0.0, 0.8, 0.0], [0.3, 0.3, 0.0, 0.0, 1.2, 0.0], [-0.3, 0.4, -0.2, 0.0, 1.0, 0.3]):
        scene.reset(np.array(qpos))
        states.append(copy.copy(scene.data))
    key_id = scene.model.light("key").id
    built = scene.model.light_pos[key_id].copy(), scene.model.light_dir[key_id].copy()
    scene.set_lighting(*truth, key, target)
    for state in states:
        state.light_xpos[:] = scene.data.light_xpos
        state.light_xdir[:] = scene.data.light_xdir
        frames.append(scene.render_layer("image_0", data=state)[0])
    scene.set_lighting(*(np.array(v) for v in TWIN_LIGHTING), built[0], built[0] + built[1])  # the twin as built
    lighting = fit_layer_lighting(scene, states[:2], {"image_0": np.stack(frames[:2])}, key, target)
    # 9.2 -> 2.4 when written: the black robot's unit-light renders are a few levels each, so their rounding
    # to 8 bits, not the model, bounds the fit (a sum of renders matches the combined render to 0.5 levels).
    assert lighting is not None and lighting.rms_fitted < 0.35 * lighting.rms_default
    # The intensities themselves are not what is asked (ambient, headlight and a key near the camera light
    # the surfaces it sees nearly alike); the look is, also in a pose the fit did not see (the last).
    assert LayerLighting.from_json(lighting.to_json()) == lighting
    # the scene is back to its own lighting, and the fitted one draws the "real" frames again
    np.testing.assert_allclose(scene.model.vis.headlight.ambient, TWIN_LIGHTING[0], atol=1e-6)
    np.testing.assert_allclose(scene.model.light_pos[key_id], built[0], atol=1e-9)

    def errors() -> list[float]:
        out = []
        for state, frame in zip(states, frames, strict=True):
            state.light_xpos[:] = scene.data.light_xpos
            state.light_xdir[:] = scene.data.light_xdir
            drawn, mask = scene.render_layer("image_0", data=state)
            assert mask.sum() > 300
            out.append(float(np.abs(drawn[mask].astype(int) - frame[mask].astype(int)).mean()))
        return out

    default = errors()
    lighting.apply(scene)
    fitted = errors()
    assert all(f < 0.4 * d for f, d in zip(fitted, default, strict=True)), (fitted, default)
    # frames the default lighting already draws best are left to it
    scene.set_lighting(*(np.array(v) for v in TWIN_LIGHTING), built[0], built[0] + built[1])
    for state in states:
        state.light_xpos[:] = scene.data.light_xpos
        state.light_xdir[:] = scene.data.light_xdir
    default_frames = np.stack([scene.render_layer("image_0", data=s)[0] for s in states[:2]])
    assert fit_layer_lighting(scene, states[:2], {"image_0": default_frames}) is None
    scene.close()


@pytest.mark.robot_models
def test_a_fitted_key_shades_the_links_it_cannot_reach() -> None:
    """A robot lit by a shadow-casting lamp and light from above: the fit finds both, and the look needs the
    shadows (the same intensities without them draw it worse)."""
    camera = camera_preset("simplerenv_bridge").scaled(320, 240)
    scene = Scene(SceneConfig("widowx_250s", {"image_0": camera}, max_visual_faces=2000))
    key, target = np.array([0.0, -0.1, 1.6]), np.array([0.25, 0.0, 0.0])  # nearly overhead: links shade links
    truth = (np.full(3, 0.2), np.full(3, 0.15), np.full(3, 0.6))
    overhead = np.full(3, 0.4)
    states = []
    for qpos in ([0.0, -0.5, 0.6, 0.0, 0.8, 0.0], [0.3, 0.3, 0.0, 0.0, 1.2, 0.0], [-0.3, 0.4, -0.2, 0.0, 1.0, 0.3]):
        scene.reset(np.array(qpos))
        states.append(copy.copy(scene.data))
    key_id = scene.model.light("key").id
    built = scene.model.light_pos[key_id].copy(), scene.model.light_dir[key_id].copy()

    def draw() -> list[tuple[np.ndarray, np.ndarray]]:
        for state in states:
            state.light_xpos[:] = scene.data.light_xpos
            state.light_xdir[:] = scene.data.light_xdir
        return [scene.render_layer("image_0", data=state) for state in states]

    scene.set_lighting(*truth, key, target, overhead, key_shadow=True)
    shaded = draw()
    scene.set_lighting(*truth, key, target, overhead)
    unshaded = draw()
    # the poses do shade some of the robot's own pixels, and the renderer is left without shadows
    for (lit, mask), (plain, _) in zip(shaded, unshaded, strict=True):
        assert (np.abs(lit.astype(int) - plain.astype(int)).max(axis=-1)[mask] > 8).sum() > 100
    assert not scene._renderer("image_0").scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW]
    scene.set_lighting(*(np.array(v) for v in TWIN_LIGHTING), built[0], built[0] + built[1])
    frames = np.stack([rgb for rgb, _ in shaded])
    lighting = fit_layer_lighting(scene, states[:2], {"image_0": frames[:2]}, key, target)
    assert lighting is not None and lighting.key_shadow and lighting.overhead[0] > 0.1
    assert LayerLighting.from_json(lighting.to_json()) == lighting
    assert not scene.model.light_castshadow[key_id]  # the fit leaves the twin as built

    def error(fitted: LayerLighting) -> float:
        fitted.apply(scene)
        drawn = draw()
        return float(np.mean([np.abs(rgb[m].astype(int) - f[m].astype(int)).mean()
                              for (rgb, m), f in zip(drawn, frames, strict=True)]))  # fmt: skip

    with_shadows = error(lighting)  # over the three poses: the third the fit did not see
    without = error(dataclasses.replace(lighting, key_shadow=False))
    assert with_shadows < 0.5 * without, (with_shadows, without)
    scene.close()


@pytest.mark.robot_models
def test_the_colour_gain_is_measured_on_the_layer_as_drawn() -> None:
    """``--appearance-match``'s gain against frames the layer itself drew is 1, self-shadows included (measured
    on the segmentation pass's shadowless colour it was 0.82: the shaded arm darkened twice)."""
    scene = Scene(SceneConfig("widowx_250s", {"image_0": camera_preset("simplerenv_bridge").scaled(320, 240)},
                              max_visual_faces=2000))  # fmt: skip
    scene.reset(np.array([0.0, -0.5, 0.6, 0.0, 0.8, 0.0]))
    state = copy.copy(scene.data)
    lights = (np.full(3, 0.2), np.full(3, 0.15), np.full(3, 0.6))
    key, target = np.array([0.0, -0.1, 1.6]), np.array([0.25, 0.0, 0.0])
    for shadow in (False, True):
        scene.set_lighting(*lights, key, target, np.full(3, 0.4), key_shadow=shadow)
        state.light_xpos[:] = scene.data.light_xpos
        state.light_xdir[:] = scene.data.light_xdir
        drawn, _ = scene.render_layer("image_0", data=state)
        np.testing.assert_allclose(layer_gain(scene, "image_0", state, drawn), 1.0, atol=1e-6)
    # the shadows are in the layer only: the segmentation pass's colour is the unshaded one
    plain = scene.render("image_0", hide_table=True, data=state)
    robot = plain["robot_mask"]
    assert plain["rgb"][robot].mean() > drawn[robot].mean() + 2
    scene.close()
