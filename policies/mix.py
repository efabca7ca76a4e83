"""Real + synthetic episodes into one LeRobot dataset, with lerobot's own dataset tools.

``lerobot-train`` trains on one dataset (its ``MultiLeRobotDataset`` is disabled), so a real +
synthetic mix is built as one dataset first:

1. **Select.** Every real episode (or the first ``real_episodes``), and synthetic episodes drawn per
   task, up to ``per_task`` of each task (the paper's 100 per task) and ``ratio`` synthetic episodes per
   real one in all. Tasks take turns, so a small total is spread over every task; the draw within a
   task is seeded.
2. **Subset.** A dataset whose selection is not all of it is cut with lerobot's ``delete_episodes``;
   features only one side has (a camera the synthetic data left out) are removed with lerobot's
   ``remove_feature``, so that both sides have the same features (a warning names them).
3. **Merge** with lerobot's ``aggregate_datasets`` (real episodes first), into a staging folder
   that is moved into place once the merged dataset loads.
4. **Provenance.** ``meta/rebot_episodes.jsonl`` holds one line per episode of the mix:
   ``origin`` (``"real"`` / ``"synthetic"``), ``mix_source`` (the dataset folder and episode index it
   came from), and the record that dataset kept for it (a ReBot episode's source episode, object,
   seed, validation). ``meta/rebot_mix.json`` records the parameters and counts.
"""

from __future__ import annotations

import json
import logging
import random
import shutil
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from policies import MixError
from rebot_lerobot.sinks.lerobot import PROVENANCE_FILE, read_provenance

logger = logging.getLogger(__name__)

MIX_FILE = "meta/rebot_mix.json"
"""The mix's parameters and counts."""

PAPER_PER_TASK = 100
"""Synthetic episodes per task in the paper's finetuning experiments."""


@dataclass(frozen=True)
class MixConfig:
    """What goes into a mix.

    Attributes:
        synthetic: Synthetic (ReBot) dataset folder.
        out: Output folder (must not exist unless ``overwrite``).
        real: Real dataset folder, or None for synthetic episodes only (budget applied).
        ratio: Synthetic episodes per real episode (e.g. 1.0: as many synthetic as real); None: no
            limit besides ``per_task``.
        per_task: At most this many synthetic episodes of each task; None: no limit.
        real_episodes: Use only the first N real episodes; None: all.
        seed: Seed of the per-task draw.
        overwrite: Replace an existing ``out``.
    """

    synthetic: Path
    out: Path
    real: Path | None = None
    ratio: float | None = None
    per_task: int | None = PAPER_PER_TASK
    real_episodes: int | None = None
    seed: int = 0
    overwrite: bool = False


@dataclass(frozen=True)
class MixSummary:
    """What a mix holds.

    Attributes:
        out: The mixed dataset.
        real: Episodes from the real dataset.
        synthetic: Episodes from the synthetic dataset.
        synthetic_per_task: Synthetic episodes per task text.
    """

    out: Path
    real: int
    synthetic: int
    synthetic_per_task: dict[str, int]


def _meta(root: Path):  # type: ignore[no-untyped-def]
    from lerobot.datasets import LeRobotDatasetMetadata

    if not (root / "meta" / "info.json").is_file():
        raise MixError(f"{root}: not a LeRobot dataset (no meta/info.json)")
    return LeRobotDatasetMetadata(f"local/{root.name}", root=root)


def _tasks_of(meta) -> list[str]:  # type: ignore[no-untyped-def]
    return [str(tasks[0]) if len(tasks) else "" for tasks in meta.episodes["tasks"]]


def select_synthetic(tasks: Sequence[str], limit: int | None, per_task: int | None, seed: int) -> list[int]:
    """Choose synthetic episodes: at most ``per_task`` per task and ``limit`` in all, tasks taking turns.

    Args:
        tasks: Task text of every synthetic episode, by episode index.
        limit: Total to choose, None for no total limit.
        per_task: Per-task limit, None for none.
        seed: Seed of the shuffle within each task.

    Returns:
        Chosen episode indices, sorted.
    """
    by_task: dict[str, list[int]] = defaultdict(list)
    for index, task in enumerate(tasks):
        by_task[task].append(index)
    rng = random.Random(seed)
    queues = []
    for task in sorted(by_task):
        indices = list(by_task[task])
        rng.shuffle(indices)
        queues.append(indices[:per_task] if per_task is not None else indices)
    chosen: list[int] = []
    total = limit if limit is not None else sum(len(q) for q in queues)
    turn = 0
    while len(chosen) < total and any(queues):
        queue = queues[turn % len(queues)]
        if queue:
            chosen.append(queue.pop(0))
        turn += 1
    return sorted(chosen)


def _feature_mismatch(a: dict[str, dict], b: dict[str, dict]) -> list[str]:
    """Keys both datasets have whose dtype or shape differ."""
    return [
        f"{key}: {a[key]['dtype']} {list(a[key]['shape'])} vs {b[key]['dtype']} {list(b[key]['shape'])}"
        for key in sorted(set(a) & set(b))
        if a[key]["dtype"] != b[key]["dtype"] or list(a[key]["shape"]) != list(b[key]["shape"])
    ]


