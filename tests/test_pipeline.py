"""The synthesis pipeline end to end on the project's own sample episodes (no ../shared needed)."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from rebot_lerobot.calibrate.cameras import registration_inits, resolve_cameras
from rebot_lerobot.calibrate.config import RegistrationConfig
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.errors import SinkError
from rebot_lerobot.pipeline import PipelineError, SynthConfig, run
from rebot_lerobot.push import main as push_main
from rebot_lerobot.sinks.lerobot import is_lerobot_dataset, read_provenance, staging_dir_for
from rebot_lerobot.sources.lerobot import LeRobotSource
from rebot_lerobot.synth.variant import Variant, synthesize_variant
from rebot_lerobot.twin.camera import camera_preset
from tests.helpers import psnr

pytestmark = [pytest.mark.robot_models, pytest.mark.slow]


def config(sample: Path, out: Path, **overrides: object) -> SynthConfig:
    fields: dict[str, object] = {"source": str(sample), "objects": ["green_cube"], "out": str(out), "vcodec": "h264"}
    fields.update(overrides)
    return SynthConfig(**fields)  # type: ignore[arg-type]


def episode_table(root: Path) -> list[tuple[int, str, list[float]]]:
    dataset = LeRobotDataset(f"local/{root.name}", root=root)
    table = dataset.hf_dataset.with_format("numpy")
    rows = []
    for index in range(dataset.meta.total_episodes):
        record = dataset.meta.episodes[index]
        actions = np.asarray(table[record["dataset_from_index"] : record["dataset_to_index"]]["action"])
        rows.append((int(record["length"]), str(record["tasks"][0]), actions.ravel().tolist()))
    return rows


def test_end_to_end_with_report(sample: Path, tmp_path: Path) -> None:
    out = tmp_path / "rebot"
    summary = run(config(sample, out, objects=["green_cube", "box:0.3x0.3x0.3"], per_episode=2,
                         report=str(tmp_path / "report")), progress=False)  # fmt: skip
    assert summary.synthesized == 2 and sum(summary.rejected.values()) == 2
    assert set(summary.rejected) <= {"object left the gripper", "object not lifted", "object sank below the table"}
    source = LeRobotSource(sample)
    synthetic = LeRobotSource(out)
    assert len(synthetic) == 2
    for index in range(2):
        copy, original = synthetic.load(index), source.load(index)
        np.testing.assert_array_equal(copy.action, original.action)  # real actions, unchanged
        np.testing.assert_array_equal(copy.state, original.state)
        assert copy.instruction == "put the green cube on the table"
        assert len(list(copy.cameras["image_0"])) == original.length
    provenance = read_provenance(out)
    assert [p["source_extra"]["object"] for p in provenance] == ["green_cube", "green_cube"]
    assert all(p["source_extra"]["validation"]["accepted"] for p in provenance)
    assert all("position_m" in p["source_extra"]["light"] for p in provenance)  # the fitted light, or why none
    # the table the objects stood on (from the video where it shows the object, else the fingertip rule)
    assert all(-0.05 < p["source_extra"]["table_height_m"] < 0.05 for p in provenance)
    assert all("table_height_m" in o.report["table"] for o in summary.outcomes)
    html = (tmp_path / "report" / "index.html").read_text()
    assert "green_cube" in html and "box:0.3x0.3x0.3" in html
    assert any((tmp_path / "report" / "assets").glob("*_strip.png"))
    assert json.loads((tmp_path / "report" / "summary.json").read_text())["synthesized"] == 2
    # Where the time went, per stage: every stage this run went through took some (no registration: the
    # sample episodes carry their cameras).
    stages = summary.stage_seconds
    assert "registration" not in stages
    for name in ("decode", "twin render", "segmentation", "inpainting", "table fit", "light fit", "variant replay",
                 "variant render", "composite", "encode + write"):  # fmt: skip
        assert stages[name] > 0, name
    assert sum(o.stage_seconds.get("variant replay", 0) for o in summary.outcomes) == pytest.approx(
        stages["variant replay"]
    )
    # Again with the first run's cache: backgrounds, tables and lights are read, so the twin that guides their
    # segmentation is not rendered, no table or light is fitted, and the frames are the same.
    again = run(config(sample, tmp_path / "again", objects=["green_cube", "box:0.3x0.3x0.3"], per_episode=2,
                       background_cache=str(out) + ".rebot-cache"), progress=False)  # fmt: skip
    assert again.synthesized == 2
    assert not {"twin render", "segmentation", "inpainting", "table fit", "light fit"} & {
        k for k, v in again.stage_seconds.items() if v > 0
    }
    for index in range(2):
        first_frames = np.stack(list(synthetic.load(index).cameras["image_0"]))
        frames = np.stack(list(LeRobotSource(tmp_path / "again").load(index).cameras["image_0"]))
        # The same frames go to the encoder; its decoded output was equal in every run alone, but one full
        # suite saw 0.015 % of pixels up to 6 levels apart (as tests/test_sink.py saw for h264 under load).
        assert frames.shape == first_frames.shape and (frames != first_frames).mean() < 0.001
        assert psnr(frames, first_frames) > 45.0


def test_an_unknown_object_fails_before_any_work(sample: Path, tmp_path: Path) -> None:
    """A misspelt object is reported at once, naming it, with nothing written or registered."""
    with pytest.raises(PipelineError, match=r"--objects: unknown object 'unicorn'"):
        run(config(sample, tmp_path / "out", objects=["green_cube", "unicorn"]), progress=False)
    with pytest.raises(PipelineError, match=r"--containers: .*'box:0x1x1'"):
        run(config(sample, tmp_path / "out", containers=["box:0x1x1"]), progress=False)
    assert not any(tmp_path.iterdir())


def test_a_wrong_camera_folder_fails_before_any_work(sample: Path, tmp_path: Path) -> None:
    """A mistyped --calibration folder, an empty one, or a corrupt camera file is reported at once."""
    runs = tmp_path / "runs"
    with pytest.raises(PipelineError, match=r"--calibration .*cameras_typo: no such folder"):
        run(config(sample, runs / "a", calibration=str(tmp_path / "cameras_typo")), progress=False)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(PipelineError, match=r"holds no camera.json files"):
        run(config(sample, runs / "b", calibration=str(empty)), progress=False)
    broken = tmp_path / "cameras" / "rebot_sample_episode_0" / "image_0" / "camera.json"
    broken.parent.mkdir(parents=True)
    broken.write_text('{"width": 320, "height": 240')
    with pytest.raises(PipelineError, match=r"cannot read camera file .*camera.json"):
        run(config(sample, runs / "c", calibration=str(tmp_path / "cameras")), progress=False)
    assert not runs.exists()


def test_init_cameras_start_registration_from_the_users_camera(sample: Path, tmp_path: Path) -> None:
    """--init-cameras: a rough camera.json per camera (or per episode and camera) replaces the preset as the start."""
    episode = LeRobotSource(sample).load(0)
    rough = camera_preset("simplerenv_bridge").scaled(320, 240)
    rough.T_world_from_camera[:3, 3] += [0.02, 0.0, 0.01]
    folder = tmp_path / "rough"
    folder.mkdir()
    rough.save(folder / "image_0.json")
    # The sample calibrates its own camera: trusted as it is, not registered, whatever the folder holds.
    assert registration_inits(episode, folder) == {}
    uncalibrated = dataclasses.replace(episode, calibration={})
    start = registration_inits(uncalibrated, folder)["image_0"]
    assert isinstance(start, CameraCalibration)
    assert np.allclose(start.T_world_from_camera, rough.T_world_from_camera)
    assert start.extra["preset"] == str(folder / "image_0.json")
    per_episode = folder / episode.episode_id.replace("/", "_") / "image_0" / "camera.json"
    per_episode.parent.mkdir(parents=True)
    camera_preset("simplerenv_bridge").scaled(320, 240).save(per_episode)
    assert registration_inits(uncalibrated, folder)["image_0"].extra["preset"] == str(per_episode)
    with pytest.raises(PipelineError, match=r"--init-cameras starts registration: it needs --calibration auto"):
        run(config(sample, tmp_path / "a", calibration="preset", init_cameras=str(folder)), progress=False)
    with pytest.raises(PipelineError, match=r"--init-cameras .*nowhere: no such folder"):
        run(config(sample, tmp_path / "b", init_cameras=str(tmp_path / "nowhere")), progress=False)


def test_same_seed_same_frames_other_seed_other_frames(sample: Path, tmp_path: Path) -> None:
    episode = LeRobotSource(sample).load(0)
    cfg = config(sample, tmp_path / "unused", background="none")
    cameras = resolve_cameras(episode, None)
    real = {name: np.stack(list(episode.cameras[name])) for name in cameras}

    def frames(seed: int) -> tuple[str, np.ndarray]:
        synthetic, _, _ = synthesize_variant(episode, Variant(0, "green_cube", None, seed), cameras, real, real, cfg)
        assert synthetic is not None
        return synthetic.instruction, np.stack(list(synthetic.cameras["image_0"]))

    task_a, frames_a = frames(11)
    task_b, frames_b = frames(11)
    _, frames_c = frames(12)
    assert task_a == task_b and np.array_equal(frames_a, frames_b)
    assert not np.array_equal(frames_a, frames_c)


def test_interrupted_run_leaves_no_dataset_and_resume_matches(sample: Path, tmp_path: Path) -> None:
    reference = tmp_path / "reference"
    run(config(sample, reference, background="none"), progress=False)

    out = tmp_path / "rebot"

    def interrupt(outcome: object) -> None:
        raise KeyboardInterrupt  # as a user's Ctrl-C after the first episode

    with pytest.raises(KeyboardInterrupt):
        run(config(sample, out, background="none"), progress=False, on_episode=interrupt)
    assert not out.exists() and not is_lerobot_dataset(out) and staging_dir_for(out).exists()
    # Another table or shadow would mix two outputs in one dataset: refused, naming them, the shard kept.
    with pytest.raises(SinkError, match=r"shadow_strength: 0\.25 -> 0\.5; table: 'video' -> 'gripper'"):
        run(config(sample, out, background="none", mode="resume", table="gripper", shadow_strength=0.5),
            progress=False)  # fmt: skip
    summary = run(config(sample, out, background="none", mode="resume"), progress=False)
    assert summary.resumed == 1 and summary.synthesized == 1
    assert episode_table(out) == episode_table(reference)


def test_every_replay_rejected_writes_nothing_and_says_so(sample: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "rebot"
    code = push_main(["--source", str(sample), "--objects", "box:0.3x0.3x0.3", "--out", str(out),
                      "--background", "none", "--no-progress"])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 2 and "every replay was rejected" in captured.err
    assert "synthesized 0" in captured.out and "no dataset written" in captured.out
    assert not is_lerobot_dataset(out)


def test_config_file_and_bad_config(sample: Path, tmp_path: Path) -> None:
    path = tmp_path / "run.yaml"
    path.write_text(f"source: {sample}\nobjects: [green_cube]\nout: {tmp_path / 'x'}\nper_episode: 2\nseed: 5\n")
    loaded = SynthConfig.from_file(path, seed=7)
    assert loaded.per_episode == 2 and loaded.seed == 7 and loaded.objects == ["green_cube"]
    path.write_text("source: a\nobjects: [b]\nout: c\ncolour: red\n")
    with pytest.raises(Exception, match="unknown field"):
        SynthConfig.from_file(path)
    assert push_main(["--objects", "green_cube"]) == 1


def test_worker_processes_give_the_same_dataset(sample: Path, tmp_path: Path) -> None:
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    run(config(sample, serial, background="none"), progress=False)
    summary = run(config(sample, parallel, background="none", workers=2), progress=False)
    assert summary.synthesized == 2
    assert episode_table(parallel) == episode_table(serial)


def test_generic_guess_cameras_are_warned_about(caplog: pytest.LogCaptureFixture) -> None:
    """DROID's exterior presets are guesses: using one says so; a real calibration is used silently."""

    from rebot_lerobot.episode import Episode, Provenance
    from rebot_lerobot.frames import ArrayFrames

    T = 4
    episode = Episode(
        episode_id="droid/guess",
        cameras={"exterior_1_left": ArrayFrames(np.zeros((T, 192, 320, 3), dtype=np.uint8))},
        action=np.zeros((T, 8)),
        state=np.zeros((T, 8)),
        gripper=np.zeros(T),
        instruction="pick up the cup",
        fps=5.0,
        robot_type="franka_panda_robotiq_2f85",
        provenance=Provenance(source="test", episode_index=0, source_format="samples"),
        joint_positions=np.zeros((T, 7)),
    )
    with caplog.at_level(logging.WARNING, logger="rebot_lerobot.calibrate.cameras"):
        cameras = resolve_cameras(episode, None)
    assert cameras["exterior_1_left"].extra["preset"] == "droid_exterior_1"
    assert "droid/guess/exterior_1_left" in caplog.text and "generic guess" in caplog.text
    caplog.clear()
    calibrated = camera_preset("droid_exterior_1")
    calibrated.extra = {"confident": True}
    with caplog.at_level(logging.WARNING, logger="rebot_lerobot.calibrate.cameras"):
        resolve_cameras(dataclasses.replace(episode, calibration={"exterior_1_left": calibrated}), None)
    assert "generic guess" not in caplog.text


