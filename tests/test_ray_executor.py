"""Synthesis on a real local Ray cluster (2 CPUs): same dataset as local, and no episode lost or doubled
when a worker process dies mid-task, a task keeps failing, or the driver is killed and resumed.

One module-scoped local run (the shared Bridge sample's first 2 episodes when ``../shared`` is present,
else the project's own sample episodes) is the reference, and warms the registration and background
cache every Ray run here reuses, so each Ray run costs compositing and encoding only.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from rebot_lerobot.executor import ExecutorError, JobsFailedError, make_executor
from rebot_lerobot.pipeline import SynthConfig, episode_task, run
from rebot_lerobot.push import build_parser, config_from_args
from rebot_lerobot.ray_executor import RayExecutor
from rebot_lerobot.sinks.lerobot import SHARD_MARKER, is_lerobot_dataset, read_provenance, staging_dir_for
from rebot_lerobot.sources.lerobot import LeRobotSource
from tests.conftest import SHARED

REPO_ROOT = Path(__file__).resolve().parents[1]
PER_EPISODE = 2


# -- without a cluster ----------------------------------------------------------------------------


def test_ray_flags_reach_the_config(tmp_path: Path) -> None:
    args = build_parser().parse_args(["--source", "s", "--objects", "green_cube", "--out", str(tmp_path / "o"),
                                      "--executor", "ray", "--ray-address", "auto", "--max-retries", "1",
                                      "--staging-root", str(tmp_path / "shared")])  # fmt: skip
    config = config_from_args(args)
    assert (config.executor, config.ray_address, config.max_retries) == ("ray", "auto", 1)
    assert config.staging_root == str(tmp_path / "shared")
    with pytest.raises(Exception, match="--ray-address needs --executor ray"):
        SynthConfig(source="s", objects=["green_cube"], out="o", ray_address="auto")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--executor", "spark"])


def test_missing_ray_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError, as where it is not installed
    executor = make_executor("ray")
    with pytest.raises(ExecutorError, match=r"pip install 'rebot-lerobot\[ray\]'"):
        list(executor.map(_square, [1], _no_context))


def test_push_names_failed_episodes_and_exits_4(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from rebot_lerobot import push
    from rebot_lerobot.pipeline import RunSummary

    failed = [{"episode_index": 3, "position": 1, "reason": "RuntimeError: boom (after 3 attempts)"}]
    summary = RunSummary(out=None, episodes_read=1, synthesized=2, failed=failed, staging=tmp_path / "o.rebot-partial")
    monkeypatch.setattr(push, "run", lambda config, progress: summary)
    code = push.main(["--source", "s", "--objects", "green_cube", "--out", str(tmp_path / "o"), "--executor", "ray"])
    captured = capsys.readouterr()
    assert code == 4 and "failed 1" in captured.out
    assert "failed: source episode 3: RuntimeError: boom (after 3 attempts)" in captured.err
    assert "--resume" in captured.err and "o.rebot-partial" in captured.err


# -- a real local cluster -------------------------------------------------------------------------

try:
    import ray
except ImportError:  # the tests below skip; `make setup` installs the extra
    ray = None


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """A local Ray cluster of 2 CPUs for this module; yields its address (for drivers in subprocesses)."""
    if ray is None:
        pytest.skip("Ray is not installed (pip install 'rebot-lerobot[ray]')")
    # Tasks defined in this module are sent by value: workers need not import the tests package.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()


@dataclass(frozen=True)
class Job:
    """The run every test repeats: its source, options and the local reference dataset."""

    source: Path
    fields: dict[str, object]
    cache: Path
    reference: Path

    def config(self, out: Path, **overrides: object) -> SynthConfig:
        return SynthConfig(**{**self.fields, "out": str(out), "background_cache": str(self.cache),
                              **overrides})  # type: ignore[arg-type]  # fmt: skip

    def command(self, out: Path, address: str, *extra: str) -> list[str]:
        """``python -m rebot_lerobot.push`` for the same run, on the Ray cluster at ``address``."""
        flags = [sys.executable, "-m", "rebot_lerobot.push", "--out", str(out), "--background-cache", str(self.cache),
                 "--executor", "ray", "--ray-address", address, "--no-progress", "--json"]  # fmt: skip
        for key, value in self.fields.items():
            flag = "--" + key.replace("_", "-")
            if value is True:
                flags.append(flag)
            elif value not in (None, False):
                flags += [flag, ",".join(value) if isinstance(value, list) else str(value)]
        return flags + list(extra)


@pytest.fixture(scope="module")
def job(tmp_path_factory: pytest.TempPathFactory) -> Job:
    """The local run (one process), cold: the reference dataset and a warm cache."""
    root = tmp_path_factory.mktemp("ray_job")
    fields: dict[str, object] = {"per_episode": PER_EPISODE, "vcodec": "h264"}
    if (SHARED / "data" / "bridge_v2").is_dir():
        from rebot_lerobot.convert import convert
        from rebot_lerobot.sources.samples import SamplesSource

        source = root / "bridge"
        convert(SamplesSource(SHARED / "data" / "bridge_v2", "bridge"), source, progress=False)
        # SimplerEnv's camera, unverified, so no registration (66-95 s per episode) is needed: the
        # point here is that Ray gives what local gives, not the composite's quality.
        fields |= {"objects": ["green_cube", "carrot"], "episodes": "0:2", "calibration": "preset",
                   "allow_guess_cameras": True}  # fmt: skip
    else:
        from rebot_lerobot.sample import write_sample_dataset

        source = write_sample_dataset(root / "sample", num_episodes=2)
        fields |= {"objects": ["green_cube"]}
    fields["source"] = str(source)
    reference = root / "local"
    job = Job(source, fields, root / "cache", reference)
    summary = run(job.config(reference), progress=False)
    assert summary.synthesized >= 2 and summary.failed == [], summary.line()
    return job


def dataset_rows(root: Path) -> list[tuple[object, ...]]:
    """Per episode: source episode, variant, object, task, frames, actions, mean pixel of every camera."""
    records = read_provenance(root)
    dataset = LeRobotSource(root)
    rows = []
    for index in dataset.episode_indices():
        episode, record = dataset.load(index), records[index]
        means = tuple(round(float(np.stack(list(f)).mean()), 1) for _, f in sorted(episode.cameras.items()))
        rows.append((record["source_episode_index"], record["variant"], record["object"], episode.instruction,
                     episode.length, episode.action.round(6).tobytes(), means))  # fmt: skip
    return rows


@pytest.fixture(scope="module")
def reference_rows(job: Job) -> list[tuple[object, ...]]:
    return dataset_rows(job.reference)


@pytest.mark.robot_models
@pytest.mark.slow
def test_ray_run_gives_the_local_dataset(cluster: str, job: Job, reference_rows: list, tmp_path: Path) -> None:
    out = tmp_path / "ray"
    summary = run(job.config(out, executor="ray"), progress=False)
    assert summary.failed == [] and summary.out == out
    assert summary.synthesized == len(reference_rows) and summary.episodes_read == 2
    # Same episodes, tasks, frames and actions; the order is the same too, since shards are named by
    # their position (source episode x K + variant), not by when they finished.
    assert dataset_rows(out) == reference_rows
    assert not staging_dir_for(out).exists()


def _die_once_mid_write(flag: str, task: Callable[[object, object], object], context: object, job: object) -> object:
    """Run ``task``; on the first attempt of the first job, kill this worker process while it writes a shard."""
    try:
        with open(flag, "x") as stream:  # exactly one attempt of the whole run gets to die
            stream.write(str(os.getpid()))
    except FileExistsError:
        return task(context, job)
    shards = context.sink.shards_dir  # type: ignore[attr-defined]
    mine = f".tmp-{os.getpid()}-"

    def kill_when_writing() -> None:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            if shards.is_dir() and any(mine in p.name for p in shards.iterdir()):
                time.sleep(0.3)  # well into the shard: lerobot has created it and is adding frames
                break
            time.sleep(0.02)
        os._exit(1)  # a real process death: no exception, no cleanup, no finally

    threading.Thread(target=kill_when_writing, daemon=True).start()
    return task(context, job)


@dataclass(frozen=True)
class FaultyRayExecutor(RayExecutor):
    """Ray, with every episode job run as ``fault(task, context, job)`` (fault injection on real workers).

    Attributes:
        fault: A picklable callable, e.g. ``partial(_die_once_mid_write, flag)``.
    """

    fault: Callable[..., object] | None = None

    def map(self, task, jobs, setup, local_context=None):  # type: ignore[no-untyped-def]
        if task is episode_task and self.fault is not None:
            task = partial(self.fault, task)
        return super().map(task, jobs, setup, local_context)


@pytest.mark.robot_models
@pytest.mark.slow
def test_a_worker_killed_mid_task_loses_and_doubles_nothing(
    cluster: str, job: Job, reference_rows: list, tmp_path: Path
) -> None:
    out, flag = tmp_path / "ray_killed", tmp_path / "killed.pid"
    executor = FaultyRayExecutor(fault=partial(_die_once_mid_write, str(flag)))
    summary = run(job.config(out, executor="ray"), progress=False, executor=executor)
    assert not _alive(int(flag.read_text()))  # that worker process is gone: another one redid its job
    assert summary.failed == [] and summary.out == out
    assert dataset_rows(out) == reference_rows  # every (source episode, variant) exactly once


def _fail_episode(bad_index: int, attempts: str, task: Callable, context: object, job: tuple[int, int]) -> object:
    """Run ``task``, except for source episode ``bad_index``, which raises on every attempt (counted)."""
    if job[1] == bad_index:
        with open(attempts, "a") as stream:
            stream.write("x")
        raise RuntimeError(f"injected failure of episode {bad_index}")
    return task(context, job)


@pytest.mark.robot_models
@pytest.mark.slow
def test_a_task_that_keeps_failing_is_named_and_resume_redoes_only_it(
    cluster: str, job: Job, reference_rows: list, tmp_path: Path
) -> None:
    out, attempts = tmp_path / "ray_failed", tmp_path / "attempts"
    bad = int(reference_rows[0][0])  # type: ignore[call-overload]
    executor = FaultyRayExecutor(max_retries=1, fault=partial(_fail_episode, bad, str(attempts)))
    summary = run(job.config(out, executor="ray", max_retries=1), progress=False, executor=executor)
    assert attempts.read_text() == "xx"  # the first attempt and one retry, no more
    assert [f["episode_index"] for f in summary.failed] == [bad]
    assert f"RuntimeError: injected failure of episode {bad} (after 2 attempts)" in summary.failed[0]["reason"]
    assert summary.out is None and not out.exists() and "failed 1" in summary.line()
    shards = [p for p in (staging_dir_for(out) / "shards").iterdir() if (p / SHARD_MARKER).is_file()]
    finished = [record for p in shards for record in json.loads((p / SHARD_MARKER).read_text())["episodes"]]
    good = [row for row in reference_rows if row[0] != bad]
    assert len(shards) == 1 and len(finished) == len(good)  # the other episode's shard, kept for --resume
    resumed = run(job.config(out, executor="ray", mode="resume"), progress=False)
    assert resumed.failed == [] and resumed.resumed == 1
    assert resumed.synthesized == len(reference_rows) - len(good)  # only the failed episode was redone
    assert dataset_rows(out) == reference_rows


def test_executor_failures_carry_their_reason(cluster: str) -> None:
    results, failures = [], []
    try:
        for result in RayExecutor(max_retries=0).map(_square_or_fail, [1, 2, 3], _no_context):
            results.append(result)
    except JobsFailedError as exc:
        failures = exc.failures
    assert sorted(results) == [1, 9]
    assert [(f.job, f.reason) for f in failures] == [(2, "ValueError: job 2 is bad (after 1 attempt)")]


@pytest.mark.robot_models
@pytest.mark.slow
def test_a_killed_driver_resumes_to_the_same_dataset(
    cluster: str, job: Job, reference_rows: list, tmp_path: Path
) -> None:
    out = tmp_path / "ray_driver"
    shards = staging_dir_for(out) / "shards"
    driver = subprocess.Popen(job.command(out, cluster), cwd=REPO_ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 300
    while driver.poll() is None and time.monotonic() < deadline:
        if shards.is_dir() and any((p / SHARD_MARKER).is_file() for p in shards.iterdir()):
            break
        time.sleep(0.05)
    driver.send_signal(signal.SIGKILL)  # the driver dies at once, its Ray tasks with it
    driver.wait()
    assert driver.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    assert not is_lerobot_dataset(out)
    resumed = subprocess.run(job.command(out, cluster, "--resume"), cwd=REPO_ROOT,
                             capture_output=True, text=True, timeout=600)  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    summary = json.loads(resumed.stdout.strip().splitlines()[-1])
    assert summary["synthesized"] < len(reference_rows)  # the finished shards were reused, not redone
    assert dataset_rows(out) == reference_rows


def _alive(pid: int, wait_s: float = 10.0) -> bool:
    """Whether process ``pid`` still exists after up to ``wait_s`` (a dead one may wait to be reaped)."""
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        time.sleep(0.1)
    return True


def _square(context: object, job: int) -> int:
    return job * job


def _square_or_fail(context: object, job: int) -> int:
    if job == 2:
        raise ValueError("job 2 is bad")
    return job * job


def _no_context() -> None:
    return None
