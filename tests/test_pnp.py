"""The local fit's camera parametrisations (the dolly zoom, orbit coordinates about the workspace), its Nelder-Mead."""

from __future__ import annotations

import numpy as np
import pytest

from rebot_lerobot.calibrate.pnp import NUM_PARAMS, CameraModel, dolly_zoom, nelder_mead, orbit_basis
from rebot_lerobot.calibrate.silhouette import project_points
from rebot_lerobot.twin.camera import camera_preset

TARGET = np.array([0.3, 0.0, 0.05])


def test_dolly_zoom_keeps_the_target_where_it_was_and_as_large() -> None:
    camera = camera_preset("simplerenv_bridge").scaled(320, 240)
    model = CameraModel(camera)
    target = np.array([0.3, 0.0, 0.05])
    near = target + np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]])
    x = dolly_zoom(model, np.zeros(NUM_PARAMS), target, 1.2)
    assert x[6] == pytest.approx(np.log(1.2))
    before, _ = project_points(near, *model.matrices(np.zeros(NUM_PARAMS)))
    after, _ = project_points(near, *model.matrices(x))
    assert after[0] == pytest.approx(before[0], abs=1e-6)
    # A centimetre beside the target spans the same pixels to first order (only perspective differs).
    np.testing.assert_allclose(after[1:] - after[0], before[1:] - before[0], rtol=0.02)
    _, depth_before = project_points(target, *model.matrices(np.zeros(NUM_PARAMS)))
    _, depth_after = project_points(target, *model.matrices(x))
    assert depth_after == pytest.approx(1.2 * depth_before)


def test_orbit_coordinates_move_the_camera_as_named() -> None:
    model = CameraModel(camera_preset("simplerenv_bridge").scaled(320, 240))
    x = np.zeros(NUM_PARAMS)
    x[0], x[4] = 0.05, 0.02  # away from the base camera: the basis is derived where the fit is
    basis = orbit_basis(model, x, TARGET)
    step = 0.01  # radians, metres of arc, metres, log focal, log aspect

    def target_px_and_depth(params: np.ndarray) -> tuple[np.ndarray, float]:
        uv, depth = project_points(TARGET, *model.matrices(params))
        return uv, float(depth)

    uv0, depth0 = target_px_and_depth(x)
    moved = [target_px_and_depth(x + basis[:, j] * step) for j in range(8)]
    centre0 = model.calibration(x).T_world_from_camera[:3, 3]
    # Panning and tilting move the target across the image; rolling about the axis barely does.
    assert np.linalg.norm(moved[0][0] - uv0) > 3 and np.linalg.norm(moved[1][0] - uv0) > 3
    # An orbit keeps the target's pixel and depth (to first order) while the camera travels 1 cm.
    for j in (3, 4):
        assert np.linalg.norm(moved[j][0] - uv0) < 0.02
        assert moved[j][1] == pytest.approx(depth0, abs=5e-4)
        travelled = np.linalg.norm(model.calibration(x + basis[:, j] * step).T_world_from_camera[:3, 3] - centre0)
        assert travelled == pytest.approx(step, rel=0.01)
    # Along the axis: 1 cm closer. The dolly zoom: the pixel kept, 1% deeper.
    assert moved[5][1] == pytest.approx(depth0 - step, abs=1e-4)
    assert np.linalg.norm(moved[6][0] - uv0) < 0.02 and moved[6][1] == pytest.approx(depth0 * np.exp(step), rel=1e-3)
    assert np.linalg.matrix_rank(basis) == 8


def test_nelder_mead_ends_when_its_caller_says_stop() -> None:
    evaluations: list[float] = []

    def bowl(x: np.ndarray) -> float:
        evaluations.append(float(x @ x))
        return evaluations[-1]

    _, converged, used = nelder_mead(bowl, np.array([1.0, -2.0, 0.5]), np.full(3, 0.5), max_evals=2000)
    assert converged < 1e-3 and used == len(evaluations) and used < 2000  # ended by xtol and ftol
    evaluations.clear()
    _, value, used = nelder_mead(bowl, np.array([1.0, -2.0, 0.5]), np.full(3, 0.5), max_evals=2000,
                                 stop=lambda: len(evaluations) >= 20)  # fmt: skip
    # asked once per iteration, which takes 1, 2 or 1 + n evaluations
    assert 20 <= used == len(evaluations) <= 20 + 4 and value == min(evaluations) and value > 10 * converged
