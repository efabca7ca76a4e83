"""The focal length against the camera's distance: a scan along the one direction silhouettes barely see.

A camera twice as far with twice the focal length sees the workspace at the same size; only
perspective (near parts larger than far ones) tells them apart. The silhouette loss is therefore a
long, curved valley along this "dolly zoom", and Nelder-Mead, started off its floor, stops wherever the
valley bends: on the basin benchmark's scenes the fit ended 2.6-7.3 cm off with the focal 4-13% off at
IoU 0.92-0.96, where the runs that ended within 1 cm scored 0.98. :func:`focal_scan` walks the valley
explicitly: for each focal factor the camera is moved along its optical axis until the workspace centre
is that factor deeper, its pose refitted briefly with the focal held, and the best is kept.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rebot_lerobot.calibrate.loss import SilhouetteLoss, refine_camera, simplex_steps
from rebot_lerobot.calibrate.pnp import POSE, dolly_zoom


def focal_scan(
    loss: SilhouetteLoss,
    x: np.ndarray,
    target: np.ndarray,
    factors: Sequence[float],
    evals: int,
    orbit: bool = True,
) -> tuple[np.ndarray, float, dict[float, float]]:
    """The best camera along the dolly-zoom valley through ``x``.

    Args:
        loss: The silhouette loss to minimise (its ``model`` parametrises ``x``).
        x: Current parameters (8,).
        target: The workspace centre (3,), metres.
        factors: Focal factors tried (1.0 is ``x`` itself, refitted like the others).
        evals: Nelder-Mead evaluations of the pose refit per factor.
        orbit: Refit the pose in orbit coordinates about ``target``
            (:func:`~rebot_lerobot.calibrate.pnp.orbit_basis`), else in the plain parameters.

    Returns:
        The best parameters (``x`` itself, the same object, when no factor beats it), their loss, and
        the loss per factor.
    """
    scores: dict[float, float] = {}
    best_x, best_value = x, loss(x)
    for factor in factors:
        start = dolly_zoom(loss.model, x, target, float(factor))
        fitted, value = refine_camera(
            loss, start, POSE, simplex_steps(loss.model, target, POSE, 0.3), evals, target=target if orbit else None
        )
        scores[float(factor)] = value
        if value < best_value:
            best_x, best_value = fitted, value
    return best_x, best_value, scores
