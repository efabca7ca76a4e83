"""Finetuning recipes: ``lerobot-train`` configuration files plus what each one needs from a dataset.

A recipe is a JSON file in ``policies/recipes/`` in ``lerobot-train``'s own configuration format
(``lerobot-train --config_path=FILE``: the fields of ``lerobot.configs.train.TrainPipelineConfig``;
a pretrained policy is named ``policy.path``, as lerobot's parser allows). The dataset, the output
folder and any extra flags are added on the command line. This module knows, per recipe, which
dataset features it reads, which packages and Hub downloads it needs, and checks all of that before
a run, so that a user gets one clear sentence rather than a traceback ten minutes into a job:

* :func:`check_dataset`: the dataset has the cameras, state, action (and task text) the recipe uses;
* :func:`check_packages`: the policy's optional packages are installed (``transformers``, ``peft``,
  ``diffusers``), with the pip line that installs them;
* :func:`check_pretrained`: pretrained weights are on disk or the Hub is reachable
  (:class:`~policies.HubWeightsUnavailableError` otherwise);
* :func:`parse_train_config`: the full argument list goes through lerobot's own parser
  (``lerobot.configs.parser.wrap`` + ``TrainPipelineConfig.validate``), exactly as ``lerobot-train``
  would parse it, and the policy config checks the dataset's features (``validate_features``).
"""

from __future__ import annotations

import importlib.util
import json
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from policies import HubWeightsUnavailableError, RecipeError

RECIPES_DIR = Path(__file__).resolve().parent / "recipes"
"""Where the recipe files live."""

CAMERA_PREFIX = "observation.images."


@dataclass(frozen=True)
class Recipe:
    """One finetuning recipe.

    Attributes:
        name: What the user types (``octo-style``).
        file: JSON file name in :data:`RECIPES_DIR` (lerobot-train configuration format).
        policy_type: lerobot policy type (``smolvla``, ``pi05``, ``act``, ``diffusion``).
        summary: One line for ``--help`` and the README.
        uses_task: Whether the policy reads the task text (VLAs do; ACT and diffusion do not).
        max_vector_dim: Largest state / action width the policy accepts (VLAs pad to 32), or None.
        packages: ``(import name, pip requirement)`` of optional packages the policy needs.
        hub_assets: Hub repositories the run downloads besides the policy's weights (tokenizers,
            vision-language backbones); they are needed even when ``policy.path`` is a local folder.
    """

    name: str
    file: str
    policy_type: str
    summary: str
    uses_task: bool = False
    max_vector_dim: int | None = None
    packages: tuple[tuple[str, str], ...] = ()
    hub_assets: tuple[str, ...] = field(default_factory=tuple)

    @property
    def path(self) -> Path:
        """The recipe's configuration file."""
        return RECIPES_DIR / self.file

    def load(self) -> dict[str, Any]:
        """The recipe file as a dict."""
        return json.loads(self.path.read_text())

    @property
    def pretrained(self) -> str | None:
        """``policy.path`` of the recipe (Hub repo id or folder of pretrained weights), None from scratch."""
        return self.load().get("policy", {}).get("path")

    def uses(self) -> str:
        """The dataset features the recipe reads, in words."""
        parts = ["observation.images.* (at least one camera)", "observation.state", "action"]
        if self.uses_task:
            parts.append("the task text of every episode")
        return ", ".join(parts)


