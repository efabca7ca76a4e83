"""Registration parameters and result: :class:`RegistrationConfig`, :class:`Registration`, per-robot defaults."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from rebot_lerobot.calibrate.track import GripperTrack, RegionConfig, TrackerConfig
from rebot_lerobot.calibrate.view_search import ViewSearchConfig
from rebot_lerobot.camera import CameraCalibration

ROBOT_REGION_DESCRIPTION = (
    "moving foreground (temporal median in Lab leaving out the twin dilated by 4% of the diagonal, "
    "exposure matched, dE hysteresis 10/20) gated by the robot's appearance "
    "(WidowX: L* <= 25 and chroma <= 16; Panda: chroma <= 16), closed inside the foreground, opened "
    "(thin cables removed), connected components within 10% of the image diagonal of the fitted twin kept whole; "
    "WidowX, and Panda when the fit started from a given camera: then refined by GrabCut in a band of 3% of "
    "the diagonal around the twin (motion evidence and "
    "robot-coloured twin pixels start as probable robot). IoU is reported over all pixels and over observable "
    "pixels (leaving out where the robot-free background has the robot's colour: black on black, and "
    "where the twin stays in at least 90% of the frames: robot parts that never move are not moving foreground)"
)

REFINE_ROBOTS = ("widowx_250s",)
"""Robots whose real region is refined by colour by default whatever the start (see
``RegistrationConfig.refine_region``): the black WidowX stands out from every table."""

REFINE_FROM_GIVEN_ROBOTS = ("franka_panda_robotiq_2f85",)
"""Robots whose real region is refined by colour by default only when the fit starts from a camera that was
given (the dataset's extrinsics, ``--init``, ``--init-cameras``), not from a global search or a generic guess.
The moving foreground misses the white Panda's big slow links on a light table; GrabCut in the band around a
twin that is already close finds them: the lab Panda's four cameras (``benchmarks/fidelity.py``'s scenes, starts
2-3 cm and 1.5-2.5 degrees off) went from IoU 0.22-0.34, none confident, 1.2-2.6 cm / 1.2-2.8 degrees from the
truth to IoU 0.92-0.95, all confident, 0.15-0.5 cm / 0.11-0.44 degrees. Around a twin that is far off (a global search
on the shared DROID episodes, which carry no extrinsics) it follows the wrong twin: ep0 exterior_1 IoU 0.36 ->
0.19, ep5 exterior_2 0.70 -> 0.45 when it was tried there."""

KNOWN_INTRINSICS_ROBOTS = ("franka_panda_robotiq_2f85",)
"""Robots whose datasets' cameras have known intrinsics, so the focal length is held by default
(``RegistrationConfig.fit_focal=None``): DROID's ZED 2 (:func:`~rebot_lerobot.camera.zed2_intrinsics`).
On the synthetic DROID view (``benchmarks/registration_synthetic.py``) the free focal trades against
the distance (0.18 m, 7.5 deg off, fx 200 against 131); held, the search lands 1.1 cm and 1.7 deg off."""

DEFAULT_PRESETS: dict[str, str | None] = {"widowx_250s": "simplerenv_bridge", "franka_panda_robotiq_2f85": None}
"""Initial camera per robot type; None = global search (DROID's exterior cameras move between scenes)."""


@dataclass(frozen=True)
class RegistrationConfig:
    """Parameters of a registration.

    Attributes:
        levels: Long sides (pixels) of the coarse-to-fine silhouette levels.
        evals: Nelder-Mead evaluations per level. The finest level's budget is what ends the walk along
            the focal-distance valley (a zoom traded against a move closer): on the basin benchmark
            (``--scenes 3 --trials 1``) 300 there left scene 2 1.2-2.0 cm off at three of four start
            distances (focal +2-3.5%), 900 brought all twelve runs within 1 cm and 1 degree.
        polish_evals: Nelder-Mead evaluations of the sub-frame offset's refit and of the focal scan's
            polish, both at the finest level from a camera already close.
        stall_evals: A level's fit (and each polish) ends once its loss has fallen by less than
            ``stall_tolerance`` over this many evaluations: the budgets above are for starts still walking
            the valley; one that has arrived spends them for nothing (the shared Bridge episodes from
            SimplerEnv's preset: the finest level's best IoU rose by at most 0.0006 after its 300th of 900
            evaluations; with the rule it used 374-582, the cameras within 1 mm and 0.09 degrees of the
            whole budget's, registration 10 % faster). None spends every budget.
        stall_tolerance: That least fall (the loss is ``1 - soft IoU``).
        loss_frames: Frames in the silhouette loss (evenly spaced over frames with robot pixels).
        search_frames: Of those, the frames that score a global search's candidates.
        max_frames: Frames read per episode (evenly spaced) when it is longer.
        fit_focal: Fit the focal length; False holds the initial camera's focal and pixel aspect
            everywhere (the global search tries only its focal guess); None = hold them for robots whose
            cameras have known intrinsics (:data:`KNOWN_INTRINSICS_ROBOTS`), fit them otherwise.
        fit_aspect: Fit fy/fx as well (when the focal is fitted); None = only when the initial camera
            came from a global search.
        time_offsets: Video-to-state offsets tried (frames); empty = assume 0.
        offset_candidates: The best this many offsets (scored with the camera fitted at offset 0) are
            each fitted briefly at the coarsest level to choose one by: the camera fitted at 0 absorbs
            part of a real offset (the synthetic test video, one frame late, scored 0 best when fitted jointly
            over two episodes with 5 loss frames each).
        tip_offset_sigma_m: Prior sigma of the tip point's correction (the ``ee_offset_m``).
        search_focal_factors: Focal factors tried by the global search around its focal guess (when the
            focal is fitted).
        min_iou: ``confident`` needs at least this silhouette IoU.
        max_reprojection_fraction: ... and at most this median reprojection error, as a fraction of the
            image diagonal (0.0125: 10 px at 640x480, 4.7 px at 320x192).
        min_tracked_fraction: ... and the tip tracked in at least this fraction of the frames.
        region: Real robot region parameters.
        tracker: Gripper tracker parameters.
        near_fraction: Components of the gated foreground farther than this fraction of the image
            diagonal from the twin are not robot (ghosts of moved objects, people, exposure changes).
        exclude_fraction: The background model leaves out the twin dilated by this fraction of the
            image diagonal (else it holds the robot wherever the robot stays most of the time).
        subframe_step: After the whole-frame search, offsets this far either side are tried.
        refine_region: Refine the real region by colour
            (:func:`~rebot_lerobot.calibrate.track.refine_robot_region`) at the finest level and before
            the quality figures; None = for robots with a distinctive colour only
            (:data:`REFINE_ROBOTS`: the black WidowX, always; :data:`REFINE_FROM_GIVEN_ROBOTS`: the white
            Panda, when the fit starts from a given camera).
        refine_band_fraction: Half width of that refinement's band around the twin (diagonal fraction).
        refine_iterations: GrabCut iterations of that refinement (with 2 instead of 4, the four shared
            Bridge episodes' IoU within 0.003 and reprojection within 0.3 px, ``benchmarks/registration.py``).
        orbit_coordinates: At the finest level (and the sub-frame and focal-scan polish) the local
            fit's Nelder-Mead moves the camera in orbit coordinates about the workspace centre
            (:func:`~rebot_lerobot.calibrate.pnp.orbit_basis`: pan, orbit, distance, dolly zoom) rather
            than in the plain rotation / centre / focal parameters, whose valleys (a sideways move
            against a pan, a zoom against a move closer) it walks slowly. The coarser levels keep the
            plain parameters (from a far start they need the plain centre moves).
        static_fraction: Pixels the twin covers in at least this fraction of the frames are left out
            of the silhouette loss and of the observable IoU: the real region is moving foreground, which
            cannot see robot parts that never move (a DROID camera's view of the Panda's base and
            shoulder). Scored there, IoU prefers a farther camera that shrinks the twin onto the moving
            links (synthetic DROID view, focal held: 4.5 cm / 6.8 deg off with them scored, 1.1 cm /
            1.7 deg without). None scores every pixel.
        trusted_track_fraction: The camera from PnP of the tracked gripper replaces the current one,
            without the coarse silhouette loss's say, when at least this fraction of all frames are its
            inliers ...
        trusted_track_px_fraction: ... at a median error of at most this fraction of the image diagonal.
            (Basin benchmark, scene 0 from 10 cm / 10 degrees: after the view search the gripper was
            tracked in 32 of 32 frames, PnP 0.16 px, 0.88 cm / 0.27 degrees from the truth; the coarse loss
            preferred the search's camera, 1.18 cm / 2.1 degrees, and the fit ended 1.46 cm off.)
        focal_factors: Focal factors of the dolly-zoom scan after the fit
            (:func:`~rebot_lerobot.calibrate.focal_scan.focal_scan`), where the focal is fitted; empty = none.
        focal_scan_evals: Nelder-Mead evaluations of each factor's pose refit.
        view_search: The wide search (:func:`~rebot_lerobot.calibrate.view_search.view_search`) from the
            initial camera; None = none. Not skipped where the start merely finds the gripper: from 10 cm
            off the tracker still "finds" it in most frames, on the wrong pixels, and PnP of that track
            moved one basin start 1.5 m away (what may skip it is the start's whole fit, below).
        search_skip_cm: From a given start (a preset or calibration, not a search's or a generic guess)
            the start is fitted first, and the wide search runs only where that fit ends not confident or
            farther than this from the start (cm) ... None = the search always runs first.
        search_skip_deg: ... or turned by more than this (degrees): a fit that ends confident inside the
            silhouette loss's basin about its start (about 5 cm / 5 degrees, see ``view_search``) had no
            basin to find. (Shared Bridge episodes from SimplerEnv's preset: 1.95-3.29 cm, 2.8-3.75 degrees;
            the search's 3-5 s and its candidate's track were spent there and the start kept every time.)
    """

    levels: tuple[int, ...] = (80, 160, 320)
    evals: tuple[int, ...] = (350, 300, 900)
    polish_evals: int = 150
    stall_evals: int | None = 200
    stall_tolerance: float = 1e-4
    loss_frames: int = 30
    search_frames: int = 12
    max_frames: int = 160
    fit_focal: bool | None = None
    fit_aspect: bool | None = None
    time_offsets: tuple[float, ...] = (-2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0)
    offset_candidates: int = 3
    tip_offset_sigma_m: float = 0.01
    search_focal_factors: tuple[float, ...] = (0.85, 1.15)
    min_iou: float = 0.75
    max_reprojection_fraction: float = 0.0125
    min_tracked_fraction: float = 0.25
    region: RegionConfig = field(default_factory=RegionConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    near_fraction: float = 0.1
    exclude_fraction: float = 0.04
    subframe_step: float = 0.25
    refine_region: bool | None = None
    refine_band_fraction: float = 0.03
    refine_iterations: int = 2
    orbit_coordinates: bool = True
    static_fraction: float | None = 0.9
    trusted_track_fraction: float = 0.6
    trusted_track_px_fraction: float = 0.003
    focal_factors: tuple[float, ...] = (0.85, 0.9, 0.95, 1.05, 1.1, 1.15)
    focal_scan_evals: int = 60
    view_search: ViewSearchConfig | None = field(default_factory=ViewSearchConfig)
    search_skip_cm: float | None = 5.0
    search_skip_deg: float = 5.0

    def __post_init__(self) -> None:
        if self.search_skip_cm is not None and not self.search_skip_cm > 0:
            raise ValueError(f"search_skip_cm must be > 0 or None, got {self.search_skip_cm}")
        if not self.search_skip_deg > 0:
            raise ValueError(f"search_skip_deg must be > 0, got {self.search_skip_deg}")
        if self.stall_evals is not None and not self.stall_evals > 0:
            raise ValueError(f"stall_evals must be > 0 or None, got {self.stall_evals}")
        if not self.stall_tolerance >= 0:
            raise ValueError(f"stall_tolerance must be >= 0, got {self.stall_tolerance}")

    def params(self) -> dict[str, object]:
        return asdict(self)


@dataclass
class Registration:
    """A registration result.

    Attributes:
        calibration: The fitted camera, at the source resolution, ``extra`` holding ``ee_offset_m``,
            ``time_offset_frames``, ``silhouette_iou``, ``reprojection_px_median``, ``confident``,
            ``method``, ``init`` and more (see :func:`~rebot_lerobot.calibrate.fit.register`).
        initial: The initial camera.
        silhouette_iou: IoU of the twin's rendered robot mask and the real robot region, over all frames.
        reprojection_px_median: Median tip reprojection error over tracked frames, pixels.
        initial_iou: The same IoU for the initial camera (tip offset 0, time offset 0).
        initial_reprojection_px_median: Tip reprojection error of the initial camera.
        confident: Whether every quality threshold passed.
        reasons: Why it is not confident (empty when it is).
        seconds: Wall time of the registration.
        episodes: Ids of the registered episodes.
        per_episode: Per-episode quality figures (IoU, reprojection, tracked frames).
        frames: Per episode, the indices of the frames used (a subsample of long episodes).
        twin_masks: Per episode, ``(T, H, W)`` bool rendered twin masks of the final camera (absent
            when loaded from the cache).
        region_masks: Per episode, the real robot region (absent when loaded from the cache).
        tracks: Per episode, the tracked tip with the final camera as prior.
        projected_tip: Per episode, ``(T, 2)`` the fitted tip point projected by the final camera.
    """

    calibration: CameraCalibration
    initial: CameraCalibration
    silhouette_iou: float
    reprojection_px_median: float
    initial_iou: float
    initial_reprojection_px_median: float
    confident: bool
    reasons: list[str]
    seconds: float
    episodes: list[str]
    per_episode: list[dict[str, object]] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    twin_masks: list[np.ndarray] = field(default_factory=list)
    region_masks: list[np.ndarray] = field(default_factory=list)
    tracks: list[GripperTrack] = field(default_factory=list)
    projected_tip: list[np.ndarray] = field(default_factory=list)
    cached: bool = False

    def summary(self) -> dict[str, object]:
        """The quality figures as a JSON-serialisable dict."""
        return {
            "episodes": self.episodes,
            "silhouette_iou": round(self.silhouette_iou, 4),
            "silhouette_iou_observable": self.calibration.extra.get("silhouette_iou_observable"),
            "reprojection_px_median": round(self.reprojection_px_median, 2),
            "initial_iou": round(self.initial_iou, 4),
            "initial_iou_observable": self.calibration.extra.get("initial_silhouette_iou_observable"),
            "initial_reprojection_px_median": round(self.initial_reprojection_px_median, 2),
            "confident": self.confident,
            "reasons": self.reasons,
            "seconds": round(self.seconds, 1),
            "time_offset_frames": self.calibration.extra.get("time_offset_frames"),
            "ee_offset_m": self.calibration.extra.get("ee_offset_m"),
            "cached": self.cached,
        }


def refines(config: RegistrationConfig, robot_type: str, given_start: bool) -> bool:
    """Whether the real region is refined by colour: ``config.refine_region``, else :data:`REFINE_ROBOTS`, or
    :data:`REFINE_FROM_GIVEN_ROBOTS` where the fit started from a given camera (``given_start``)."""
    if config.refine_region is not None:
        return config.refine_region
    return robot_type in REFINE_ROBOTS or (given_start and robot_type in REFINE_FROM_GIVEN_ROBOTS)


FOCAL_CHOICES: dict[str, bool | None] = {"auto": None, "fit": True, "hold": False}
"""``--focal`` values and the ``RegistrationConfig.fit_focal`` each means."""
