"""Finetuning recipes (policies.recipes) and the launcher (python -m policies.finetune)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from policies import HubWeightsUnavailableError, RecipeError
from policies.finetune import FinetuneConfig, command, main, prepare
from policies.recipes import (
    RECIPES,
    check_dataset,
    check_packages,
    check_pretrained,
    get_recipe,
    parse_train_config,
    read_dataset_features,
)
from rebot_lerobot.sinks.lerobot import read_provenance
from tests.training_data import pushed_dataset, small_dataset

TRAIN_2_STEPS = ["--steps=2", "--batch_size=2", "--log_freq=1", "--policy.device=cpu", "--num_workers=0"]


@pytest.fixture
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return small_dataset(tmp_path_factory.getbasetemp() / "training_data")


def test_every_recipe_is_a_valid_lerobot_config(dataset: Path, tmp_path: Path) -> None:
    features = read_dataset_features(dataset)
    for name, recipe in RECIPES.items():
        parsed = parse_train_config(recipe, features, tmp_path / name)
        cfg = parsed.config
        assert cfg.policy.type == recipe.policy_type, name
        assert cfg.optimizer is not None and Path(cfg.dataset.root) == dataset, name
        assert parsed.substituted == (recipe.pretrained is not None), name  # no Hub weights on this machine
    octo = parse_train_config(get_recipe("octo-style"), features, tmp_path / "o").config
    assert octo.batch_size == 256 and octo.optimizer.lr == pytest.approx(4e-5)
    assert not octo.policy.freeze_vision_encoder and not octo.policy.train_expert_only  # full finetune
    openvla = parse_train_config(get_recipe("openvla-style"), features, tmp_path / "v").config
    assert openvla.batch_size == 32 and openvla.optimizer.lr == pytest.approx(5e-4)
    assert (openvla.peft.method_type, openvla.peft.r, openvla.peft.target_modules) == ("LORA", 32, "all-linear")
    act = parse_train_config(get_recipe("from-scratch"), features, tmp_path / "a", ["--steps=7"]).config
    assert act.steps == 7 and act.policy.pretrained_backbone_weights is None
    diffusion = parse_train_config(get_recipe("from-scratch-diffusion"), features, tmp_path / "d").config
    assert tuple(diffusion.policy.resize_shape) == (96, 128) and diffusion.policy.pretrained_backbone_weights is None


def test_lerobots_parser_rejects_a_bad_flag(dataset: Path, tmp_path: Path) -> None:
    features = read_dataset_features(dataset)
    with pytest.raises(RecipeError, match="configuration parser"):
        parse_train_config(get_recipe("from-scratch"), features, tmp_path / "x", ["--policy.no_such_field=1"])
    with pytest.raises(RecipeError, match="exists"):
        parse_train_config(get_recipe("from-scratch"), features, tmp_path)


def test_pretrained_recipes_fail_clearly_offline(dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    for name in ("octo-style", "openvla-style"):
        with pytest.raises(HubWeightsUnavailableError, match="HF_HUB_OFFLINE"):
            check_pretrained(get_recipe(name))
        assert main([name, "--dataset", str(dataset), "--output", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert "Hugging Face Hub" in err and "Traceback" not in err
    assert main(["openvla-style", "--dataset", str(dataset), "--output", str(tmp_path / "c"), "--check"]) == 0
    out = capsys.readouterr().out
    assert "lerobot.scripts.lerobot_train" in out and "openvla-style.json" in out and "checked with" in out


def test_recipes_refuse_datasets_that_lack_their_features(dataset: Path, tmp_path: Path) -> None:
    features = read_dataset_features(dataset)
    assert features.cameras == ("observation.images.image_0",) and features.state_dim == features.action_dim == 7
    no_camera = dataclasses.replace(features, cameras=())
    with pytest.raises(RecipeError, match=r"lacks a camera"):
        check_dataset(get_recipe("from-scratch"), no_camera)
    no_task = dataclasses.replace(features, tasks=("",))
    check_dataset(get_recipe("from-scratch"), no_task)  # ACT does not read the task
    with pytest.raises(RecipeError, match="task text"):
        check_dataset(get_recipe("octo-style"), no_task)
    wide = dataclasses.replace(features, action_dim=40)
    with pytest.raises(RecipeError, match="at most 32"):
        check_dataset(get_recipe("openvla-style"), wide)
    with pytest.raises(RecipeError, match="not a LeRobot dataset"):
        read_dataset_features(tmp_path)
    with pytest.raises(RecipeError, match="unknown recipe"):
        get_recipe("octo")


def test_missing_packages_are_named_with_their_pip_line() -> None:
    check_packages(get_recipe("from-scratch"))  # ACT needs no optional package
    recipe = dataclasses.replace(get_recipe("from-scratch"), packages=(("no_such_module_xyz", "lerobot[xyz]==0.6.1"),))
    with pytest.raises(RecipeError, match=r"needs no_such_module_xyz: pip install 'lerobot\[xyz\]==0.6.1'"):
        check_packages(recipe)


def test_batch_256_over_gpus_is_data_parallel(dataset: Path, tmp_path: Path) -> None:
    parsed, cmd = prepare(FinetuneConfig("octo-style", dataset, tmp_path / "run", gpus=1, check=True))
    assert cmd[1:3] == ["-m", "lerobot.scripts.lerobot_train"]
    launch = command(parsed, 4)
    assert "accelerate.commands.launch" in launch and "--num_processes=4" in launch
    assert launch[-1] == "--batch_size=64"  # 64 per process x 4 processes = 256
    with pytest.raises(RecipeError, match="split evenly"):
        command(parsed, 3)


def _predict(output: Path, dataset: Path) -> torch.Tensor:
    """Load the run's last checkpoint with lerobot and predict an action for the dataset's first frame."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.datasets import LeRobotDataset
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    checkpoint = output / "checkpoints" / "last" / "pretrained_model"
    policy = get_policy_class(PreTrainedConfig.from_pretrained(checkpoint).type).from_pretrained(checkpoint)
    policy.eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    item = LeRobotDataset(f"local/{dataset.name}", root=dataset)[0]
    observation = {k: v for k, v in item.items() if k.startswith("observation.")}
    with torch.no_grad():
        return post(policy.select_action(pre({**observation, "task": item["task"]})))


