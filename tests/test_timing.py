"""Seconds per stage: accumulated where the work is marked, read as differences of snapshots."""

from __future__ import annotations

import time

import pytest

from rebot_lerobot.timing import stage, stage_seconds_since, stage_totals


def test_stage_seconds_since_a_snapshot() -> None:
    before = stage_totals()
    with stage("test sleep"):
        time.sleep(0.02)
    with pytest.raises(ValueError), stage("test sleep"):
        time.sleep(0.01)
        raise ValueError("a failing stage still counts its time")
    spent = stage_seconds_since(before)
    assert spent["test sleep"] == pytest.approx(0.03, abs=0.02)
    assert "variant render" not in spent  # stages that took no time since the snapshot are left out
    assert stage_seconds_since(stage_totals()) == {}
