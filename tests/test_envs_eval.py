"""``lerobot-eval --env.type=rebot`` end to end, offline on CPU, for a checkpoint ``lerobot-train`` wrote.

Opt-in (about a minute: two training steps of ACT and two evaluation episodes): set
``REBOT_ENVS_EVAL_CHECK=1``. The dataset is the oracle's (the same keys as a ``push`` dataset of
Bridge episodes), at 64x48 to keep it short.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [
    pytest.mark.robot_models,
    pytest.mark.slow,
    pytest.mark.skipif(
        os.environ.get("REBOT_ENVS_EVAL_CHECK") != "1",
        reason="set REBOT_ENVS_EVAL_CHECK=1 to train 2 ACT steps and run lerobot-eval (about a minute)",
    ),
]


def _run(*args: str) -> None:
    result = subprocess.run(args, capture_output=True, text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]


def test_lerobot_eval_rolls_out_a_trained_checkpoint(tmp_path: Path) -> None:
    bin_dir = Path(sys.executable).parent
    data = tmp_path / "oracle"
    size = ["--width", "64", "--height", "48"]
    _run(sys.executable, "-m", "lerobot_env_rebot.record", "--task", "widowx_carrot_on_plate", "--episodes", "2",
         "--out", str(data), *size)  # fmt: skip
    _run(str(bin_dir / "lerobot-train"), "--dataset.repo_id=local/oracle", f"--dataset.root={data}",
         "--policy.type=act", "--policy.device=cpu", "--policy.push_to_hub=false",
         "--policy.pretrained_backbone_weights=null", "--steps=2", "--batch_size=2", "--num_workers=0",
         "--save_freq=2", f"--output_dir={tmp_path / 'train'}", "--wandb.enable=false")  # fmt: skip
    checkpoint = tmp_path / "train" / "checkpoints" / "000002" / "pretrained_model"
    _run(str(bin_dir / "lerobot-eval"), "--env.type=rebot", "--env.task=widowx_carrot_on_plate",
         "--env.observation_width=64", "--env.observation_height=48", f"--policy.path={checkpoint}",
         "--policy.device=cpu", "--eval.n_episodes=2", "--eval.batch_size=1",
         f"--output_dir={tmp_path / 'eval'}")  # fmt: skip
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())["overall"]
    assert info["n_episodes"] == 2 and 0.0 <= info["pc_success"] <= 100.0
    assert 0.0 <= info["avg_max_reward"] <= 1.0  # the grasp rate
    assert all(Path(p).is_file() for p in info["video_paths"])
