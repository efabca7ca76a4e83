"""One synthetic episode from a source episode: replay a new object, validate, composite, rewrite.

A source episode gives K variants (object, container, seed; :func:`variants_for`). Each is replayed
in the twin with its object (:class:`~rebot_lerobot.replay.env.ReplayEnv`), and only when validation
accepts it is every camera composited over the real background and the instruction rewritten; actions,
state and robot data stay the real ones.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from rebot_lerobot.calibrate.light import LightEstimate
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode, Provenance
from rebot_lerobot.frames import ArrayFrames
from rebot_lerobot.replay.env import ReplayEnv, ReplayPlan, ReplayResult
from rebot_lerobot.synth.composite import CastShadow, CompositeConfig, ShadowBlob, appearance_gain, composite_frame
from rebot_lerobot.synth.instruction import rewrite_instruction
from rebot_lerobot.synth.lighting import light_caster
from rebot_lerobot.timing import stage
from rebot_lerobot.twin.scene import SavedPose, Scene


class VariantPlan(Protocol):
    """What :func:`variants_for` reads of a run (:class:`rebot_lerobot.config.SynthConfig` has it)."""

    objects: Sequence[str]
    containers: Sequence[str]
    per_episode: int
    seed: int


class VariantOptions(Protocol):
    """What :func:`synthesize_variant` reads of a run (:class:`rebot_lerobot.config.SynthConfig` has it)."""

    tracking: str
    shadow_strength: float
    appearance_match: bool
    layer_mesh_faces: int


@dataclass(frozen=True)
class Variant:
    """One synthetic episode to make from a source episode."""

    index: int
    object: str
    container: str | None
    seed: int


def variants_for(config: VariantPlan, episode_index: int) -> list[Variant]:
    """The K variants of a source episode: objects (and containers) cycled, seeds derived."""
    out = []
    for k in range(config.per_episode):
        position = episode_index * config.per_episode + k
        obj = config.objects[position % len(config.objects)]
        container = config.containers[position % len(config.containers)] if config.containers else None
        digest = hashlib.sha256(f"{config.seed}/{episode_index}/{k}".encode()).digest()
        out.append(Variant(k, obj, container, int.from_bytes(digest[:4], "little")))
    return out


def contact_shadow(
    calibration: CameraCalibration, center: np.ndarray, size_m: np.ndarray, table_z: float
) -> ShadowBlob | None:
    """The object's contact shadow: a blob at its footprint on the table, fading with its height (m).

    Args:
        calibration: The camera.
        center: ``(3,)`` object centre in the world, metres.
        size_m: ``(3,)`` object size, metres.
        table_z: Table top height, metres.

    Returns:
        The blob in pixels, or None when the footprint projects behind the camera.
    """
    height = float(center[2] - table_z)
    footprint = np.array([center[0], center[1], table_z])
    uv = calibration.project(footprint[None])[0]
    if not np.isfinite(uv).all():
        return None
    camera_z = float(np.linalg.inv(calibration.T_world_from_camera)[2] @ np.append(footprint, 1.0))
    radius_px = 0.5 * float(max(size_m[0], size_m[1])) * calibration.K[0, 0] / max(camera_z, 1e-3)
    return ShadowBlob((float(uv[0]), float(uv[1])), (radius_px, 0.45 * radius_px), float(np.exp(-height / 0.08)))


def layer_gain(scene: Scene, camera: str, state: mujoco.MjData | SavedPose, real_frame: np.ndarray) -> np.ndarray:
    """Per-channel colour gain ``(3,)`` that maps the layer's robot to the real frame's robot pixels there.

    The robot apart from the object comes from the segmentation pass; its colour is the layer's as composited
    (:meth:`~rebot_lerobot.twin.scene.Scene.render_layer`, with the key's self-shadows where the layer has
    them: measured on a render without them, the gain darkened an already shaded arm a second time, 0.82 on a
    WidowX that needed 1.0).
    """
    # render's own colour pass goes unused (about one 640x480 pass, 15-20 ms): a masks-only pass would make a second,
    # unmultisampled renderer, a second MjrContext (53-89 ms even in the thread's shared GL context, ad hoc).
    masks = scene.render(camera, hide_table=True, data=state)
    drawn, _ = scene.render_layer(camera, data=state)
    robot = masks["robot_mask"] | masks["container_mask"]
    return appearance_gain(drawn, robot, real_frame, robot)


def synthesize_variant(
    episode: Episode,
    variant: Variant,
    cameras: dict[str, CameraCalibration],
    backgrounds: dict[str, np.ndarray],
    real: dict[str, np.ndarray],
    config: VariantOptions,
    extra_cameras: dict[str, np.ndarray] | None = None,
    plan: ReplayPlan | None = None,
    light: LightEstimate | None = None,
) -> tuple[Episode | None, ReplayResult, dict[str, object]]:
    """Replay one variant; when accepted, composite every camera and build the synthetic episode.

    Args:
        episode: The source episode.
        variant: Object, container and seed.
        cameras: Camera -> calibration at the frames' size.
        backgrounds: Camera -> ``(T, H, W, 3)`` uint8 background (robot and original object removed).
        real: Camera -> ``(T, H, W, 3)`` uint8 real frames (for appearance matching and the output size).
        config: Tracking mode, shadow strength, appearance matching.
        extra_cameras: Cameras kept with their real frames (not composited).
        plan: The episode's replay plan, when already made (shared by every variant).
        light: The scene's fitted key light (:func:`rebot_lerobot.synth.lighting.episode_light`): the sim
            robot and objects cast their shadow from it in the cameras it has a shade for, and are lit with
            its layer intensities when it has them. None: contact shadows only, the twin's own lighting.

    Returns:
        ``(synthetic episode or None when validation rejects the replay, the replay, metadata)``.
    """
    env = ReplayEnv(
        episode, object=variant.object, container=variant.container, cameras=cameras, tracking=config.tracking,
        obs_mode="state", randomize_object=True, plan=plan, max_visual_faces=config.layer_mesh_faces or None,
    )  # fmt: skip
    if light is not None and light.layer is not None:
        light.layer.apply(env.scene)  # the model's lights, as every saved pose is drawn with them
    # The physics runs first with the pose of every frame saved; only an accepted replay is rendered
    # (rendering is ~90% of a variant's replay, and validation rejects many variants).
    states: list[SavedPose] = []
    object_centers: list[np.ndarray] = []

    def keep(t: int, observation: dict) -> None:
        states.append(env.scene.save_pose())
        center = env.object_center()
        object_centers.append(center if center is not None else np.full(3, np.nan))

    with stage("variant replay"):
        # A rejected replay stops at its first failing frame: the physics after it would change nothing.
        result = env.replay(seed=variant.seed, frame_callback=keep, stop_when_rejected=True)
    obj, container = env.object, env.container
    table_z = env.plan.table_height_m
    validation = result.validation
    rewrite = rewrite_instruction(
        episode.instruction,
        obj.phrase,
        container.phrase if container is not None else None,  # type: ignore[attr-defined]
    )
    metadata: dict[str, object] = {
        "source_episode_id": episode.episode_id,
        "variant": variant.index,
        "object": variant.object,
        "object_phrase": obj.phrase,  # type: ignore[attr-defined]
        "container": variant.container,
        "seed": variant.seed,
        "tracking": config.tracking,
        "validation": validation.to_json() if validation else None,
        "instruction": rewrite.to_json(),
        "cameras": {name: c.to_json() for name, c in cameras.items()},
        "light": light.to_json() if light is not None else None,
        "table_height_m": float(env.plan.table_height_m),
    }
    if validation is None or not validation.accepted:
        env.close()
        return None, result, metadata
    composited: dict[str, ArrayFrames] = {}
    caster, view = None, None
    light_masks: list[np.ndarray] = []
    if light is not None and light.position_m is not None:
        caster, view = light_caster(env.scene, cameras, table_z, light)
        if any(light.shade(name) is not None for name in cameras):
            with stage("variant render"):  # the light's view of each state, shared by every camera
                light_masks = [caster.light_mask(view, state) for state in states]
    for name, calibration in cameras.items():
        out = np.empty_like(real[name])
        gain = None
        if config.appearance_match:
            with stage("variant render"):  # on the first frame only
                gain = tuple(layer_gain(env.scene, name, states[0], real[name][0]))
        config_c = CompositeConfig(shadow_strength=config.shadow_strength, colour_gain=gain)
        shade = light.shade(name) if light is not None else None
        for t, state in enumerate(states):
            with stage("variant render"):
                rgb, mask = env.scene.render_layer(name, data=state)  # one pass: colour and depth
                cast = None
                if caster is not None and view is not None and shade is not None:
                    coverage, origin = caster.cast_box(view, name, mask=light_masks[t])
                    cast = CastShadow(coverage, origin, shade.strength, shade.softness_px)
            with stage("composite"):
                shadow = contact_shadow(calibration, object_centers[t], np.asarray(obj.size_m), table_z)  # type: ignore[attr-defined]
                out[t] = composite_frame(backgrounds[name][t], rgb, mask, shadow, config_c, cast)
        composited[name] = ArrayFrames(out)
    env.close()
    for name, frames in (extra_cameras or {}).items():
        composited[name] = ArrayFrames(frames)
    # Same actions, state and robot data as the source; only frames, task and provenance change.
    synthetic = dataclasses.replace(
        episode,
        episode_id=f"{episode.episode_id}/rebot_{variant.index}_{variant.object}",
        cameras=composited,
        instruction=rewrite.text,
        provenance=Provenance(episode.provenance.source, episode.provenance.episode_index, "synthetic", metadata),
        calibration={name: cameras[name] for name in composited if name in cameras},
        warnings=[],
    )
    return synthetic, result, metadata
