"""Real + synthetic mixing (policies.mix): ratio, per-task budget, provenance, lerobot's aggregate."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from policies import MixError
from policies.mix import MixConfig, _feature_mismatch, mix, select_synthetic
from rebot_lerobot.sinks.lerobot import read_provenance
from rebot_lerobot.sources.lerobot import LeRobotSource
from tests.training_data import small_dataset

TASKS = ("put the carrot on the towel", "put the spoon on the towel")


@pytest.fixture
def datasets(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.getbasetemp() / "training_data"
    return small_dataset(base), small_dataset(base, "synthetic", num_episodes=6, tasks=TASKS)


def test_select_synthetic_takes_turns_between_tasks_within_the_budget() -> None:
    tasks = ["a"] * 5 + ["b"] * 2 + ["c"] * 4
    assert select_synthetic(tasks, limit=None, per_task=None, seed=0) == list(range(11))
    chosen = select_synthetic(tasks, limit=None, per_task=3, seed=0)
    assert [tasks[i] for i in chosen].count("a") == 3 and [tasks[i] for i in chosen].count("b") == 2
    assert len(chosen) == 8
    few = select_synthetic(tasks, limit=3, per_task=100, seed=1)
    assert sorted(tasks[i] for i in few) == ["a", "b", "c"]  # one per task before any task gets a second
    assert select_synthetic(tasks, 4, 100, seed=7) == select_synthetic(tasks, 4, 100, seed=7)


def test_mix_keeps_ratio_budget_and_provenance(datasets: tuple[Path, Path], tmp_path: Path) -> None:
    real, synthetic = datasets
    out = tmp_path / "mix"
    summary = mix(MixConfig(synthetic=synthetic, real=real, out=out, ratio=0.75, per_task=2, seed=3))
    assert (summary.real, summary.synthetic) == (4, 3)
    assert sum(summary.synthetic_per_task.values()) == 3 and max(summary.synthetic_per_task.values()) == 2
    merged = LeRobotDataset(f"local/{out.name}", root=out)
    assert merged.meta.total_episodes == 7
    records = read_provenance(out)
    assert [r["origin"] for r in records] == ["real"] * 4 + ["synthetic"] * 3
    assert [r["episode_index"] for r in records] == list(range(7))
    assert [r["mix_source"]["episode_index"] for r in records[:4]] == [0, 1, 2, 3]
    mixed = LeRobotSource(out)
    for index, record in enumerate(records):
        source = LeRobotSource(Path(record["mix_source"]["dataset"])).load(record["mix_source"]["episode_index"])
        episode = mixed.load(index)
        assert episode.instruction == source.instruction == record["task"]
        np.testing.assert_array_equal(episode.action, source.action)
    assert sorted(merged.meta.tasks.index) == sorted({"put the green cube on the towel", *summary.synthetic_per_task})
    assert not out.with_name("mix.rebot-mixing").exists()


def test_synthetic_only_with_per_task_budget(datasets: tuple[Path, Path], tmp_path: Path) -> None:
    _, synthetic = datasets
    summary = mix(MixConfig(synthetic=synthetic, out=tmp_path / "budget", per_task=1))
    assert (summary.real, summary.synthetic) == (0, 2)
    assert summary.synthetic_per_task == dict.fromkeys(TASKS, 1)


def test_bad_inputs_are_refused(datasets: tuple[Path, Path], tmp_path: Path) -> None:
    real, synthetic = datasets
    with pytest.raises(MixError, match="not a LeRobot dataset"):
        mix(MixConfig(synthetic=tmp_path, real=real, out=tmp_path / "x"))
    with pytest.raises(MixError, match="exists"):
        mix(MixConfig(synthetic=synthetic, real=real, out=real))
    with pytest.raises(MixError, match="ratio"):
        mix(MixConfig(synthetic=synthetic, real=real, out=tmp_path / "y", ratio=-1))
    a = {"action": {"dtype": "float32", "shape": [7]}, "observation.state": {"dtype": "float32", "shape": [7]}}
    b = {"action": {"dtype": "float32", "shape": [8]}, "observation.state": {"dtype": "float32", "shape": [7]}}
    assert _feature_mismatch(a, b) == ["action: float32 [7] vs float32 [8]"]