_TRANSFORMERS = ("transformers", "lerobot[transformers-dep]==0.6.1")
RECIPES: dict[str, Recipe] = {
    recipe.name: recipe
    for recipe in (
        Recipe(
            name="octo-style",
            file="octo-style.json",
            policy_type="smolvla",
            summary="full finetune of SmolVLA (lerobot/smolvla_base), batch 256, lr 4e-5 (the paper's Octo setting)",
            uses_task=True,
            max_vector_dim=32,
            packages=(_TRANSFORMERS, ("num2words", "lerobot[smolvla]==0.6.1")),
            hub_assets=("HuggingFaceTB/SmolVLM2-500M-Video-Instruct",),
        ),
        Recipe(
            name="openvla-style",
            file="openvla-style.json",
            policy_type="pi05",
            summary="LoRA (rank 32, all linear layers) on pi0.5 (lerobot/pi05_base), batch 32, lr 5e-4 (OpenVLA's)",
            uses_task=True,
            max_vector_dim=32,
            packages=(_TRANSFORMERS, ("peft", "lerobot[peft]==0.6.1"), ("scipy", "lerobot[pi]==0.6.1")),
            hub_assets=("google/paligemma-3b-pt-224",),
        ),
        Recipe(
            name="from-scratch",
            file="from-scratch.json",
            policy_type="act",
            summary="ACT from scratch (small transformer, no pretrained backbone): trains offline, on a CPU",
        ),
        Recipe(
            name="from-scratch-diffusion",
            file="from-scratch-diffusion.json",
            policy_type="diffusion",
            summary="Diffusion Policy from scratch, frames resized to 96x128: trains offline, on a CPU",
            packages=(("diffusers", "lerobot[diffusion]==0.6.1"),),
        ),
    )
}
"""Every recipe by name."""


def get_recipe(name: str) -> Recipe:
    """The recipe called ``name``.

    Raises:
        RecipeError: No such recipe; the message lists them.
    """
    try:
        return RECIPES[name]
    except KeyError:
        raise RecipeError(f"unknown recipe {name!r}; recipes: {', '.join(RECIPES)}") from None


@dataclass(frozen=True)
class DatasetFeatures:
    """What a local LeRobot dataset offers a policy.

    Attributes:
        root: Dataset folder.
        repo_id: ``local/<folder name>`` (what ``--dataset.repo_id`` is given).
        cameras: Camera feature keys (``observation.images.image_0``).
        state_dim: Width of ``observation.state``, None when absent.
        action_dim: Width of ``action``, None when absent.
        tasks: The dataset's task texts.
        features: ``meta/info.json``'s feature dict, as lerobot reads it.
    """

    root: Path
    repo_id: str
    cameras: tuple[str, ...]
    state_dim: int | None
    action_dim: int | None
    tasks: tuple[str, ...]
    features: dict[str, dict]


def read_dataset_features(root: str | Path) -> DatasetFeatures:
    """Read a local LeRobot v3 dataset's features through lerobot (offline).

    Raises:
        RecipeError: ``root`` is not a complete LeRobot dataset.
    """
    from lerobot.datasets import LeRobotDatasetMetadata

    root = Path(root).resolve()
    if not (root / "meta" / "info.json").is_file():
        raise RecipeError(f"{root}: not a LeRobot dataset (no meta/info.json)")
    repo_id = f"local/{root.name}"
    try:
        meta = LeRobotDatasetMetadata(repo_id, root=root)
    except Exception as exc:  # lerobot raises many kinds; all mean "cannot be read"
        raise RecipeError(f"{root}: lerobot cannot read this dataset: {exc}") from exc
    features = dict(meta.features)
    cameras = tuple(k for k, v in features.items() if k.startswith(CAMERA_PREFIX) and v["dtype"] in ("video", "image"))

    def width(key: str) -> int | None:
        return int(features[key]["shape"][0]) if key in features else None

    tasks = tuple(str(t) for t in meta.tasks.index) if meta.tasks is not None else ()
    return DatasetFeatures(root, repo_id, cameras, width("observation.state"), width("action"), tasks, features)


def check_dataset(recipe: Recipe, dataset: DatasetFeatures) -> None:
    """Refuse a dataset that lacks a feature ``recipe`` uses.

    Raises:
        RecipeError: The message names the recipe, what it uses and what the dataset lacks.
    """
    missing = []
    if not dataset.cameras:
        missing.append("a camera (observation.images.*)")
    for key, dim in (("observation.state", dataset.state_dim), ("action", dataset.action_dim)):
        if dim is None:
            missing.append(key)
        elif recipe.max_vector_dim is not None and dim > recipe.max_vector_dim:
            missing.append(f"{key} of at most {recipe.max_vector_dim} values (it has {dim})")
    if recipe.uses_task and not any(task.strip() for task in dataset.tasks):
        missing.append("task text")
    if missing:
        raise RecipeError(
            f"recipe {recipe.name!r} cannot train on {dataset.root}: it uses {recipe.uses()}; "
            f"the dataset lacks {'; '.join(missing)}"
        )


