"""A static HTML report of a synthesis run, so a user can look before training.

For each source episode: original | background | synthetic frames at key moments (start, grasp,
carry, release, end) for every variant, an animated GIF of the synthetic video, and the validation
curve (object-to-gripper distance over the episode, with the grasp window and the threshold).
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rebot_lerobot.episode import Episode

STRIP_HEIGHT_PX = 160


def _key_frames(length: int, t_grasp: int | None, t_release: int | None) -> list[int]:
    frames = [0]
    if t_grasp is not None:
        frames.append(t_grasp)
        if t_release is not None:
            frames += [(t_grasp + t_release) // 2, min(t_release, length - 1)]
    frames.append(length - 1)
    return sorted(set(frames))


def _thumb(image: np.ndarray, height: int = STRIP_HEIGHT_PX) -> np.ndarray:
    width = round(image.shape[1] * height / image.shape[0])
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)


def _label(image: np.ndarray, text: str) -> np.ndarray:
    out = image.copy()
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def _save_png(path: Path, rgb: np.ndarray) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return path.name


def distance_plot(
    distance_m: np.ndarray, t_grasp: int | None, t_release: int | None, threshold_m: float, width: int = 480,
    num_frames: int | None = None,
) -> np.ndarray:  # fmt: skip
    """``(200, width, 3)`` RGB plot of the object-to-gripper distance (cm) per frame, over ``num_frames`` frames
    (default the curve's length; a rejected replay's curve ends where it stopped)."""
    height, margin = 200, 30
    image = np.full((height, width, 3), 255, dtype=np.uint8)
    values = np.nan_to_num(np.asarray(distance_m, dtype=np.float64) * 100.0, nan=0.0)
    top = max(float(values.max()), threshold_m * 100 * 1.5, 1.0)
    count = max(max(len(values), num_frames or 0) - 1, 1)

    def x(t: float) -> int:
        return int(margin + (width - 2 * margin) * t / count)

    def y(v: float) -> int:
        return int(height - margin - (height - 2 * margin) * min(v, top) / top)

    if t_grasp is not None and t_release is not None:
        cv2.rectangle(image, (x(t_grasp), margin), (x(t_release), height - margin), (225, 240, 255), -1)
    cv2.line(image, (margin, y(threshold_m * 100)), (width - margin, y(threshold_m * 100)), (220, 60, 60), 1)
    points = np.array([[x(t), y(v)] for t, v in enumerate(values)], dtype=np.int32)
    cv2.polylines(image, [points], False, (30, 30, 30), 2, cv2.LINE_AA)
    cv2.rectangle(image, (margin, margin), (width - margin, height - margin), (0, 0, 0), 1)
    cv2.putText(image, f"distance (cm), max {top:.0f}", (margin, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    cv2.putText(image, "frame", (width - margin - 40, height - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    return image


def _save_gif(path: Path, frames: list[np.ndarray], fps: float) -> str | None:
    try:
        from PIL import Image
    except ImportError:  # Pillow comes with torchvision; without it the report has no animation
        return None
    images = [Image.fromarray(_thumb(f, 200)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path.name


def save_variant_assets(
    report_dir: Path,
    episode: Episode,
    real: dict[str, np.ndarray],
    backgrounds: dict[str, np.ndarray],
    synthetic: Episode | None,
    result: Any,
    variant: Any,
) -> dict[str, str]:
    """Write the PNG/GIF assets of one variant; returns their file names (relative to ``report_dir``)."""
    assets_dir = report_dir / "assets"
    stem = f"{episode.episode_id.replace('/', '_')}_v{variant.index}"
    validation = result.validation
    t_grasp, t_release = result.plan.events.t_grasp, result.plan.events.t_release
    assets: dict[str, str] = {}
    threshold = 0.05
    if validation is not None:
        curve = distance_plot(validation.distance_m, t_grasp, t_release, threshold, num_frames=episode.length)
        assets["curve"] = "assets/" + _save_png(assets_dir / f"{stem}_curve.png", curve)
    camera = next(iter(real))
    frames = _key_frames(episode.length, t_grasp, t_release)
    rows = [
        np.hstack([_label(_thumb(real[camera][t]), f"real t={t}") for t in frames]),
        np.hstack([_label(_thumb(backgrounds[camera][t]), "background") for t in frames]),
    ]
    if synthetic is not None:
        synthetic_frames = synthetic.cameras[camera]
        rows.append(np.hstack([_label(_thumb(synthetic_frames[t]), variant.object) for t in frames]))
        gif = _save_gif(assets_dir / f"{stem}.gif", list(synthetic_frames), episode.fps)
        if gif:
            assets["gif"] = "assets/" + gif
    assets["strip"] = "assets/" + _save_png(assets_dir / f"{stem}_strip.png", np.vstack(rows))
    return assets


def write_report(report_dir: Path, config: Any, summary: Any) -> Path:
    """Write ``report_dir/index.html`` (and ``summary.json``) for a finished run."""
    report_dir.mkdir(parents=True, exist_ok=True)
    (report_dir / "summary.json").write_text(json.dumps(summary.to_json(), indent=2))
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>rebot-lerobot report</title>",
        "<style>body{font-family:sans-serif;margin:2em;max-width:1400px} img{max-width:100%} "
        ".rej{color:#a33} .acc{color:#282} td{padding:4px 8px;vertical-align:top}</style></head><body>",
        "<h1>rebot-lerobot synthesis report</h1>",
        f"<p>{html.escape(summary.line())}</p>",
        f"<p>source <code>{html.escape(str(config.source))}</code>, objects "
        f"<code>{html.escape(', '.join(config.objects))}</code>, "
        f"per episode {config.per_episode}, seed {config.seed}</p>",
    ]
    for outcome in summary.outcomes:
        parts.append(f"<h2>{html.escape(outcome.episode_id)}</h2>")
        report = outcome.report or {}
        if report.get("instruction") is not None:
            parts.append(f"<p>instruction: <i>{html.escape(str(report['instruction']))}</i></p>")
        if outcome.skipped:
            parts.append(f"<p>{html.escape(outcome.skipped)}</p>")
        if not report.get("variants"):
            reasons = ", ".join(f"{r}: {n}" for r, n in outcome.rejected.items())
            parts.append(f"<p class='rej'>no replay: {html.escape(reasons)}</p>")
            if report.get("reason"):
                parts.append(f"<p class='rej'>{html.escape(str(report['reason']))}</p>")
        for entry in report.get("variants", []):
            validation = entry.get("validation") or {}
            status = "acc" if entry.get("accepted") else "rej"
            new_task = (entry.get("instruction") or {}).get("text", "")
            parts.append(
                f"<h3 class='{status}'>variant {entry['variant']}: {html.escape(str(entry['object']))}"
                f" - {html.escape(str(validation.get('reason', '')))}</h3>"
                f"<p>new task: <i>{html.escape(new_task)}</i></p>"
            )
            assets = entry.get("assets", {})
            cells = [f"<td><img src='{assets[k]}'></td>" for k in ("strip",) if k in assets]
            side = [f"<img src='{assets[k]}'><br>" for k in ("gif", "curve") if k in assets]
            parts.append(f"<table><tr>{''.join(cells)}<td>{''.join(side)}</td></tr></table>")
    parts.append("</body></html>")
    index = report_dir / "index.html"
    index.write_text("\n".join(parts))
    return index