def test_episodes_with_guessed_cameras_are_rejected_unless_allowed(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """DROID without a registration: nothing is composited on a guessed camera, and the reason says why."""
    from tests.conftest import shared_path

    droid = shared_path("data", "droid")
    out = tmp_path / "droid_out"
    code = push_main(
        ["--source", str(droid), "--objects", "green_cube", "--per-episode", "1", "--episodes", "3",
         "--calibration", "preset", "--out", str(out)]
    )  # fmt: skip
    assert code == 2 and not out.exists()
    assert "uncalibrated camera: exterior_1_left, exterior_2_left only a generic guess" in capsys.readouterr().out


@pytest.mark.robot_models
def test_dataset_extrinsics_marked_refine_start_a_local_registration(tmp_path: Path) -> None:
    """A calibration the dataset marks approximate (DROID's) is refined from, and kept if the fit fails."""
    from tests.test_calibrate import FAST, make_synthetic, replace_frames

    synthetic = make_synthetic()
    truth = synthetic["truth"]
    approximate = _moved(truth, 0.02)  # the dataset's camera is 2 cm off
    approximate.extra = {"origin": "camera_extrinsics.image_0", "refine": True}
    episode = dataclasses.replace(synthetic["episode"], calibration={"image_0": approximate})
    found = resolve_cameras(episode, "auto", tmp_path / "cache", registration=FAST)["image_0"]
    assert found.extra["init"] == "given" and found.extra["confident"] is True
    assert "global_search" not in str(found.extra["method"])
    # The refine path, not the accuracy (benchmarks/registration_basin.py measures that): this scene's
    # silhouettes leave the focal-distance valley flat (the fit's objective prefers a camera about 2 cm
    # along it, IoU 0.966, to one 0.9 cm off, 0.957), so the test asks for a fit that sits on the valley
    # and explains the gripper to a pixel.
    error = np.linalg.norm(found.T_world_from_camera[:3, 3] - truth.T_world_from_camera[:3, 3])
    assert error < 0.03, error
    assert found.extra["reprojection_px_median"] < 1.0

    # The video of one trajectory with the states of another: no camera explains it, the fit is not
    # confident, and the dataset's own camera stays.
    from rebot_lerobot.replay.scripted import scripted_pick_place

    other = scripted_pick_place(pick_xy_m=(0.24, -0.14), place_xy_m=(0.36, 0.12))
    video = np.asarray(synthetic["video"])[: other.length]
    mismatched = dataclasses.replace(replace_frames(other, video), calibration={"image_0": approximate})
    quick = dataclasses.replace(FAST, levels=(80,), evals=(60,), time_offsets=(), loss_frames=6, max_frames=12)
    kept = resolve_cameras(mismatched, "auto", tmp_path / "cache", registration=quick)["image_0"]
    np.testing.assert_allclose(kept.T_world_from_camera, approximate.T_world_from_camera)
    # Without "refine", the dataset's calibration is trusted as it is: no registration at all.
    trusted = dataclasses.replace(approximate, extra={})
    plain = dataclasses.replace(episode, calibration={"image_0": trusted})
    trusted_marks = {"verified": True, "camera_source": "dataset", "verification": "the dataset's calibration"}
    assert resolve_cameras(plain, "auto", tmp_path / "none", registration=FAST)["image_0"].extra == trusted_marks
    assert not (tmp_path / "none").exists()


def _moved(camera: CameraCalibration, metres: float) -> CameraCalibration:
    T = camera.T_world_from_camera.copy()
    T[:3, 3] += metres * np.array([0.6, -0.64, 0.48])
    return CameraCalibration(camera.width, camera.height, camera.K.copy(), T)


def _position_error_m(camera: CameraCalibration, truth: CameraCalibration) -> float:
    return float(np.linalg.norm(camera.T_world_from_camera[:3, 3] - truth.T_world_from_camera[:3, 3]))


def test_a_camera_that_cannot_be_registered_keeps_its_fallback(caplog: pytest.LogCaptureFixture) -> None:
    """The robot never moves in view: registration fails for that camera, the run goes on with the preset,
    which is not verified either (its check fails on a still video): the pipeline rejects the episode."""
    from tests.test_calibrate import FAST, make_synthetic, replace_frames

    synthetic = make_synthetic()
    episode = synthetic["episode"]
    still = replace_frames(episode, np.repeat(np.asarray(synthetic["video"])[:1], episode.length, axis=0))
    quick = dataclasses.replace(FAST, max_frames=12)  # the preset's check reads 12 frames, not all 32
    with caplog.at_level(logging.WARNING, logger="rebot_lerobot.calibrate.cameras"):
        cameras = resolve_cameras(still, "auto", None, quick)
    assert cameras["image_0"].extra.get("preset") == "simplerenv_bridge"
    assert "registration failed" in caplog.text and "moving robot" in caplog.text
    assert cameras["image_0"].extra["verified"] is False and "failed its check" in caplog.text
    assert "registration failed: " in str(cameras["image_0"].extra["verification"])


def _far_camera() -> CameraCalibration:
    """A camera 18 cm from SimplerEnv's Bridge preset (320x240): the preset does not explain its video."""
    from rebot_lerobot.twin.camera import look_at_camera
    from tests.test_calibrate import HEIGHT, WIDTH

    return look_at_camera(np.array([-0.1, -0.25, 0.45]), np.array([0.3, 0.0, 0.05]), WIDTH, HEIGHT, 45.0)


def _registration_never_confident(monkeypatch: pytest.MonkeyPatch, check: RegistrationConfig) -> None:
    """Registration in ``calibrate.cameras`` made to fail: a short fit held to an IoU no fit reaches.

    Checks of given cameras (``evaluate``) keep ``check``'s honest thresholds, in a run too.
    """
    from rebot_lerobot.calibrate import cameras as cameras_module
    from rebot_lerobot.calibrate.fit import evaluate, register

    never = dataclasses.replace(check, levels=(80,), evals=(20,), time_offsets=(), loss_frames=6, max_frames=12,
                                min_iou=1.01)  # fmt: skip
    monkeypatch.setattr(cameras_module, "register", lambda *a, **k: register(*a, **{**k, "config": never}))
    monkeypatch.setattr(cameras_module, "evaluate", lambda *a, **k: evaluate(*a, **{**k, "config": check}))


def test_a_preset_is_used_only_where_it_passes_its_check(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """No registration (``preset``), or one that is not confident: the preset is verified only where it
    passes the registration's own quality check on the episode; a user's camera.json is verified as given."""
    import tests.test_calibrate as synthetic_videos
    from rebot_lerobot.calibrate.cameras import uncalibrated_reason, unverified_cameras
    from rebot_lerobot.pipeline import _reason_class
    from tests.test_calibrate import FAST, HEIGHT, WIDTH, make_synthetic

    monkeypatch.setattr(synthetic_videos, "TRUE_SHIFT", 0.0)  # a preset holds no time offset
    preset = camera_preset("simplerenv_bridge").scaled(WIDTH, HEIGHT)
    at_preset = make_synthetic(truth=preset)["episode"]
    # Another id: the cache knows in-memory videos by episode id and states, and both have the same states.
    far = dataclasses.replace(make_synthetic(truth=_far_camera())["episode"], episode_id="far/episode_0")
    cache = tmp_path / "cache"

    passed = resolve_cameras(at_preset, "preset", cache, FAST)["image_0"]
    assert passed.extra["verified"] is True and passed.extra["camera_source"] == "preset"
    assert str(passed.extra["verification"]).startswith("preset simplerenv_bridge passed its check (silhouette IoU")
    np.testing.assert_allclose(passed.T_world_from_camera, preset.T_world_from_camera, atol=1e-9)
    failed = resolve_cameras(far, "preset", cache, FAST)
    assert failed["image_0"].extra["verified"] is False and failed["image_0"].extra["preset"] == "simplerenv_bridge"
    reason = uncalibrated_reason(unverified_cameras(failed))
    assert reason.startswith("uncalibrated camera: image_0 failed its check (preset simplerenv_bridge: silhouette IoU")
    assert _reason_class(reason) == "uncalibrated camera: image_0 failed its check"

    # Registration not confident: the preset is the fallback only where it passes the same check (cached).
    _registration_never_confident(monkeypatch, FAST)
    assert resolve_cameras(at_preset, "auto", cache, FAST)["image_0"].extra["camera_source"] == "preset"
    fallback = resolve_cameras(far, "auto", cache, FAST)["image_0"]
    assert fallback.extra["verified"] is False and fallback.extra["camera_source"] == "preset"
    assert "registration not confident: silhouette IoU" in str(fallback.extra["verification"])

    # --calibration DIR: the user's own camera is verified as it is; one marked not confident is not used.
    (tmp_path / "calibration").mkdir()
    (tmp_path / "doubtful").mkdir()
    _far_camera().save(tmp_path / "calibration" / "image_0.json")
    given = resolve_cameras(far, str(tmp_path / "calibration"), cache, FAST)["image_0"]
    assert given.extra["verified"] is True and given.extra["camera_source"] == "file"
    doubtful = _far_camera()
    doubtful.extra["confident"] = False
    doubtful.save(tmp_path / "doubtful" / "image_0.json")
    rejected = resolve_cameras(far, str(tmp_path / "doubtful"), cache, FAST)["image_0"]
    assert rejected.extra["verified"] is False and "marked not confident" in str(rejected.extra["verification"])


def test_an_episode_whose_camera_cannot_be_verified_is_written_only_if_allowed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Filmed far from the preset, registration failing and the preset failing its check: nothing is
    composited, and the summary, the skipped record and the report say why; ``--allow-guess-cameras``
    composites it anyway (and its provenance says the camera was not verified)."""
    from rebot_lerobot.sinks.lerobot import LeRobotSink, VideoSettings
    from tests.test_calibrate import FAST, make_synthetic

    far = make_synthetic(truth=_far_camera())
    sink = LeRobotSink(tmp_path / "source", video=VideoSettings(vcodec="h264", crf=18))
    sink.write(far["episode"], 0)
    sink.finalize()
    _registration_never_confident(monkeypatch, FAST)
    args = ["--source", str(tmp_path / "source"), "--objects", "green_cube", "--background", "none", "--vcodec",
            "h264", "--no-progress", "--background-cache", str(tmp_path / "cache")]  # fmt: skip

    out, report = tmp_path / "rejected", tmp_path / "report"
    code = push_main([*args, "--out", str(out), "--report", str(report)])
    printed = capsys.readouterr().out
    assert code == 2 and not is_lerobot_dataset(out)
    assert "synthesized 0, rejected 1 (uncalibrated camera: image_0 failed its check: 1)" in printed
    (skipped,) = LeRobotSink(out, mode="resume").skipped_records()
    assert skipped["reason"].startswith("uncalibrated camera: image_0 failed its check (preset simplerenv_bridge: ")
    assert "registration not confident" in skipped["reason"] and "--allow-guess-cameras" in skipped["reason"]
    assert skipped["cameras"]["image_0"]["verified"] is False
    assert json.loads((report / "summary.json").read_text())["rejected"] == {
        "uncalibrated camera: image_0 failed its check": 1
    }
    assert "image_0 failed its check (preset simplerenv_bridge: silhouette IoU" in (report / "index.html").read_text()

    allowed = tmp_path / "allowed"
    assert push_main([*args, "--out", str(allowed), "--allow-guess-cameras"]) == 0
    assert "synthesized 1, rejected 0" in capsys.readouterr().out
    (record,) = read_provenance(allowed)
    camera = record["source_extra"]["cameras"]["image_0"]
    assert camera["verified"] is False and camera["camera_source"] == "preset"