@pytest.mark.robot_models
@pytest.mark.slow
@pytest.mark.parametrize("recipe", ["from-scratch", "from-scratch-diffusion"])
def test_from_scratch_trains_on_a_pushed_dataset_and_predicts(
    recipe: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    _, rebot = pushed_dataset(tmp_path_factory.getbasetemp() / "training_data")
    output = tmp_path_factory.mktemp(recipe) / "run"
    assert main([recipe, "--dataset", str(rebot), "--output", str(output), "--", *TRAIN_2_STEPS]) == 0
    assert (output / "checkpoints" / "000002" / "pretrained_model" / "model.safetensors").is_file()
    action = _predict(output, rebot)
    assert action.shape == (1, read_dataset_features(rebot).action_dim) and torch.isfinite(action).all()


@pytest.mark.robot_models
@pytest.mark.slow
def test_from_scratch_trains_on_a_real_synthetic_mix(tmp_path_factory: pytest.TempPathFactory) -> None:
    sample, rebot = pushed_dataset(tmp_path_factory.getbasetemp() / "training_data")
    output = tmp_path_factory.mktemp("mix") / "run"
    args = ["from-scratch", "--dataset", str(rebot), "--real", str(sample), "--ratio", "0.5", "--output", str(output)]
    assert main([*args, "--", *TRAIN_2_STEPS]) == 0
    mixed = output.with_name("run-mix")
    assert [r["origin"] for r in read_provenance(mixed)] == ["real", "real", "synthetic"]
    action = _predict(output, mixed)
    assert action.shape == (1, 7) and torch.isfinite(action).all()
