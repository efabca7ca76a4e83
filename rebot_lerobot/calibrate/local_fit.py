"""The local fit of one registration: gripper PnP, silhouette levels, time offset, focal scan (steps 4-5 of
:mod:`rebot_lerobot.calibrate.fit`), sharing one set of evidence.

:class:`LocalFit` holds the evidence (the episodes' video, real regions and posed twin, the loss frames)
and the current camera model; :meth:`LocalFit.refresh` segments the real region again with the current
twin, :meth:`LocalFit.track_and_pnp` fits a camera to the tracked gripper, and :meth:`LocalFit.fit` runs
the coarse-to-fine silhouette fit from a :class:`Start` and scores the result.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from functools import partial

import numpy as np

from rebot_lerobot.calibrate.config import KNOWN_INTRINSICS_ROBOTS, Registration, RegistrationConfig, refines
from rebot_lerobot.calibrate.evidence import (
    EpisodeData,
    Twin,
    posed_at,
    stack_tracks,
    track_twin_gripper,
    update_region,
)
from rebot_lerobot.calibrate.focal_scan import focal_scan
from rebot_lerobot.calibrate.framewise import evenly_spaced
from rebot_lerobot.calibrate.loss import SilhouetteLoss, refine_camera, simplex_steps
from rebot_lerobot.calibrate.pnp import ALL, POSE, POSE_FOCAL, CameraModel, PointFit, fit_camera_to_tip
from rebot_lerobot.calibrate.quality import measure_quality
from rebot_lerobot.calibrate.silhouette import PosedRobot, RobotSilhouette, rasterize
from rebot_lerobot.calibrate.track import CalibrationError, refine_robot_region
from rebot_lerobot.camera import CameraCalibration


@dataclasses.dataclass
class Start:
    """A camera the local fit can start from, with the real regions it was judged by: each refresh
    segments the episode's region anew, shaped by the current twin, and replaces ``d.region_raw`` /
    ``d.region`` (never writes into them), so holding the arrays is enough to come back to them."""

    label: str
    model: CameraModel
    x: np.ndarray
    used_pnp: bool
    region_state: list[tuple[np.ndarray, np.ndarray]]

    @classmethod
    def now(cls, label: str, model: CameraModel, x: np.ndarray, used_pnp: bool, data: list[EpisodeData]) -> Start:
        return cls(label, model, x, used_pnp, [(d.region_raw, d.region) for d in data])


class LocalFit:
    """One camera's evidence over the episodes of a scene, and the fitting steps that use it.

    Args:
        data: Per episode, the evidence of :func:`~rebot_lerobot.calibrate.evidence.episode_data`.
        camera: Camera key (for messages and the result).
        twin: The robot's twin.
        config: Parameters.
        say: Progress messages.

    Raises:
        CalibrationError: Fewer than 3 frames show a moving robot.
    """

    def __init__(
        self,
        data: list[EpisodeData],
        camera: str,
        twin: Twin,
        config: RegistrationConfig,
        say: Callable[[str], None],
    ) -> None:
        self.data, self.camera, self.twin, self.config, self.say = data, camera, twin, config, say
        self.robot_type = twin.robot_type
        self.camera_free = [d.region_raw for d in data]  # before any twin shapes the background model
        self.height, self.width = data[0].video.shape[1:3]
        with_robot = [np.flatnonzero(d.region_raw.reshape(len(d.region_raw), -1).mean(axis=1) > 5e-4) for d in data]
        if sum(len(w) for w in with_robot) < 3:
            raise CalibrationError(f"camera {camera!r}: fewer than 3 frames show a moving robot; nothing to register")
        per_episode_frames = max(3, config.loss_frames // len(data))
        self.loss_frames = [evenly_spaced(w, per_episode_frames) for w in with_robot]
        self.coarse = self.posed(twin.coarse, 0.0)
        # The searches score thousands of cameras: a subset of the loss frames (indices into them) ranks them.
        self.subset = [
            evenly_spaced(np.arange(len(f)), max(3, config.search_frames // len(data))) for f in self.loss_frames
        ]
        self.centre = np.median(np.concatenate([p.tcp for p in self.coarse]), axis=0)  # workspace centre (m)
        self.all_posed = [posed_at(twin.fine, d, np.arange(len(d.frames)), 0.0) for d in data]
        self.diagonal = float(np.hypot(self.width, self.height))
        held = self.robot_type in KNOWN_INTRINSICS_ROBOTS
        self.fit_focal = config.fit_focal if config.fit_focal is not None else not held
        self.model: CameraModel | None = None
        self.free = POSE_FOCAL.copy()
        self.given_start = False  # whether the initial camera was given (see config.refines)
        self.regions: list[np.ndarray] = []  # the loss frames' real regions, as last refreshed

    def set_initial(self, initial: CameraCalibration, fit_aspect: bool, given: bool) -> None:
        """Start from ``initial``: the free parameters (pose, focal unless held, aspect where asked) and the
        regions refreshed with its twin; ``given``: it was given (a calibration, not a search's or a generic
        guess), so a twin near the real robot may shape the region (:func:`~rebot_lerobot.calibrate.config.refines`)."""
        self.given_start = given
        self.free = ALL.copy() if fit_aspect else POSE_FOCAL.copy()
        if not self.fit_focal:
            self.free[6:] = False
        self.use_camera(initial)

    def use_camera(self, camera: CameraCalibration) -> None:
        """Continue from ``camera`` (the parameters ``x`` are relative to it): the regions refreshed with its twin."""
        self.model = CameraModel(camera)
        self.regions = self.refresh(np.zeros(len(self.free)), 0.0)

    def posed(self, silhouette: RobotSilhouette, shift: float) -> list[PosedRobot]:
        """The twin posed at the loss frames of every episode, states ``shift`` frames later."""
        return [posed_at(silhouette, d, f, shift) for d, f in zip(self.data, self.loss_frames, strict=True)]

    def search_subset(self, posed: Sequence[PosedRobot], regions: Sequence[np.ndarray]) -> tuple[list, list]:
        """``posed`` (at the loss frames) and ``regions`` (every frame) at the search's subset of loss frames."""
        searched = [p.subset(i) for p, i in zip(posed, self.subset, strict=True)]
        picked = [r[f[i]] for r, f, i in zip(regions, self.loss_frames, self.subset, strict=True)]
        return searched, picked

    def refresh(self, x: np.ndarray, shift: float, refine: bool = False) -> list[np.ndarray]:
        """The loss frames' real regions segmented again with the twin of camera ``x``: the background model
        leaves out where the twin (dilated) may be, and only components near the twin are kept; refined by
        colour where ``refine`` (the finest level, where the fit is close enough for the band)."""
        assert self.model is not None
        K, T = self.model.matrices(x)
        out = []
        for d, f in zip(self.data, self.loss_frames, strict=True):
            posed = posed_at(self.twin.coarse, d, np.arange(len(d.frames)), shift)
            masks = rasterize(posed, K, T, self.width, self.height)
            update_region(d, masks, self.robot_type, self.config)
            region = d.region[f]
            if refine and refines(self.config, self.robot_type, self.given_start):
                region = refine_robot_region(
                    d.video[f],
                    region,
                    masks[f],
                    self.robot_type,
                    self.config.refine_band_fraction,
                    self.config.refine_iterations,
                )
            out.append(region)
        return out

    def level_loss(self, level: int, shift: float, regions: list[np.ndarray]) -> SilhouetteLoss:
        """The silhouette loss of level ``level`` (coarse pieces below 200 px) at time offset ``shift``."""
        long_side = self.config.levels[level]
        return SilhouetteLoss(
            self.model,
            self.posed(self.twin.coarse if long_side < 200 else self.twin.fine, shift),
            regions,
            long_side,
            static_fraction=self.config.static_fraction,
        )

    def track_and_pnp(self, x: np.ndarray) -> tuple[np.ndarray, bool, bool]:
        """The camera after PnP of the gripper tracked with ``x`` as prior (where the track is trusted, or
        PnP improves the coarse silhouette loss; pose only where the focal would move by more than 25%),
        whether the track was trusted, and whether PnP was used."""
        config, model = self.config, self.model
        tracks = [
            track_twin_gripper(self.twin, model, x, p, d.region, np.zeros(3), config.tracker)
            for p, d in zip(self.all_posed, self.data, strict=True)
        ]
        ee, rot, uv, valid = stack_tracks(self.all_posed, tracks)
        if valid.sum() < 6:
            self.say(f"gripper tracked in {int(valid.sum())}/{len(valid)} frames: too few for PnP")
            return x, False, False

        def pnp(free_params: np.ndarray) -> PointFit:
            return fit_camera_to_tip(
                model, x, ee, rot, self.twin.tip_m, uv, valid, free=free_params,
                offset_sigma_m=config.tip_offset_sigma_m, inlier_px=0.03 * self.diagonal,
            )  # fmt: skip

        point_fit = pnp(self.free & POSE_FOCAL)
        if abs(point_fit.x[6] - x[6]) > np.log(1.25):
            # The tip's track of a pick-and-place barely tells distance from focal length: a focal moved
            # this far is the track's noise (a basin start: 44% short, 34 cm away). Pose only, then.
            point_fit = pnp(self.free & POSE)
        self.say(f"gripper tracked in {int(valid.sum())}/{len(valid)} frames; PnP median {point_fit.median_px:.1f} px")
        # A track that one camera explains to a fraction of a pixel over most frames is stronger
        # evidence than the coarse silhouette's noise (see RegistrationConfig.trusted_track_fraction).
        trusted = bool(
            point_fit.inliers.mean() >= config.trusted_track_fraction
            and point_fit.median_px <= config.trusted_track_px_fraction * self.diagonal
        )
        if trusted:
            return point_fit.x, True, True
        coarse_loss = SilhouetteLoss(
            model, self.coarse, self.regions, config.levels[0], static_fraction=config.static_fraction
        )
        if coarse_loss(point_fit.x) < coarse_loss(x):
            return point_fit.x, False, True
        return x, False, False

    def fit(self, start: Start, initial: CameraCalibration, init_label: str, base_method: list[str]) -> Registration:
        """Silhouette levels, time offset, sub-frame offset and focal scan from ``start``, then quality.

        Args:
            start: The camera to start from and the regions it was judged by.
            initial: The registration's initial camera (scored beside the result).
            init_label: Where the initial camera came from.
            base_method: The method so far (``global_search``, ``silhouette``); the start's steps are added.
        """
        config, free, centre, say = self.config, self.free, self.centre, self.say
        # The levels and polishes end when their loss stalls; the time offsets' short fits spend their budget.
        refine = partial(refine_camera, stall_evals=config.stall_evals, stall_tolerance=config.stall_tolerance)
        self.model, x = start.model, start.x
        for d, (region_raw, region) in zip(self.data, start.region_state, strict=True):
            d.region_raw, d.region = region_raw, region
        method = list(base_method)
        if start.label == "view_search":
            method.insert(-1, "view_search")
        if start.used_pnp:
            method.insert(-1, "pnp")

        def offset_scores(level: int, offsets: Sequence[float]) -> dict[float, float]:
            return {float(o): self.level_loss(level, o, regions)(x) for o in offsets}

        # Coarse silhouette level at offset 0, then the time offset, then the finer levels at that offset.
        shift = 0.0
        # Orbit coordinates at the finest level only: there the camera is close and the valley is what
        # is left; from a far start the coarse levels need the plain centre moves (Bridge episode 3 from
        # the moved preset ended at IoU 0.463 with them at every level, 0.829 with them at the finest only).
        orbit = centre if config.orbit_coordinates else None
        for level, evals in enumerate(config.evals):
            finest = level == len(config.evals) - 1
            regions = self.refresh(x, shift, refine=finest)
            loss = self.level_loss(level, shift, regions)
            x, value = refine(
                loss,
                x,
                free,
                simplex_steps(self.model, centre, free, 1.0 / (1 + level)),
                evals,
                target=orbit if finest else None,
            )
            say(f"level {config.levels[level]}px, offset {shift:+.2f}: IoU {1 - value:.3f}")
            if level == 0 and config.time_offsets:
                scores = offset_scores(min(1, len(config.levels) - 1), config.time_offsets)
                say("time offsets: " + ", ".join(f"{s:+.1f}:{1 - v:.3f}" for s, v in scores.items()))
                # The camera just fitted at offset 0 absorbs part of a real offset (with few loss frames it
                # can score best at 0): the best few offsets each get a short fit of their own to choose by.
                # The finer levels start from the camera fitted at 0, as with a single candidate.
                ranked = sorted(scores, key=lambda s: (round(scores[s], 4), abs(s)))[: config.offset_candidates]
                if len(ranked) > 1:
                    fitted = {
                        o: refine_camera(
                            self.level_loss(0, o, regions), x, free, simplex_steps(self.model, centre, free),
                            evals // 2,
                        )[1]
                        for o in ranked
                    }  # fmt: skip
                    say("refitted offsets: " + ", ".join(f"{s:+.1f}:{1 - v:.3f}" for s, v in fitted.items()))
                    scores = fitted
                shift = min(scores, key=lambda s: (round(scores[s], 4), abs(s)))
        last = len(config.levels) - 1
        if config.time_offsets and config.subframe_step > 0:
            # Sub-frame: the neighbours of the chosen offset at the finest level.
            scores = offset_scores(last, [shift - config.subframe_step, shift, shift + config.subframe_step])
            best = min(scores, key=lambda s: (round(scores[s], 4), abs(s - shift)))
            if best != shift:
                shift = best
                regions = self.refresh(x, shift, refine=True)
                x, value = refine(
                    self.level_loss(last, shift, regions),
                    x,
                    free,
                    simplex_steps(self.model, centre, free, 0.3),
                    config.polish_evals,
                    target=orbit,
                )
                say(f"sub-frame offset {shift:+.2f}: IoU {1 - value:.3f}")

        if free[6] and config.focal_factors:
            # The focal length along its valley with the distance (see focal_scan), scanned at the
            # second-finest level; a camera it finds is polished at the finest and kept only if better there.
            scan_loss = self.level_loss(max(0, last - 1), shift, regions)
            scanned, _, scores = focal_scan(
                scan_loss, x, centre, config.focal_factors, config.focal_scan_evals, orbit=config.orbit_coordinates
            )
            say("focal scan: " + ", ".join(f"x{f:.2f}:{1 - v:.3f}" for f, v in scores.items()))
            if scanned is not x:
                final_loss = self.level_loss(last, shift, regions)
                polished, value = refine(
                    final_loss,
                    scanned,
                    free,
                    simplex_steps(self.model, centre, free, 0.3),
                    config.polish_evals,
                    target=orbit,
                )
                if value < final_loss(x):
                    x = polished
                    method.append("focal_scan")
                    say(f"focal scan kept: IoU {1 - value:.3f}")
        return measure_quality(
            self.data,
            self.camera,
            self.twin,
            self.model,
            x,
            shift,
            initial,
            init_label,
            method,
            config,
            say,
            given_start=self.given_start,
        )
