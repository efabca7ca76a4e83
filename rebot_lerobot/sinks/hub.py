"""Hugging Face Hub upload of a finished local LeRobot dataset.

The dataset is one that :class:`~rebot_lerobot.sinks.lerobot.LeRobotSink` wrote; the upload goes
through lerobot's own ``push_to_hub`` and never touches the local copy.
"""

from __future__ import annotations

from pathlib import Path

from rebot_lerobot.errors import PushError

__all__ = ["push_and_report", "push_dataset"]


def push_dataset(root: str | Path, repo_id: str, private: bool = False) -> str:
    """Upload a finished local dataset to the Hugging Face Hub through lerobot's ``push_to_hub``.

    Args:
        root: Local dataset folder.
        repo_id: Target ``"<user>/<name>"`` on the Hub.
        private: Create the repository as private.

    Returns:
        The dataset's Hub URL.

    Raises:
        PushError: Offline (``HF_HUB_OFFLINE=1``), not logged in, or the upload failed. The local
            dataset is left untouched.
    """
    from huggingface_hub import constants
    from lerobot.datasets import LeRobotDataset

    root = Path(root)
    keep = f"The local dataset is kept at {root}; upload it later with `hf upload {repo_id} {root} --repo-type dataset`"
    if constants.HF_HUB_OFFLINE:
        raise PushError(f"cannot push to the Hub: HF_HUB_OFFLINE is set. {keep} when online.")
    if repo_id.startswith("local/"):
        raise PushError(f"repo id {repo_id!r} is local-only; pass --repo-id <user>/<name>. {keep}.")
    try:
        dataset = LeRobotDataset(repo_id, root=root)
        dataset.push_to_hub(private=private)
    except Exception as exc:  # network, auth, quota: all reported the same way
        raise PushError(f"push to {repo_id!r} failed: {exc}. {keep} to retry.") from exc
    return f"https://huggingface.co/datasets/{repo_id}"


def push_and_report(root: str | Path, repo_id: str | None, private: bool = False) -> int:
    """CLI helper: push ``root`` and print the outcome; 0 on success, 3 when the push failed."""
    import sys

    root = Path(root)
    try:
        url = push_dataset(root, repo_id or f"local/{root.name}", private=private)
    except PushError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    print(f"pushed to {url}")
    return 0
