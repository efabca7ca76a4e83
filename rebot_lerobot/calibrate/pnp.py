"""Camera parametrisation, derivative-free and least-squares optimisers, and robust PnP.

A candidate camera is a small perturbation ``x`` of a base calibration (so that every optimiser works
near zero with comparable step sizes):

* ``x[0:3]``: rotation vector (rad) applied in the camera's own axes, ``R_wc = R_wc0 Rod(x[0:3])``;
* ``x[3:6]``: displacement of the camera centre in the world (robot base) frame, metres;
* ``x[6]``: log of the focal length factor (``fx = fx0 e^x6``);
* ``x[7]``: log of the pixel aspect factor (``fy = fy0 e^(x6 + x7)``).

The principal point stays the base calibration's (the image centre unless the data says otherwise).
Two derived motions: :func:`dolly_zoom` (focal and distance together, the workspace kept in place) and
:func:`orbit_basis` (the local fit's coordinates: pan, orbit about the workspace, distance, dolly zoom).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from rebot_lerobot.camera import CameraCalibration

NUM_PARAMS = 8
POSE = np.array([True] * 6 + [False, False])
POSE_FOCAL = np.array([True] * 7 + [False])
ALL = np.ones(NUM_PARAMS, dtype=bool)


def rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) rad of a rotation matrix."""
    return cv2.Rodrigues(np.asarray(rotation, dtype=np.float64))[0].ravel()


