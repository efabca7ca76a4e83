"""``benchmarks/policy_value.py``: its statistics and the step that makes oracle demonstrations look real."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import pytest

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmarks" / "policy_value.py"


def _benchmark() -> ModuleType:
    spec = importlib.util.spec_from_file_location("policy_value", BENCHMARK)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


policy_value = _benchmark()


@pytest.mark.parametrize(
    ("successes", "trials", "low", "high"),
    [(0, 50, 0.0, 0.0714), (25, 50, 0.3664, 0.6336), (50, 50, 0.9286, 1.0), (1, 10, 0.0179, 0.4042)],
)
def test_wilson_interval_matches_the_textbook_values(successes: int, trials: int, low: float, high: float) -> None:
    found = policy_value.wilson_interval(successes, trials)
    assert found == pytest.approx((low, high), abs=1e-3)


def test_summarize_reports_percent_and_handles_no_episodes() -> None:
    assert policy_value.summarize([True, False, False, False]) == {"pct": 25.0, "ci95": [4.6, 69.9], "n": 4}
    assert policy_value.summarize([]) == {"pct": None, "ci95": [None, None], "n": 0}


def test_learning_curve_checkpoints_end_at_the_last_step() -> None:
    def budget(steps: int, every: int | None) -> object:
        return policy_value.Budget(steps, 8, 160, 120, (0,), 50, 100_000, every)

    assert budget(6000, 1500).checkpoint_steps() == [1500, 3000, 4500, 6000]
    assert budget(6000, 2500).checkpoint_steps() == [2500, 5000, 6000]
    assert budget(6000, None).checkpoint_steps() == [6000]


def test_run_folders_are_named_by_every_training_setting() -> None:
    act = policy_value.Budget(3000, 8, 128, 96, (0, 1), 50, 100_000)
    assert act.run_name("oracle-B", 1) == "oracle-B_batch8_steps3000_seed1"  # the first runs' folders stay valid
    diffusion = policy_value.Budget(3000, 8, 128, 96, (0,), 50, 100_000, recipe="from-scratch-diffusion")
    assert diffusion.run_name("oracle-B", 1) == "oracle-B_from-scratch-diffusion_batch8_steps3000_seed1"


def test_only_recipes_without_a_pretrained_policy_can_be_chosen() -> None:
    assert {"from-scratch", "from-scratch-diffusion"} <= set(policy_value.FROM_SCRATCH_RECIPES)
    assert not {"octo-style", "openvla-style"} & set(policy_value.FROM_SCRATCH_RECIPES)  # they need Hub weights


def _arm(b_successes: int, a_successes: int, episodes: int = 50) -> dict:
    return {
        "B": policy_value.rates([{"successes": [i < b_successes for i in range(episodes)], "grasps": []}]),
        "A": policy_value.rates([{"successes": [i < a_successes for i in range(episodes)], "grasps": []}]),
    }


def test_verdict_applies_the_issue_targets_to_the_arms_that_ran() -> None:
    figures, targets = policy_value.verdict(
        {"real-only": _arm(5, 30), "real+rebot": _arm(15, 28), "oracle-B": _arm(20, 10)}
    )
    assert figures == {"gain_on_b_points": 20.0, "rebot_over_oracle_b": 0.75}
    assert targets == {
        "oracle_b_at_least_40pct": True,
        "gain_on_b_at_least_15_points": True,
        "object_a_kept": True,  # 56% is inside real-only's interval on A (60%, [46.2, 72.4])
        "at_least_70pct_of_oracle_b": True,
    }
    _, worse = policy_value.verdict({"real-only": _arm(5, 40), "real+rebot": _arm(10, 20)})
    assert worse == {"gain_on_b_at_least_15_points": False, "object_a_kept": False}
    assert policy_value.verdict({"oracle-B": _arm(0, 0)}) == ({}, {"oracle_b_at_least_40pct": False})


@pytest.mark.robot_models
@pytest.mark.slow
def test_recorded_demonstrations_lose_their_camera_before_the_pipeline_reads_them(tmp_path: Path) -> None:
    from lerobot_env_rebot.record import main as record_main
    from rebot_lerobot.sources.lerobot import LeRobotSource

    out = tmp_path / "demos"
    argv = ["--task", "widowx_spoon_on_plate", "--episodes", "1", "--out", str(out), "--width", "64", "--height", "48"]
    assert record_main(argv) == 0
    assert set(LeRobotSource(str(out)).load(0).calibration) == {"image_0"}  # the recorder knows its camera
    assert policy_value.strip_recorder_extras(out) == 1
    record = json.loads((out / "meta" / "rebot_episodes.jsonl").read_text().splitlines()[0])
    assert record["calibration"] == {} and record["source_extra"] == {}
    assert record["task"] == "put the spoon on plate"  # the instruction stays: real data has one
    assert LeRobotSource(str(out)).load(0).calibration == {}  # push must register the camera itself
    assert policy_value.strip_recorder_extras(out) == 0
