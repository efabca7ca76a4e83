"""Register the digital twin to a real video: camera pose and focal, tip offset, time offset, quality.

Pipeline for one camera of one or several episodes (several = one scene, one shared camera):

1. **Evidence.** The twin posed at every frame from the recorded states
   (:func:`rebot_lerobot.replay.controller.track_states`: 6D IK for Bridge, recorded joints for DROID),
   as convex pieces that rasterise for any camera in about a millisecond
   (:class:`~rebot_lerobot.calibrate.silhouette.RobotSilhouette`), and the real robot region of every
   frame (:func:`~rebot_lerobot.calibrate.track.segment_robot_region`, see
   :data:`~rebot_lerobot.calibrate.config.ROBOT_REGION_DESCRIPTION`),
   recomputed at every stage with the current twin: its background model leaves the dilated twin
   out and only components near the twin are kept.
2. **Initial camera.** A preset (Bridge: SimplerEnv's camera), a given calibration, or, where there is
   none (DROID's exterior cameras), :func:`~rebot_lerobot.calibrate.search.global_search`: look-at
   cameras on a grid around the workspace plus RANSAC PnP of the dark (gripper) blob's track,
   shortlisted cheaply, ranked by silhouette IoU, the best few refined.
3. **View search.** :func:`~rebot_lerobot.calibrate.view_search.view_search`: viewpoints about the
   workspace around the initial camera (azimuth, elevation, distance, roll), each aimed at the
   camera-free region, scored by blurred IoU, the best refined; the best and the initial camera are
   judged by their gripper tracks (step 4), the initial preferred unless the best is trusted or
   clearly better. The preferred start is fitted (steps 5-6); where it ends not confident the other is
   fitted too and the better end kept (a wrong basin can win the coarse comparison). From a given
   start (a preset or calibration) the start is fitted first, and the search runs only where that fit
   ends not confident or more than ``search_skip_cm`` / ``search_skip_deg`` from the start (it was not
   inside the basin); the start's fit is then reused, not repeated. The basin and its figures:
   ``benchmarks/registration_basin.py`` and the README.
4. **Gripper + PnP.** The gripper is tracked in the real region by matching the twin's gripper
   silhouette (:func:`~rebot_lerobot.calibrate.track.track_gripper`) with the camera so far as prior,
   and a RANSAC PnP + robust Levenberg-Marquardt fits pose, focal and a small correction of the
   fingertip point (regularised, sigma 1 cm). Kept where one camera explains the track to a fraction
   of a pixel over most frames (``trusted_track_*``), else only if its silhouette score is better.
5. **Silhouette refinement + time offset.** Nelder-Mead on ``1 - soft IoU`` between the twin's
   silhouette and the real region over up to ``loss_frames`` frames (leaving out pixels the twin covers
   in almost every frame: the moving-foreground region cannot see robot parts that never move),
   coarse to fine (80, 160, 320 px long side), pose + focal (+ pixel aspect after a global search; the
   focal is held where the cameras' intrinsics are known: DROID's ZED 2), at the finest level in orbit
   coordinates about the workspace centre (``orbit_coordinates``). After the coarse level the loss
   is evaluated for each video-to-state offset in ``time_offsets`` (frames; states interpolated in
   joint space), the best ``offset_candidates`` get a short coarse fit each, and the finer levels run
   at the best of those; ``subframe_step`` either side is tried last. Where the focal is fitted, a
   scan along the focal-distance valley (:func:`~rebot_lerobot.calibrate.focal_scan.focal_scan`)
   follows, kept only if better at the finest level.
6. **Quality.** The twin is rendered by MuJoCo (segmentation pass) at the source resolution for every
   frame: IoU against the real region (summed over frames; for the WidowX the region is first refined
   by colour, :func:`~rebot_lerobot.calibrate.track.refine_robot_region`), over all pixels and over the
   observable ones (:func:`~rebot_lerobot.calibrate.track.unobservable_mask`: not where the background
   itself has the robot's colour, nor where the twin never moves away: ``static_fraction``);
   ``confident`` uses the all-pixel IoU; the gripper tracked with the final camera as prior, the
   fingertip correction (``ee_offset_m``) fitted with the camera fixed, and the median reprojection
   error of the corrected fingertip point. The initial camera is scored against the same region and
   track. IoU, reprojection and the tracked fraction must pass their thresholds for ``confident``;
   failures are reported (``confident: false`` with reasons), never silently used.

Steps 4-5 are :class:`~rebot_lerobot.calibrate.local_fit.LocalFit`'s; this module chooses the initial
camera and the starts and keeps the better end. Results are cached on disk per episode(s) + camera +
video identity + parameters
(:class:`~rebot_lerobot.calibrate.cache.RegistrationCache`).
:func:`evaluate` runs steps 1 and 6 only, for a given camera (one fitted to other episodes of the scene).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from rebot_lerobot.calibrate.cache import RegistrationCache, fingerprint
from rebot_lerobot.calibrate.config import Registration, RegistrationConfig
from rebot_lerobot.calibrate.evidence import Twin, episode_data, posed_at
from rebot_lerobot.calibrate.local_fit import LocalFit, Start
from rebot_lerobot.calibrate.pnp import NUM_PARAMS, CameraModel
from rebot_lerobot.calibrate.quality import measure_quality
from rebot_lerobot.calibrate.search import dark_blob_track, global_search, resolve_init
from rebot_lerobot.calibrate.track import CalibrationError
from rebot_lerobot.calibrate.view_search import view_search
from rebot_lerobot.camera import CameraCalibration, pose_error
from rebot_lerobot.episode import Episode
from rebot_lerobot.timing import stage
from rebot_lerobot.twin.camera import is_guess


def default_static_camera(episode: Episode) -> str | None:
    """The first camera that does not move with the gripper (not ``wrist*``), or None."""
    return next((c for c in episode.cameras if not c.startswith("wrist")), None)


def _checked(episodes: Episode | Sequence[Episode], camera: str | None) -> tuple[list[Episode], str]:
    """The episodes as a list and the camera key, after the checks every registration needs."""
    episodes = [episodes] if isinstance(episodes, Episode) else list(episodes)
    if not episodes:
        raise CalibrationError("no episodes to register")
    robot_types = {e.robot_type for e in episodes}
    if len(robot_types) != 1:
        raise CalibrationError(f"episodes of one scene must share a robot type, got {sorted(robot_types)}")
    camera = camera or default_static_camera(episodes[0])
    if camera is None:
        raise CalibrationError(f"episode {episodes[0].episode_id!r} has only wrist cameras")
    if camera.startswith("wrist"):
        raise CalibrationError(f"camera {camera!r} moves with the gripper: registration needs a static camera")
    for episode in episodes:
        if camera not in episode.cameras:
            raise CalibrationError(
                f"episode {episode.episode_id!r} has no camera {camera!r}; it has {', '.join(episode.cameras)}"
            )
    sizes = {(e.cameras[camera].width, e.cameras[camera].height) for e in episodes}
    if len(sizes) > 1:
        raise CalibrationError(f"episodes of one scene must share the frame size, got {sorted(sizes)}")
    return episodes, camera


def _cached_run(
    episodes: list[Episode],
    camera: str,
    init_label: object,
    config: RegistrationConfig,
    cache_dir: str | Path | None,
    log: bool,
    work: Callable[[Twin, Callable[[str], None]], Registration],
) -> Registration:
    """``work(twin, say)`` timed, answered from / written to the cache in ``cache_dir`` when given."""
    start_time = time.time()
    cache = RegistrationCache(cache_dir) if cache_dir is not None else None
    key = None
    if cache is not None:
        key = cache.key([fingerprint(e, camera) for e in episodes], camera, init_label, config)
        hit = cache.read(key)
        if hit is not None:
            return hit

    def say(message: str) -> None:
        if log:
            print(f"[calibrate {time.time() - start_time:6.1f}s] {message}", flush=True)

    twin = Twin(episodes[0].robot_type)
    try:
        with stage("registration"):
            result = work(twin, say)
    finally:
        twin.close()
    result.seconds = time.time() - start_time
    result.calibration.extra["seconds"] = round(result.seconds, 1)
    if cache is not None and key is not None:
        cache.write(key, result)
    return result


def register(
    episodes: Episode | Sequence[Episode],
    camera: str | None = None,
    init: str | CameraCalibration | None = None,
    config: RegistrationConfig | None = None,
    cache_dir: str | Path | None = None,
    log: bool = False,
) -> Registration:
    """Register the twin to one camera of one episode, or of several episodes of one scene.

    Args:
        episodes: One episode, or several that share the camera (one scene, one rig).
        camera: Camera key (default: the first non-wrist camera).
        init: Initial camera (see :func:`resolve_init`).
        config: Parameters.
        cache_dir: Cache folder; None = no cache.
        log: Print progress.

    Returns:
        The registration, ``calibration.extra`` holding the fitted offsets and quality figures.

    Raises:
        CalibrationError: No such camera, mixed robot types or frame sizes, no robot motion to fit.
    """
    config = config or RegistrationConfig()
    episodes, camera = _checked(episodes, camera)
    width, height = episodes[0].cameras[camera].width, episodes[0].cameras[camera].height
    resolve_init(init, episodes[0].robot_type, width, height)  # fail early on a bad --init, before any work
    init_label = init.to_json() if isinstance(init, CameraCalibration) else init
    return _cached_run(
        episodes, camera, init_label, config, cache_dir, log,
        lambda twin, say: _register(episodes, camera, init, config, twin, say),
    )  # fmt: skip


def evaluate(
    episodes: Episode | Sequence[Episode],
    calibration: CameraCalibration,
    camera: str | None = None,
    config: RegistrationConfig | None = None,
    cache_dir: str | Path | None = None,
    log: bool = False,
) -> Registration:
    """The quality figures of a given camera on episodes, without fitting the camera.

    The same evidence, figures and ``confident`` rule as :func:`register`'s, so a camera fitted to other
    episodes of one scene can be checked on each episode before it is used there. The camera's
    ``time_offset_frames`` is kept; the tip point's correction (``ee_offset_m``) is fitted again with the
    camera fixed, as the last step of :func:`register` does.

    Args:
        episodes: One episode, or several filmed by this camera.
        calibration: The camera, at the episodes' frame size.
        camera: Camera key (default: the first non-wrist camera).
        config: Parameters (its evidence and thresholds; nothing is fitted).
        cache_dir: Cache folder; None = no cache.
        log: Print progress.

    Raises:
        CalibrationError: As :func:`register`, or the camera's frame size is not the episodes'.
    """
    config = config or RegistrationConfig()
    episodes, camera = _checked(episodes, camera)
    size = (episodes[0].cameras[camera].width, episodes[0].cameras[camera].height)
    if (calibration.width, calibration.height) != size:
        raise CalibrationError(
            f"camera {camera!r} of episode {episodes[0].episode_id!r} is {size[0]}x{size[1]}, the calibration "
            f"{calibration.width}x{calibration.height}: scale it first (CameraCalibration.scaled)"
        )

    def work(twin: Twin, say: Callable[[str], None]) -> Registration:
        data = episode_data(episodes, camera, config, twin, say)
        shift = float(calibration.extra.get("time_offset_frames", 0.0) or 0.0)
        return measure_quality(
            data, camera, twin, CameraModel(calibration), np.zeros(NUM_PARAMS), shift, calibration, "given",
            ["evaluate"], config, say, given_start=not is_guess(calibration),
        )  # fmt: skip

    return _cached_run(episodes, camera, {"evaluate": calibration.to_json()}, config, cache_dir, log, work)


def _register(
    episodes: list[Episode],
    camera: str,
    init: str | CameraCalibration | None,
    config: RegistrationConfig,
    twin: Twin,
    say: Callable[[str], None],
) -> Registration:
    fit = LocalFit(episode_data(episodes, camera, config, twin, say), camera, twin, config, say)
    data, robot_type = fit.data, twin.robot_type
    initial, init_label = resolve_init(init, robot_type, fit.width, fit.height)
    searched = initial is None
    base_method = ["silhouette"]
    if initial is None:
        say("no initial camera: global search")
        subset, raw = fit.search_subset(fit.coarse, fit.camera_free)
        centres, blobs = [], []
        for d in data:
            posed = posed_at(twin.coarse, d, np.arange(len(d.frames)), 0.0)
            centres.append(0.5 * (posed.ee + posed.tcp))  # the middle of the black gripper
            blobs.append(dark_blob_track(d.video, d.region_raw))
        initial = global_search(
            subset,
            raw,
            robot_type,
            fit.width,
            fit.height,
            config.search_focal_factors if fit.fit_focal else (1.0,),
            blob_track=(np.concatenate(centres), np.concatenate(blobs)),
            fit_focal=fit.fit_focal,
            static_fraction=config.static_fraction,
        )
        base_method.insert(0, "global_search")
    initial.extra.setdefault("preset", init_label)
    given = not searched and not is_guess(initial)
    fit.set_initial(
        initial,
        config.fit_aspect if config.fit_aspect is not None else init_label == "search",
        given=given,
    )

    x, start_trusted, start_pnp = fit.track_and_pnp(np.zeros(NUM_PARAMS))
    starts = [Start.now("start", fit.model, x, start_pnp, data)]
    start_result: Registration | None = None  # the start's fit, where it was fitted before any search
    if config.view_search is not None and given and config.search_skip_cm is not None:
        # A given start is fitted first: where it ends confident near where it began, it was inside the
        # basin and the wide search would only confirm it (see RegistrationConfig.search_skip_cm).
        start_result = result = fit.fit(starts[0], initial, init_label, base_method)
        moved_m, turned_deg, _ = pose_error(result.calibration, initial)
        if result.confident and moved_m * 100 <= config.search_skip_cm and turned_deg <= config.search_skip_deg:
            say(f"confident {moved_m * 100:.1f} cm / {turned_deg:.1f} degrees from the start: no view search")
            return result
        say(f"from the start: confident {result.confident}, {moved_m * 100:.1f} cm / {turned_deg:.1f} degrees "
            "away: view search")  # fmt: skip

    if config.view_search is not None:
        # The wide search from the initial camera, against the camera-free region (no twin has shaped
        # it). Then its best candidate and the initial camera are judged by the gripper track each
        # gives: the one whose track is trusted wins; where both or neither are, the candidate wins only
        # if its silhouette is clearly better (ViewSearchConfig.min_gain).
        searched_subset, moving = fit.search_subset(fit.coarse, fit.camera_free)
        found = view_search(searched_subset, moving, initial, config.view_search, config.static_fraction)
        best = 1 - found.candidates[0][0] if found.candidates else float("nan")
        say(f"view search: best candidate IoU {best:.3f}, refined start {1 - found.start_loss:.3f}")
        if found.candidates:
            fit.use_camera(found.candidates[0][1])
            x_found, found_trusted, found_pnp = fit.track_and_pnp(np.zeros(NUM_PARAMS))
            searched_start = Start.now("view_search", fit.model, x_found, found_pnp, data)
            # Where both tracks or neither are trusted, the start keeps the benefit of the doubt.
            use_search = found_trusted if found_trusted != start_trusted else found.replaced_start
            say(f"tracks trusted: start {start_trusted}, search {found_trusted}; continuing from the "
                f"{'search' if use_search else 'start'}")  # fmt: skip
            starts.insert(0 if use_search else 1, searched_start)

    # The preferred start's fit is used when it ends confident. Otherwise the other start is fitted too
    # (the coarse scores that chose between them can prefer a wrong basin: Bridge episode 3 from a start
    # 10 cm / 10 degrees off went from IoU 0.829 to 0.247 when the search's candidate won by 0.05), and
    # the better of the two ends is kept.
    results: list[Registration] = []
    for start in starts:
        # The start fitted above is not fitted again: a fit depends only on its Start.
        reuse = start.label == "start" and start_result is not None
        result = start_result if reuse else fit.fit(start, initial, init_label, base_method)
        if result.confident:
            return result
        results.append(result)
        if len(starts) > 1 and len(results) < len(starts):
            say(f"not confident from the {start.label}: fitting from the other start")
    return max(results, key=lambda r: (r.silhouette_iou, -r.reprojection_px_median))
