"""RLDS export (``python -m rebot_lerobot.export rlds``): round trip through the project's RLDS reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rebot_lerobot.errors import SinkError
from rebot_lerobot.export import export_rlds, main
from rebot_lerobot.sinks.rlds import RLDSExportConfig, camera_keys
from rebot_lerobot.sources.lerobot import LeRobotSource
from rebot_lerobot.sources.rlds import RLDSSource, load_feature_specs
from tests.conftest import shared_path
from tests.helpers import psnr
from tests.training_data import small_dataset

DEBUG = ("data", "bridge_rlds_debug", "bridge_dataset", "1.0.0")


@pytest.fixture
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return small_dataset(tmp_path_factory.getbasetemp() / "training_data")


def test_round_trip_through_the_rlds_reader(dataset: Path, tmp_path: Path) -> None:
    summary = export_rlds(dataset, tmp_path / "rlds", RLDSExportConfig(name="rebot_test", episodes_per_shard=3))
    assert summary.path == tmp_path / "rlds" / "rebot_test" / "1.0.0"
    assert summary.episodes == 4 and summary.shards == 2
    info = json.loads((summary.path / "dataset_info.json").read_text())
    assert info["splits"][0]["shardLengths"] == ["3", "1"]
    assert int(info["splits"][0]["numBytes"]) == summary.num_bytes > 0
    original, exported = LeRobotSource(dataset), RLDSSource(summary.path, preset="bridge")
    assert len(exported) == len(original) == 4
    steps = 0
    for index in range(4):
        a, b = original.load(index), exported.load(index)
        assert b.instruction == a.instruction
        np.testing.assert_array_equal(b.action, a.action)
        np.testing.assert_array_equal(b.state, a.state)
        assert list(b.cameras) == list(a.cameras) == ["image_0"]
        frames_a, frames_b = list(a.cameras["image_0"]), list(b.cameras["image_0"])
        assert len(frames_a) == len(frames_b) == a.length
        assert min(psnr(x, y) for x, y in zip(frames_a, frames_b, strict=True)) >= 30.0
        steps += a.length
    assert summary.steps == steps
    assert not (tmp_path / "rlds.rebot-partial").exists()


def test_records_are_standard_tfrecords_with_bridge_flags_and_provenance(dataset: Path, tmp_path: Path) -> None:
    from tfrecord.reader import tfrecord_loader

    summary = export_rlds(dataset, tmp_path / "rlds", RLDSExportConfig(name="t"))
    shard = next(summary.path.glob("t-train.tfrecord-00000-of-00001"))
    records = list(tfrecord_loader(str(shard), None))  # tfrecord's own reader checks the framing
    assert len(records) == 4
    first = records[0]
    length = len(first["steps/is_first"])
    assert first["steps/is_first"].tolist() == [1] + [0] * (length - 1)
    assert first["steps/is_last"].tolist() == [0] * (length - 1) + [1]
    assert first["steps/reward"].tolist() == [0.0] * (length - 1) + [1.0]
    provenance = json.loads(bytes(first["episode_metadata/rebot_provenance"]).decode())
    assert provenance["source_episode_index"] == 0 and provenance["episode_id"] == "real_samples/episode_0"


def test_feature_spec_matches_the_shared_bridge_debug_dataset(dataset: Path, tmp_path: Path) -> None:
    debug = shared_path(*DEBUG)
    summary = export_rlds(dataset, tmp_path / "rlds", RLDSExportConfig(name="t"))
    ours, theirs = load_feature_specs(summary.path / "features.json"), load_feature_specs(debug / "features.json")
    shared = sorted(set(ours) & set(theirs))
    assert {"steps/observation/image_0", "steps/observation/state", "steps/action", "steps/language_instruction",
            "steps/is_first", "steps/is_last", "steps/is_terminal", "steps/reward", "steps/discount",
            "episode_metadata/file_path", "episode_metadata/episode_id", "episode_metadata/has_image_0",
            "episode_metadata/has_language"} <= set(shared)  # fmt: skip
    for key in shared:
        a, b = ours[key], theirs[key]
        assert (a.kind, a.dtype, a.per_step, a.encoding) == (b.kind, b.dtype, b.per_step, b.encoding), key
        if a.kind == "image":
            assert len(a.shape) == len(b.shape) == 3 and a.shape[2] == b.shape[2] == 3, key
        else:
            assert a.shape == b.shape, key
    raw_ours = json.loads((summary.path / "features.json").read_text())
    raw_theirs = json.loads((debug / "features.json").read_text())
    assert raw_ours["pythonClassName"] == raw_theirs["pythonClassName"]
    steps_ours = raw_ours["featuresDict"]["features"]["steps"]
    steps_theirs = raw_theirs["featuresDict"]["features"]["steps"]
    assert steps_ours["pythonClassName"] == steps_theirs["pythonClassName"]
    for key, leaf in steps_theirs["sequence"]["feature"]["featuresDict"]["features"].items():
        if key in steps_ours["sequence"]["feature"]["featuresDict"]["features"]:
            mine = steps_ours["sequence"]["feature"]["featuresDict"]["features"][key]
            assert mine["pythonClassName"] == leaf["pythonClassName"], key


def test_cli_writes_and_refuses_to_overwrite(dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "rlds"
    assert main(["rlds", str(dataset), "--out", str(out), "--name", "cli", "--episodes", "0:2"]) == 0
    printed = capsys.readouterr().out
    assert "2 episodes" in printed and "MB" in printed
    assert len(RLDSSource(out / "cli" / "1.0.0")) == 2
    assert main(["rlds", str(dataset), "--out", str(out), "--name", "cli"]) == 1
    assert "exists" in capsys.readouterr().err
    with pytest.raises(SinkError):
        export_rlds(dataset, out, RLDSExportConfig(name="cli"))


def test_camera_names_map_to_bridge_slots() -> None:
    assert camera_keys(["image_0", "image_2"]) == {"image_0": "image_0", "image_2": "image_2"}
    assert camera_keys(["exterior_1_left", "image_0", "wrist_left"]) == {
        "exterior_1_left": "image_1",
        "image_0": "image_0",
        "wrist_left": "image_2",
    }
