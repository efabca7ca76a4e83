"""The Hub push: offline it fails clearly and keeps the local dataset."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from lerobot.datasets import LeRobotDataset

from rebot_lerobot.errors import PushError
from rebot_lerobot.sinks.hub import push_dataset
from rebot_lerobot.sources.samples import SamplesSource
from tests.test_sink import write_all


def test_push_offline_fails_clearly_and_keeps_local(bridge_samples: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    write_all(SamplesSource(bridge_samples, episodes=[0]), out)
    assert os.environ.get("HF_HUB_OFFLINE") == "1"
    with pytest.raises(PushError, match="HF_HUB_OFFLINE") as info:
        push_dataset(out, "someone/ds")
    assert str(out) in str(info.value)
    assert LeRobotDataset("local/ds", root=out).meta.total_episodes == 1