def rotation_matrix(vector: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (3,) rad."""
    return cv2.Rodrigues(np.asarray(vector, dtype=np.float64).reshape(3, 1))[0]


@dataclass
class CameraModel:
    """Candidate cameras as perturbations of ``base`` (see the module docstring)."""

    base: CameraCalibration

    def __post_init__(self) -> None:
        self._R_wc0 = self.base.T_world_from_camera[:3, :3].copy()
        self._c0 = self.base.T_world_from_camera[:3, 3].copy()

    def matrices(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``K`` (3, 3) and ``T_camera_from_world`` (4, 4) of parameters ``x`` (8,)."""
        R_wc = self._R_wc0 @ rotation_matrix(x[0:3])
        centre = self._c0 + x[3:6]
        T = np.eye(4)
        T[:3, :3] = R_wc.T
        T[:3, 3] = -R_wc.T @ centre
        K = self.base.K.copy()
        K[0, 0] *= np.exp(x[6])
        K[1, 1] *= np.exp(x[6] + x[7])
        return K, T

    def calibration(self, x: np.ndarray) -> CameraCalibration:
        """The :class:`CameraCalibration` of parameters ``x``."""
        K, T = self.matrices(x)
        return CameraCalibration(self.base.width, self.base.height, K, np.linalg.inv(T), {})

    def params_of(self, K: np.ndarray, T_camera_from_world: np.ndarray) -> np.ndarray:
        """Parameters ``x`` (8,) of a camera with intrinsics ``K`` and pose ``T_camera_from_world``."""
        R_wc = T_camera_from_world[:3, :3].T
        x = np.zeros(NUM_PARAMS)
        x[0:3] = rotation_vector(self._R_wc0.T @ R_wc)
        x[3:6] = -R_wc @ T_camera_from_world[:3, 3] - self._c0
        x[6] = np.log(K[0, 0] / self.base.K[0, 0])
        x[7] = np.log(K[1, 1] / self.base.K[1, 1]) - x[6]
        return x

    def distance_scale(self, target: np.ndarray) -> float:
        """Distance (m) from the base camera centre to ``target`` (3,): sets translation step sizes."""
        return float(np.linalg.norm(np.asarray(target) - self._c0))


def dolly_zoom(model: CameraModel, x: np.ndarray, target: np.ndarray, factor: float) -> np.ndarray:
    """Parameters ``x`` (8,) with the focal length times ``factor`` and the camera moved back along its
    optical axis until ``target`` (3,) (metres) is ``factor`` times as deep: ``target`` keeps its pixel
    and its image scale."""
    out = x.copy()
    T_world_from_camera = model.calibration(x).T_world_from_camera
    forward = T_world_from_camera[:3, 2]
    depth = float((target - T_world_from_camera[:3, 3]) @ forward)
    out[3:6] -= forward * depth * (factor - 1.0)
    out[6] += np.log(factor)
    return out


def orbit_basis(model: CameraModel, x: np.ndarray, target: np.ndarray, delta: float = 1e-5) -> np.ndarray:
    """Directions ``(8, 8)`` in parameter space (column ``j``: d x / d u_j at ``x``) of motions that
    silhouettes tell apart, for a local fit about ``target`` (3,) (metres; the workspace centre).

    ``u``: 0-2 the camera turned about its own centre (radians, its x, y, z axes); 3-4 the camera
    moved sideways along its x / y axis *on an orbit about* ``target`` (metres of arc), turning with it
    so the target keeps its pixel; 5 moved along its optical axis (metres); 6 the log focal with the
    camera moved along its axis so the target keeps its image size (a dolly zoom); 7 the log pixel
    aspect. In the plain parameters a sideways move and a pan, or a zoom and a move closer, are
    nearly the same picture: long diagonal valleys Nelder-Mead walks slowly. Here they are axes.
    """
    calibration = model.calibration(x)
    R_wc, centre = calibration.T_world_from_camera[:3, :3], calibration.T_world_from_camera[:3, 3]
    K = calibration.K
    distance = float(np.linalg.norm(np.asarray(target) - centre))

    def params(R: np.ndarray, c: np.ndarray, K_new: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R.T, -R.T @ c
        return model.params_of(K_new, T)

    def orbit(axis_world: np.ndarray) -> np.ndarray:
        turn = rotation_matrix(axis_world * delta / distance)
        return params(turn @ R_wc, target + turn @ (centre - target), K)

    x_here = params(R_wc, centre, K)
    aspect = K.copy()
    aspect[1, 1] *= np.exp(delta)
    moved = [
        params(R_wc @ rotation_matrix(np.eye(3)[0] * delta), centre, K),
        params(R_wc @ rotation_matrix(np.eye(3)[1] * delta), centre, K),
        params(R_wc @ rotation_matrix(np.eye(3)[2] * delta), centre, K),
        orbit(-R_wc[:, 1]),  # about the camera's y axis: the camera goes along +x
        orbit(R_wc[:, 0]),  # about its x axis: the camera goes along +y
        params(R_wc, centre + R_wc[:, 2] * delta, K),
        dolly_zoom(model, x_here, target, float(np.exp(delta))),
        params(R_wc, centre, aspect),
    ]
    return np.stack([(m - x_here) / delta for m in moved], axis=1)


def nelder_mead(
    f: Callable[[np.ndarray], float],
    x0: np.ndarray,
    step: np.ndarray,
    max_evals: int = 400,
    xtol: float = 0.02,
    ftol: float = 1e-5,
    stop: Callable[[], bool] | None = None,
) -> tuple[np.ndarray, float, int]:
    """Minimise ``f`` from ``x0`` with the adaptive Nelder-Mead simplex (Gao & Han 2012 coefficients).

    Args:
        f: Objective.
        x0: Start ``(n,)``.
        step: Initial simplex edge per coordinate ``(n,)``.
        max_evals: Evaluation budget.
        xtol: Stop when the simplex is smaller than this fraction of ``step`` in every coordinate ...
        ftol: ... and its values differ by less than this.
        stop: Asked once per iteration; True ends the search (the caller's own rule, e.g. a stall).

    Returns:
        Best point, its value, evaluations used.
    """
    x0 = np.asarray(x0, dtype=np.float64)
    n = len(x0)
    step = np.broadcast_to(np.asarray(step, dtype=np.float64), (n,))
    simplex = np.vstack([x0] + [x0 + np.eye(n)[i] * step[i] for i in range(n)])
    values = np.array([f(s) for s in simplex])
    evals = n + 1
    alpha, gamma, rho, sigma = 1.0, 1.0 + 2.0 / n, 0.75 - 1.0 / (2 * n), 1.0 - 1.0 / n
    while evals < max_evals:
        order = np.argsort(values)
        simplex, values = simplex[order], values[order]
        if np.max(np.abs(simplex[1:] - simplex[0]) / step) < xtol and values[-1] - values[0] < ftol:
            break
        if stop is not None and stop():
            break
        centroid = simplex[:-1].mean(axis=0)
        reflected = centroid + alpha * (centroid - simplex[-1])
        f_reflected = f(reflected)
        evals += 1
        if f_reflected < values[0]:
            expanded = centroid + gamma * (reflected - centroid)
            f_expanded = f(expanded)
            evals += 1
            if f_expanded < f_reflected:
                simplex[-1], values[-1] = expanded, f_expanded
            else:
                simplex[-1], values[-1] = reflected, f_reflected
        elif f_reflected < values[-2]:
            simplex[-1], values[-1] = reflected, f_reflected
        else:
            outside = f_reflected < values[-1]
            contracted = centroid + rho * ((reflected if outside else simplex[-1]) - centroid)
            f_contracted = f(contracted)
            evals += 1
            if f_contracted < min(f_reflected, values[-1]):
                simplex[-1], values[-1] = contracted, f_contracted
            else:
                simplex[1:] = simplex[0] + sigma * (simplex[1:] - simplex[0])
                values[1:] = [f(s) for s in simplex[1:]]
                evals += n
    best = int(np.argmin(values))
    return simplex[best], float(values[best]), evals


def robust_least_squares(
    residual: Callable[[np.ndarray], np.ndarray],
    theta0: np.ndarray,
    scale: np.ndarray,
    huber: float = 1.0,
    iterations: int = 30,
) -> np.ndarray:
    """Levenberg-Marquardt with Huber-reweighted residuals and a numerical (central) Jacobian.

    Args:
        residual: ``theta -> r`` (already divided by their noise, so that ``huber`` is in sigmas).
        theta0: Start.
        scale: Typical magnitude of each parameter (finite-difference step is ``1e-4 * scale``).
        huber: Huber threshold on the normalised residuals.
        iterations: Outer iterations.
    """
    theta = np.asarray(theta0, dtype=np.float64).copy()
    scale = np.asarray(scale, dtype=np.float64)
    damping = 1e-3

    def cost_of(r: np.ndarray) -> float:
        a = np.abs(r)
        return float(np.sum(np.where(a <= huber, 0.5 * a * a, huber * (a - 0.5 * huber))))

    r = residual(theta)
    cost = cost_of(r)
    for _ in range(iterations):
        a = np.abs(r)
        weights = np.sqrt(np.where(a <= huber, 1.0, huber / np.maximum(a, 1e-12)))
        J = np.empty((len(r), len(theta)))
        for i in range(len(theta)):
            h = 1e-4 * scale[i]
            e = np.zeros_like(theta)
            e[i] = h
            J[:, i] = (residual(theta + e) - residual(theta - e)) / (2 * h)
        Jw, rw = J * weights[:, None], r * weights
        A, g = Jw.T @ Jw, Jw.T @ rw
        improved = False
        for _ in range(8):
            try:
                delta = -np.linalg.solve(A + damping * np.diag(np.diag(A) + 1e-12), g)
            except np.linalg.LinAlgError:
                damping *= 10
                continue
            candidate = theta + delta
            r_new = residual(candidate)
            cost_new = cost_of(r_new)
            if np.isfinite(cost_new) and cost_new < cost:
                theta, r, improved = candidate, r_new, cost - cost_new > 1e-9 * max(cost, 1.0)
                cost = cost_new
                damping = max(damping / 3, 1e-7)
                break
            damping *= 10
        if not improved:
            break
    return theta


@dataclass
class PointFit:
    """Result of fitting a camera to 2D-3D correspondences of the gripper tip.

    Attributes:
        x: Camera parameters (see :class:`CameraModel`).
        offset_m: ``(3,)`` correction of the tip's model point, in the end-effector frame, metres.
        residuals_px: ``(T,)`` reprojection error per frame, NaN where the tip was not tracked.
        inliers: ``(T,)`` frames used by the final fit.
    """

    x: np.ndarray
    offset_m: np.ndarray
    residuals_px: np.ndarray
    inliers: np.ndarray

    @property
    def median_px(self) -> float:
        values = self.residuals_px[np.isfinite(self.residuals_px)]
        return float(np.median(values)) if len(values) else float("nan")


def tip_points(ee: np.ndarray, ee_rotation: np.ndarray, tip_m: np.ndarray) -> np.ndarray:
    """World points ``(T, 3)`` of a point ``tip_m`` (3,) fixed in the end-effector frame."""
    return ee + np.einsum("tij,j->ti", ee_rotation, tip_m)


def reprojection_residuals(
    model: CameraModel, x: np.ndarray, points: np.ndarray, uv: np.ndarray, valid: np.ndarray
) -> np.ndarray:
    """``(T,)`` pixel distance between projected ``points`` and ``uv``; NaN where not valid."""
    K, T = model.matrices(x)
    camera = points @ T[:3, :3].T + T[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        projected = (camera @ K.T)[:, :2] / camera[:, 2:3]
    error = np.linalg.norm(projected - uv, axis=1)
    error[~valid | (camera[:, 2] <= 0)] = np.nan
    return error


def fit_camera_to_tip(
    model: CameraModel,
    x0: np.ndarray,
    ee: np.ndarray,
    ee_rotation: np.ndarray,
    tip_m: np.ndarray,
    uv: np.ndarray,
    valid: np.ndarray,
    free: np.ndarray = POSE_FOCAL,
    fit_offset: bool = True,
    offset_sigma_m: float = 0.01,
    noise_px: float = 2.0,
    inlier_px: float = 12.0,
    ransac: bool = True,
    prior_sigma: np.ndarray | None = None,
) -> PointFit:
    """Fit camera parameters (and the tip offset) to tracked tips: RANSAC PnP, then robust LM.

    Args:
        model: Camera parametrisation.
        x0: Start parameters (8,).
        ee: ``(T, 3)`` end-effector positions (world, metres), at the video frames' times.
        ee_rotation: ``(T, 3, 3)`` end-effector rotations.
        tip_m: ``(3,)`` model tip point in the end-effector frame.
        uv: ``(T, 2)`` tracked tips (pixels).
        valid: ``(T,)`` which tracked tips to use.
        free: Which camera parameters are fitted.
        fit_offset: Also fit a correction of ``tip_m`` (regularised by ``offset_sigma_m``).
        offset_sigma_m: Prior standard deviation of that correction.
        noise_px: Expected tracking noise (normalises the residuals; Huber at 2 sigmas).
        inlier_px: RANSAC inlier threshold and final inlier threshold.
        ransac: Start from a RANSAC PnP on the correspondences; keep ``x0`` when it explains fewer points.
        prior_sigma: Optional ``(8,)`` prior standard deviations pulling ``x`` towards ``x0``.

    Returns:
        The fit, with per-frame residuals.
    """
    valid = np.asarray(valid, dtype=bool) & np.isfinite(uv).all(axis=1)
    x_start = np.asarray(x0, dtype=np.float64).copy()
    points = tip_points(ee, ee_rotation, tip_m)
    inliers = valid.copy()
    if ransac and valid.sum() >= 6:
        K, _ = model.matrices(x_start)
        ok, rvec, tvec, found = cv2.solvePnPRansac(
            points[valid].astype(np.float64),
            uv[valid].astype(np.float64),
            K,
            None,
            iterationsCount=300,
            reprojectionError=float(inlier_px),
            confidence=0.999,
            flags=cv2.SOLVEPNP_EPNP,
        )
        start_errors = reprojection_residuals(model, x_start, points, uv, valid)
        start_inliers = int(np.sum(start_errors[valid] < inlier_px))
        if ok and found is not None and len(found) > start_inliers:
            T = np.eye(4)
            T[:3, :3] = rotation_matrix(rvec.ravel())
            T[:3, 3] = tvec.ravel()
            candidate = model.params_of(K, T)
            candidate[~free] = x_start[~free]
            x_start = candidate
    free_index = np.flatnonzero(free)
    n_offset = 3 if fit_offset else 0
    scales = np.array([0.02, 0.02, 0.02, 0.02, 0.02, 0.02, 0.05, 0.02])

    def unpack(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = x_start.copy()
        x[free_index] = theta[: len(free_index)]
        offset = theta[len(free_index) :] if n_offset else np.zeros(3)
        return x, offset

    def residual_fn(use: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        def residual(theta: np.ndarray) -> np.ndarray:
            x, offset = unpack(theta)
            K, T = model.matrices(x)
            pts = tip_points(ee[use], ee_rotation[use], tip_m + offset)
            camera = pts @ T[:3, :3].T + T[:3, 3]
            z = np.maximum(camera[:, 2:3], 1e-3)
            projected = (camera @ K.T)[:, :2] / z
            parts = [((projected - uv[use]) / noise_px).ravel()]
            if n_offset:
                parts.append(offset / offset_sigma_m)
            if prior_sigma is not None:
                parts.append((x[free_index] - np.asarray(x0)[free_index]) / prior_sigma[free_index])
            return np.concatenate(parts)

        return residual

    theta = np.concatenate([x_start[free_index], np.zeros(n_offset)])
    scale = np.concatenate([scales[free_index], np.full(n_offset, offset_sigma_m)])
    for _ in range(3):
        if inliers.sum() < 4:
            break
        theta = robust_least_squares(residual_fn(inliers), theta, scale, huber=2.0)
        x, offset = unpack(theta)
        errors = reprojection_residuals(model, x, tip_points(ee, ee_rotation, tip_m + offset), uv, valid)
        new_inliers = valid & (errors < inlier_px)
        if np.array_equal(new_inliers, inliers):
            break
        inliers = new_inliers
    x, offset = unpack(theta)
    errors = reprojection_residuals(model, x, tip_points(ee, ee_rotation, tip_m + offset), uv, valid)
    return PointFit(x, offset, errors, inliers)