def _prepare(root: Path, keep: list[int], drop_features: list[str], work: Path, label: str) -> Path:
    """``root`` cut to episodes ``keep`` and without ``drop_features`` (lerobot's dataset tools)."""
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.dataset_tools import delete_episodes, remove_feature

    dataset = LeRobotDataset(f"local/{root.name}", root=root)
    total = dataset.meta.total_episodes
    if len(keep) < total:
        target = work / f"{label}_episodes"
        dataset = delete_episodes(
            dataset, [i for i in range(total) if i not in set(keep)], output_dir=target, repo_id=f"local/{label}"
        )
    if drop_features:
        target = work / f"{label}_features"
        dataset = remove_feature(dataset, drop_features, output_dir=target, repo_id=f"local/{label}")
    return Path(dataset.root)


def mix(config: MixConfig) -> MixSummary:
    """Build the mix ``config`` describes.

    Raises:
        MixError: An input is not a LeRobot dataset, the two differ in fps, robot type or the shape of
            a shared feature, nothing is selected, or ``out`` exists (without ``overwrite``).
    """
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.aggregate import aggregate_datasets

    out = Path(config.out).resolve()
    if out.exists() and not config.overwrite:
        raise MixError(f"{out} exists; choose another folder or overwrite it")
    synthetic_root = Path(config.synthetic).resolve()
    real_root = Path(config.real).resolve() if config.real is not None else None
    synthetic_meta = _meta(synthetic_root)
    real_meta = _meta(real_root) if real_root is not None else None

    real_keep: list[int] = []
    if real_meta is not None:
        count = real_meta.total_episodes
        if config.real_episodes is not None:
            count = min(count, config.real_episodes)
        real_keep = list(range(count))
        for what, a, b in (("fps", real_meta.fps, synthetic_meta.fps), ("robot", real_meta.robot_type,
                                                                      synthetic_meta.robot_type)):  # fmt: skip
            if a != b:
                raise MixError(f"cannot mix {real_root} ({what} {a}) with {synthetic_root} ({what} {b})")
        bad = _feature_mismatch(real_meta.features, synthetic_meta.features)
        if bad:
            raise MixError(f"cannot mix {real_root} with {synthetic_root}: features differ: {'; '.join(bad)}")
    limit = None
    if config.ratio is not None:
        if config.ratio < 0:
            raise MixError(f"ratio must be >= 0, got {config.ratio}")
        limit = round(config.ratio * len(real_keep)) if real_meta is not None else None
    synthetic_tasks = _tasks_of(synthetic_meta)
    synthetic_keep = select_synthetic(synthetic_tasks, limit, config.per_task, config.seed)
    if not synthetic_keep and not real_keep:
        raise MixError(f"nothing selected from {synthetic_root} (ratio {config.ratio}, per task {config.per_task})")

    staging = out.with_name(out.name + ".rebot-mixing")
    shutil.rmtree(staging, ignore_errors=True)
    work = staging / "work"
    work.mkdir(parents=True)
    try:
        parts: list[tuple[str, Path, Path, list[int]]] = []
        if real_meta is not None and real_keep:
            only_real = sorted(set(real_meta.features) - set(synthetic_meta.features))
            if only_real:
                logger.warning("features only the real dataset has are left out of the mix: %s", only_real)
            parts.append(("real", real_root, _prepare(real_root, real_keep, only_real, work, "real"), real_keep))
        if synthetic_keep:
            only_syn = sorted(set(synthetic_meta.features) - set(real_meta.features)) if real_meta is not None else []
            if only_syn:
                logger.warning("features only the synthetic dataset has are left out of the mix: %s", only_syn)
            prepared = _prepare(synthetic_root, synthetic_keep, only_syn, work, "synthetic")
            parts.append(("synthetic", synthetic_root, prepared, synthetic_keep))
        assembled = staging / "assembled"
        repo_id = f"local/{out.name}"
        aggregate_datasets(
            repo_ids=[f"local/{label}" for label, *_ in parts],
            aggr_repo_id=repo_id,
            roots=[prepared for _, _, prepared, _ in parts],
            aggr_root=assembled,
        )
        _write_provenance(assembled, parts)
        summary = MixSummary(
            out=out,
            real=len(real_keep),
            synthetic=len(synthetic_keep),
            synthetic_per_task=dict(sorted(Counter(synthetic_tasks[i] for i in synthetic_keep).items())),
        )
        record = {**asdict(config), **asdict(summary)}
        (assembled / MIX_FILE).write_text(json.dumps(record, indent=2, default=str) + "\n")
        check = LeRobotDataset(repo_id, root=assembled)
        if check.meta.total_episodes != len(real_keep) + len(synthetic_keep):
            raise MixError(
                f"the mix holds {check.meta.total_episodes} episodes, expected {summary.real + summary.synthetic}"
            )
        if out.exists():
            shutil.rmtree(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(assembled), str(out))
    except ValueError as exc:  # lerobot's aggregate / dataset tools raise ValueError on bad input
        if isinstance(exc, MixError):
            raise
        raise MixError(f"lerobot could not mix {real_root} and {synthetic_root}: {exc}") from exc
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return summary


def _write_provenance(root: Path, parts: Sequence[tuple[str, Path, Path, list[int]]]) -> None:
    """One provenance line per episode of the mix, in episode order (real, then synthetic)."""
    lines = []
    for origin, source_root, _, keep in parts:
        records = {int(r.get("episode_index", i)): r for i, r in enumerate(read_provenance(source_root))}
        for source_index in keep:
            kept = dict(records.get(source_index, {}))
            kept.pop("episode_index", None)
            kept["origin"] = origin
            kept["mix_source"] = {"dataset": str(source_root), "episode_index": source_index}
            lines.append(kept)
    with (root / PROVENANCE_FILE).open("w") as stream:
        for index, record in enumerate(lines):
            stream.write(json.dumps({"episode_index": index, **record}, default=str) + "\n")