def check_packages(recipe: Recipe) -> None:
    """Refuse to start when a package the policy imports is missing.

    Raises:
        RecipeError: The message gives the pip line that installs the missing packages.
    """
    missing = [(module, req) for module, req in recipe.packages if importlib.util.find_spec(module) is None]
    if missing:
        requirements = list(dict.fromkeys(req for _, req in missing))
        raise RecipeError(
            f"recipe {recipe.name!r} ({recipe.policy_type}) needs {', '.join(m for m, _ in missing)}: "
            f"pip install {' '.join(repr(r) for r in requirements)}"
        )


def _hub_offline() -> bool:
    from huggingface_hub import constants

    return bool(constants.is_offline_mode())


def is_available(repo_or_dir: str) -> bool:
    """Whether a pretrained policy / Hub asset is on this machine (a folder, or in the Hugging Face cache)."""
    path = Path(repo_or_dir).expanduser()
    if path.is_dir():
        return True
    from huggingface_hub import try_to_load_from_cache

    for name in ("config.json", "tokenizer_config.json", "model.safetensors"):
        try:
            if isinstance(try_to_load_from_cache(repo_or_dir, name), str):
                return True
        except Exception:  # a folder-like string that is not a valid repo id
            return False
    return False


def missing_downloads(recipe: Recipe, pretrained: str | None = None) -> list[str]:
    """Hub repositories ``recipe`` would download that are not on this machine (empty when all are)."""
    wanted = [pretrained or recipe.pretrained, *recipe.hub_assets]
    return [name for name in wanted if name and not is_available(name)]


def check_pretrained(recipe: Recipe, pretrained: str | None = None) -> None:
    """Fail clearly when the recipe needs Hub downloads and the Hub cannot be reached.

    Args:
        recipe: The recipe.
        pretrained: Replaces the recipe's ``policy.path`` (a folder or repo id), if given.

    Raises:
        HubWeightsUnavailableError: Something to download is not cached and ``HF_HUB_OFFLINE`` is set.
    """
    missing = missing_downloads(recipe, pretrained)
    if missing and _hub_offline():
        raise HubWeightsUnavailableError(
            f"recipe {recipe.name!r} needs {', '.join(missing)} from the Hugging Face Hub, which is not in the "
            "local cache, and the Hub is offline (HF_HUB_OFFLINE=1). Download them while online "
            f"(`hf download {missing[0]}`), or pass --pretrained DIR for the policy weights."
        )


def train_args(
    recipe: Recipe,
    dataset: DatasetFeatures,
    output_dir: Path,
    extra: Sequence[str] = (),
    pretrained: str | None = None,
    config_path: Path | None = None,
) -> list[str]:
    """The ``lerobot-train`` arguments of a run (without the program name).

    Args:
        recipe: The recipe.
        dataset: The dataset to train on.
        output_dir: Training output folder (must not exist yet; lerobot refuses to overwrite it).
        extra: Further ``lerobot-train`` flags, appended last so that they override the recipe.
        pretrained: Replaces the recipe's ``policy.path``.
        config_path: Use this configuration file instead of the recipe's own.
    """
    args = [
        f"--config_path={config_path or recipe.path}",
        f"--dataset.repo_id={dataset.repo_id}",
        f"--dataset.root={dataset.root}",
        f"--output_dir={output_dir}",
        f"--job_name={recipe.name}",
    ]
    if pretrained:
        args.append(f"--policy.path={pretrained}")
    return [*args, *extra]


