"""The LeRobot writer: round trip, atomicity, resume, overwrite, full disk."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from rebot_lerobot.errors import EpisodeError, SinkError
from rebot_lerobot.sinks.lerobot import (
    DatasetSpec,
    LeRobotSink,
    VideoSettings,
    encoder_queues,
    episode_frames,
    is_lerobot_dataset,
    read_provenance,
    staging_dir_for,
    video_frame_counts,
    wait_for_encoder,
)
from rebot_lerobot.sources.samples import SamplesSource
from tests.helpers import psnr

FAST = VideoSettings(vcodec="h264", crf=18)


def write_all(source: SamplesSource, out: Path, mode: str = "new") -> LeRobotSink:
    sink = LeRobotSink(out, mode=mode, video=FAST)  # type: ignore[arg-type]
    for order, index in enumerate(source.episode_indices()):
        if not sink.is_finished(order):
            sink.write(source.load(index), order)
    sink.finalize()
    return sink


def test_round_trip_keeps_actions_tasks_and_provenance(bridge_samples: Path, tmp_path: Path) -> None:
    source = SamplesSource(bridge_samples)
    out = tmp_path / "ds"
    write_all(source, out)
    assert not staging_dir_for(out).exists()
    dataset = LeRobotDataset("local/ds", root=out)
    assert dataset.meta.total_episodes == 4 and dataset.meta.robot_type == "widowx_250s"
    assert dataset.meta.fps == 5
    for index in range(4):
        record = dataset.meta.episodes[index]
        episode = source.load(index)
        assert record["length"] == episode.length
        actions = np.stack(
            [
                dataset.hf_dataset[i]["action"].numpy()
                for i in range(record["dataset_from_index"], record["dataset_to_index"])
            ]
        )
        np.testing.assert_array_equal(actions, episode.action)
    assert list(dataset.meta.tasks.index) == ["put the green cube on the towel"]
    provenance = read_provenance(out)
    assert [p["episode_index"] for p in provenance] == [0, 1, 2, 3]
    assert provenance[2]["episode_id"] == "samples/episode_2" and provenance[2]["source_format"] == "samples"


def test_merge_prints_nothing(bridge_samples: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    import av

    source = SamplesSource(bridge_samples)
    sink = LeRobotSink(tmp_path / "ds", video=FAST)
    sink.write(source.load(source.episode_indices()[0]), 0)
    av.logging.restore_default_callback()  # as lerobot's encoder leaves FFmpeg: its own INFO-level printer
    capfd.readouterr()
    sink.finalize()
    printed = capfd.readouterr()
    # lerobot's merge would print two tqdm bars and FFmpeg's "moving the moov atom" line per video
    assert "moov atom" not in printed.err and "Copy data and videos" not in printed.err + printed.out
    assert LeRobotDataset("local/ds", root=tmp_path / "ds").meta.total_episodes == 1


def test_existing_out_needs_overwrite_or_resume(bridge_samples: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(SinkError, match="--overwrite"):
        LeRobotSink(out)
    with pytest.raises(SinkError, match="not a LeRobot dataset"):
        LeRobotSink(out, mode="overwrite")
    assert (out / "notes.txt").read_text() == "mine"


def test_failed_episode_leaves_no_trace_and_keeps_finished_ones(bridge_samples: Path, tmp_path: Path) -> None:
    (bridge_samples / "episode_2" / "rgb.mp4").write_bytes(
        (bridge_samples / "episode_2" / "rgb.mp4").read_bytes()[:1500]
    )
    source = SamplesSource(bridge_samples)
    out = tmp_path / "ds"
    sink = LeRobotSink(out, video=FAST)
    sink.write(source.load(0), 0)
    sink.write(source.load(1), 1)
    with pytest.raises(EpisodeError) as info:
        sink.write(source.load(2), 2)
    assert info.value.episode == "samples/episode_2"
    assert sink.finished_orders() == [0, 1] and not sink.shard_dir(2).exists()
    assert not out.exists()  # nothing that looks like a dataset at --out
    with pytest.raises(SinkError, match="--resume"):
        LeRobotSink(out)
    resumed = LeRobotSink(out, mode="resume", video=FAST)
    assert resumed.finished_orders() == [0, 1]


def test_overwrite_replaces_only_when_complete(bridge_samples: Path, tmp_path: Path) -> None:
    source = SamplesSource(bridge_samples, episodes=[0, 1])
    out = tmp_path / "ds"
    write_all(source, out)
    sink = LeRobotSink(out, mode="overwrite", video=FAST)
    sink.write(SamplesSource(bridge_samples).load(3), 0)
    # interrupted here: the old dataset is still there, whole
    assert LeRobotDataset("local/ds", root=out).meta.total_episodes == 2
    sink.finalize()
    dataset = LeRobotDataset("local/ds", root=out)
    assert dataset.meta.total_episodes == 1 and dataset.meta.episodes[0]["length"] == 15


def test_episode_that_does_not_fit_the_dataset(bridge_samples: Path, tmp_path: Path) -> None:
    source = SamplesSource(bridge_samples)
    sink = LeRobotSink(tmp_path / "ds", video=FAST)
    sink.write(source.load(0), 0)
    other = source.load(1)
    other.robot_type = "franka_panda_robotiq_2f85"
    with pytest.raises(EpisodeError, match="robot_type"):
        sink.write(other, 1)


def test_resume_refuses_a_different_run(bridge_samples: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    sink = LeRobotSink(out, video=FAST, run_info={"source": "a"})
    sink.write(SamplesSource(bridge_samples).load(0), 0)
    with pytest.raises(SinkError, match="different run \\(source: 'a' -> 'b'\\)"):
        LeRobotSink(out, mode="resume", run_info={"source": "b"})
    with pytest.raises(SinkError, match="table: 'not recorded' -> 'gripper'"):
        LeRobotSink(out, mode="resume", run_info={"source": "a", "table": "gripper"})


def _can_mount_tmpfs() -> bool:
    return os.geteuid() == 0 and shutil.which("mount") is not None


@pytest.mark.skipif(not _can_mount_tmpfs(), reason="needs root to mount a small tmpfs (a real full disk)")
def test_full_disk_gives_clear_error_and_no_dataset(bridge_samples: Path, tmp_path: Path) -> None:
    disk = tmp_path / "small_disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=160k", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        source = SamplesSource(bridge_samples)
        out = disk / "ds"
        with pytest.raises(SinkError, match="no space left"):
            write_all(source, out)
        assert not is_lerobot_dataset(out)
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_writing_prints_no_encoder_summary(
    bridge_samples: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    import av

    source = SamplesSource(bridge_samples)
    sink = LeRobotSink(tmp_path / "ds", video=VideoSettings("h264"))
    av.logging.restore_default_callback()  # FFmpeg's own printer, as lerobot leaves it
    capfd.readouterr()
    sink.write(source.load(source.episode_indices()[0]), 0)
    printed = capfd.readouterr()
    # libx264 closes each video with a dozen "[libx264 @ 0x...] frame I:..." lines at INFO level
    assert "libx264" not in printed.err, printed.err[-300:]


def test_streamed_frames_match_the_png_path(bridge_samples: Path, tmp_path: Path) -> None:
    """The sink streams frames to the encoder; lerobot's default path writes PNGs and encodes them after.
    Same encoder settings, same decoded frames."""
    import av

    source = SamplesSource(bridge_samples)
    episode = source.load(source.episode_indices()[0])
    sink = LeRobotSink(tmp_path / "streamed", video=FAST)
    sink.write(episode, 0)
    sink.finalize()
    spec = DatasetSpec.from_episode(episode, "local/png")
    png = LeRobotDataset.create(
        repo_id="local/png", fps=spec.fps, root=tmp_path / "png", robot_type=spec.robot_type, use_videos=True,
        features={k: {**v, "shape": tuple(v["shape"])} for k, v in spec.features.items()},
        rgb_encoder=FAST.encoder(480),  # crf given: the size does not matter
    )  # fmt: skip
    for frame in episode_frames(episode, spec):
        png.add_frame(frame)
    png.save_episode()
    png.finalize()

    def decoded(root: Path) -> np.ndarray:
        (video,) = sorted(root.rglob("*.mp4"))
        with av.open(str(video)) as container:
            return np.stack([f.to_ndarray(format="rgb24") for f in container.decode(video=0)])

    streamed, written = decoded(tmp_path / "streamed"), decoded(tmp_path / "png")
    assert len(streamed) == episode.length
    np.testing.assert_array_equal(streamed, written)


def _decoded_episodes(root: Path) -> list[np.ndarray]:
    from rebot_lerobot.sources.lerobot import LeRobotSource

    dataset = LeRobotSource(root)
    return [np.stack(list(dataset.load(i).cameras["image_0"])) for i in dataset.episode_indices()]


def test_a_shard_of_several_episodes_merges_like_one_shard_each(bridge_samples: Path, tmp_path: Path) -> None:
    """Positions 0-2 in one shard (1 rejected) and 3 alone merge to the dataset that a shard per episode
    gives: same episodes in order, frames, provenance; the rejection is recorded."""
    source = SamplesSource(bridge_samples)
    episodes = [source.load(i) for i in source.episode_indices()]
    singles = LeRobotSink(tmp_path / "singles", video=FAST)
    for order in (0, 2, 3):
        singles.write(episodes[order], order)
    singles.finalize()

    grouped = LeRobotSink(tmp_path / "grouped", video=FAST)
    with grouped.shard(0) as shard:
        assert shard.add(episodes[0], 0, {"variant": 0}) == episodes[0].length
        shard.skip(1, {"episode_id": episodes[1].episode_id, "reason": "object left the gripper"})
        shard.add(episodes[2], 2, {"variant": 2})
    grouped.write(episodes[3], 3)
    assert grouped.finished_orders() == [0, 2, 3] and grouped.is_finished(0) and not grouped.is_finished(1)
    assert [(r["order"], r["reason"]) for r in grouped.skipped_records()] == [(1, "object left the gripper")]
    assert len(list(grouped.shards_dir.iterdir())) == 2
    grouped.finalize()

    assert [p["order"] for p in read_provenance(tmp_path / "grouped")] == [0, 2, 3]
    assert read_provenance(tmp_path / "grouped")[1]["variant"] == 2
    for ours, theirs in zip(
        _decoded_episodes(tmp_path / "grouped"), _decoded_episodes(tmp_path / "singles"), strict=True
    ):
        # The same frames, encoded twice: equal when the machine is idle, but a full suite under load once
        # gave 3.6 % of pixels up to 6 levels apart (the encoder's threads), so what is asserted is that
        # each episode is the same episode in the same place, to within the encoder's choices.
        assert ours.shape == theirs.shape
        assert psnr(ours, theirs) > 40.0


def test_an_interrupted_shard_leaves_nothing(bridge_samples: Path, tmp_path: Path) -> None:
    (bridge_samples / "episode_1" / "rgb.mp4").write_bytes(
        (bridge_samples / "episode_1" / "rgb.mp4").read_bytes()[:1500]
    )
    source = SamplesSource(bridge_samples)
    sink = LeRobotSink(tmp_path / "ds", video=FAST)
    with pytest.raises(EpisodeError), sink.shard(0) as shard:
        shard.add(source.load(0), 0)
        shard.add(source.load(1), 1)  # its video is cut short: the episode written before goes too
    with pytest.raises(KeyboardInterrupt), sink.shard(0) as shard:
        shard.add(source.load(0), 0)
        raise KeyboardInterrupt
    assert list(sink.shards_dir.iterdir()) == [] and sink.finished_orders() == []
    with sink.shard(0) as shard:
        shard.add(source.load(0), 0)
    assert sink.finished_orders() == [0]


def _keyframe_positions(video: Path) -> list[int]:
    import av

    with av.open(str(video)) as container:
        return [i for i, packet in enumerate(container.demux(video=0)) if packet.size and packet.is_keyframe]


@pytest.mark.parametrize("gop", [2, 5])
def test_the_keyframe_interval_reaches_the_video(bridge_samples: Path, tmp_path: Path, gop: int) -> None:
    sink = LeRobotSink(tmp_path / "ds", video=VideoSettings(vcodec="h264", crf=18, gop=gop))
    sink.write(SamplesSource(bridge_samples).load(0), 0)
    sink.finalize()
    (video,) = (tmp_path / "ds" / "videos").rglob("*.mp4")
    keyframes = _keyframe_positions(video)
    assert len(keyframes) > 2 and set(np.diff(keyframes)) == {gop}


def _drop_last_frame(video: Path) -> None:
    """Rewrite ``video`` without its last frame (stream copy: the other frames' packets as they were)."""
    import av

    shorter = video.with_name("shorter.mp4")
    with av.open(str(video)) as source, av.open(str(shorter), "w") as target:
        stream_in = source.streams.video[0]
        stream_out = target.add_stream_from_template(stream_in)
        packets = [p for p in source.demux(stream_in) if p.size]
        for packet in packets[:-1]:
            packet.stream = stream_out
            target.mux(packet)
    shorter.replace(video)


def test_a_video_short_of_its_rows_is_refused(bridge_samples: Path, tmp_path: Path) -> None:
    """What lerobot's streaming encoder leaves when it drops a frame (its queue full for 0.1 s): the shard's
    video one frame short of its rows. The shard is refused, not kept as a dataset that loads."""
    episode = SamplesSource(bridge_samples).load(0)
    sink = LeRobotSink(tmp_path / "ds", video=FAST)
    short = rf"holds {episode.length - 1} frames for {episode.length} rows"
    with pytest.raises(SinkError, match=short), sink.shard(0) as shard:
        shard.add(episode, 0)
        (video,) = shard.path.rglob("*.mp4")
        assert video_frame_counts(shard.path) == {"observation.images.image_0": episode.length}
        _drop_last_frame(video)
        assert video_frame_counts(shard.path) == {"observation.images.image_0": episode.length - 1}
    assert sink.finished_orders() == [] and list(sink.shards_dir.iterdir()) == []
    sink.write(episode, 0)  # written whole, it is kept
    assert sink.finalize() == tmp_path / "ds"
    assert video_frame_counts(tmp_path / "ds") == {"observation.images.image_0": episode.length}


def test_the_writer_waits_on_the_encoders_own_queues(bridge_samples: Path, tmp_path: Path) -> None:
    """The writer paces itself on lerobot's streaming-encoder queues (private in lerobot 0.6.1): they are
    found during an episode, one per camera with lerobot's 30 frames, and are gone once it is saved. (That a
    wait holds back a frame while a queue is full is not shown here: the encoder cannot be made slow on demand,
    and a 12-frame episode never fills 30.)"""
    episode = SamplesSource(bridge_samples).load(0)
    spec = DatasetSpec.from_episode(episode, "local/paced")
    dataset = LeRobotDataset.create(
        repo_id="local/paced", fps=spec.fps, root=tmp_path / "paced", robot_type=spec.robot_type, use_videos=True,
        features={k: {**v, "shape": tuple(v["shape"])} for k, v in spec.features.items()},
        rgb_encoder=FAST.encoder(480), streaming_encoding=True,
    )  # fmt: skip
    assert encoder_queues(dataset) == []  # no episode yet
    frames = list(episode_frames(episode, spec))
    dataset.add_frame(frames[0])
    (frame_queue,) = encoder_queues(dataset)
    assert frame_queue.maxsize == 30
    for frame in frames[1:]:
        wait_for_encoder(dataset, timeout_s=5.0)
        dataset.add_frame(frame)
    dataset.save_episode()
    assert encoder_queues(dataset) == []  # between episodes a wait has nothing to wait on
    dataset.finalize()
    assert video_frame_counts(tmp_path / "paced") == {"observation.images.image_0": episode.length}