def _parse(args: Sequence[str]) -> Any:
    """Parse ``args`` as ``lerobot-train`` does (its ``parser.wrap``), then ``validate()``."""
    import lerobot.policies  # noqa: F401  (registers every policy config class, as lerobot-train's imports do)
    from lerobot.configs import parser
    from lerobot.configs.train import TrainPipelineConfig

    def identity(cfg):  # type: ignore[no-untyped-def]  # wrap() reads the annotation at run time
        return cfg

    identity.__annotations__ = {"cfg": TrainPipelineConfig}
    # lerobot keeps `policy.path` values read from config files in module globals; start clean.
    parser._config_path_args.clear()
    parser._config_yaml_overrides.clear()
    saved = sys.argv
    sys.argv = ["lerobot-train", *args]
    try:
        cfg = parser.wrap()(identity)()
        cfg.validate()
        return cfg
    except SystemExit as exc:  # draccus' DecodingError is printed, then wrap() exits
        raise RecipeError(f"lerobot's configuration parser rejected the arguments (exit {exc.code}): {args}") from exc
    except RecipeError:
        raise
    except Exception as exc:
        raise RecipeError(f"lerobot's configuration parser rejected the arguments: {exc}") from exc
    finally:
        sys.argv = saved
        parser._config_path_args.clear()
        parser._config_yaml_overrides.clear()


def _check_policy_features(recipe: Recipe, cfg: Any, dataset: DatasetFeatures) -> None:
    """Let the policy config judge the dataset's features (lerobot's ``validate_features``)."""
    from lerobot.configs import FeatureType
    from lerobot.utils.feature_utils import dataset_to_policy_features

    features = dataset_to_policy_features(dataset.features)
    policy = cfg.policy
    policy.output_features = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
    policy.input_features = {k: f for k, f in features.items() if k not in policy.output_features}
    try:
        policy.validate_features()
    except Exception as exc:
        raise RecipeError(
            f"recipe {recipe.name!r}: {recipe.policy_type} rejects {dataset.root}'s features: {exc}"
        ) from exc


@dataclass(frozen=True)
class ParsedRecipe:
    """A recipe's configuration as lerobot parsed it.

    Attributes:
        config: The ``TrainPipelineConfig`` (validated: optimizer and scheduler presets filled in).
        args: The ``lerobot-train`` arguments it was parsed from.
        substituted: True when the pretrained weights were not on this machine and the config was
            parsed with ``policy.type`` in place of ``policy.path`` (lerobot reads a pretrained
            policy's architecture from its ``config.json``; the recipe's overrides are the same).
    """

    config: Any
    args: list[str]
    substituted: bool


def parse_train_config(
    recipe: Recipe,
    dataset: DatasetFeatures,
    output_dir: Path,
    extra: Sequence[str] = (),
    pretrained: str | None = None,
) -> ParsedRecipe:
    """Build and validate the recipe's full training configuration with lerobot's own parser, offline.

    When the recipe's pretrained policy is not on this machine, its configuration is parsed with the
    policy's default architecture (``policy.type``) instead: every other field, and every override
    the recipe makes on the pretrained config, goes through the same parser.

    Raises:
        RecipeError: lerobot rejects the configuration or the dataset's features.
    """
    args = train_args(recipe, dataset, output_dir, extra, pretrained)
    source = pretrained or recipe.pretrained
    if source is None or is_available(source):
        cfg = _parse(args)
        substituted = False
    else:
        data = recipe.load()
        data["policy"].pop("path")
        data["policy"] = {"type": recipe.policy_type, **data["policy"]}
        with tempfile.TemporaryDirectory(prefix="rebot-recipe-") as tmp:
            path = Path(tmp) / recipe.file
            path.write_text(json.dumps(data))
            cfg = _parse(train_args(recipe, dataset, output_dir, extra, None, config_path=path))
        substituted = True
    if cfg.policy is None or cfg.policy.type != recipe.policy_type:
        kind = None if cfg.policy is None else cfg.policy.type
        raise RecipeError(f"recipe {recipe.name!r} should configure a {recipe.policy_type} policy, got {kind}")
    _check_policy_features(recipe, cfg, dataset)
    return ParsedRecipe(cfg, args, substituted)
