"""Camera-to-base calibration by least-squares rigid fitting of point pairs (section 4.5, ref. [40])."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest

from taskqp.exceptions import InvalidInputError, ShapeError, TaskqpError
from taskqp.perception import MIN_PAIRS, as_rotation_translation, fit_rigid_transform, look_at, transform_points

CAMERA = look_at([1.4, 0.3, 1.0], [0.5, 0.0, 0.6])  # a depth camera about 1 m from the calibration volume
CORNERS = np.array(list(itertools.product([0.1, 0.9], [-0.4, 0.4], [0.2, 1.0])))  # m, base frame


def camera_view(base_points: np.ndarray, T: pin.SE3 = CAMERA) -> np.ndarray:
    """The base-frame points as the camera sees them (camera frame, m)."""
    return (base_points - T.translation) @ T.rotation


def rotation_error_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(pin.log3(A @ B.T))))


def test_exact_pairs_give_the_transform_and_zero_residual() -> None:
    T, rms = fit_rigid_transform(camera_view(CORNERS[:5]), CORNERS[:5])
    assert isinstance(T, pin.SE3)
    np.testing.assert_allclose(T.rotation, CAMERA.rotation, atol=1e-10)
    np.testing.assert_allclose(T.translation, CAMERA.translation, atol=1e-10)
    assert rms < 1e-12
    np.testing.assert_allclose(T.act(np.zeros(3)), CAMERA.translation, atol=1e-10)  # camera origin → base


@pytest.mark.parametrize("seed", range(20))
def test_noisy_pairs_recover_the_transform(seed: int) -> None:
    """12 pairs, 2 mm noise: rotation within 0.5°, translation (camera origin, ~1 m away) within 5 mm."""
    rng = np.random.default_rng(seed)
    base = np.vstack([CORNERS, rng.uniform([0.1, -0.4, 0.2], [0.9, 0.4, 1.0], (4, 3))])
    camera = camera_view(base) + rng.normal(0.0, 0.002, base.shape)
    T, rms = fit_rigid_transform(camera, base)
    assert rotation_error_deg(T.rotation, CAMERA.rotation) <= 0.5
    assert np.linalg.norm(T.translation - CAMERA.translation) <= 0.005
    assert 0.0005 < rms < 0.005, "the residual measures the 2 mm noise"
    assert np.linalg.det(T.rotation) == pytest.approx(1.0)


def test_four_pairs_are_enough() -> None:
    base = np.array([[0.5, 0.0, 0.4], [0.45, 0.3, 0.65], [0.3, -0.35, 0.5], [0.6, -0.15, 0.8]])
    T, rms = fit_rigid_transform(camera_view(base), base)
    assert rotation_error_deg(T.rotation, CAMERA.rotation) < 1e-8
    assert rms < 1e-12


def test_coplanar_points_give_a_proper_rotation() -> None:
    """Points on a plane: the plain SVD solution may be a reflection; the det correction keeps det R = +1."""
    rng = np.random.default_rng(3)
    base = np.column_stack([rng.uniform(0, 1, 6), rng.uniform(-0.5, 0.5, 6), np.full(6, 0.7)])
    camera = camera_view(base) + rng.normal(0.0, 0.001, base.shape)
    T, _ = fit_rigid_transform(camera, base)
    assert np.linalg.det(T.rotation) == pytest.approx(1.0)
    assert rotation_error_deg(T.rotation, CAMERA.rotation) < 0.5


def test_mirrored_points_still_give_a_rotation_not_a_reflection() -> None:
    base = CORNERS + 0.01 * np.arange(8)[:, None]
    mirrored = base * np.array([-1.0, 1.0, 1.0])  # no rotation maps these: the best one is returned
    T, rms = fit_rigid_transform(mirrored, base)
    R = T.rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert rms > 0.1


def test_transform_points_accepts_se3_matrix_and_pair() -> None:
    p = np.array([[0.1, 0.2, 0.3], [1.0, -1.0, 0.5]])
    expected = np.array([CAMERA.act(x) for x in p])
    for form in (CAMERA, CAMERA.homogeneous, (CAMERA.rotation, CAMERA.translation)):
        np.testing.assert_allclose(transform_points(form, p), expected, atol=1e-12)
    with pytest.raises(InvalidInputError, match="proper rotation"):
        as_rotation_translation((np.diag([1.0, 1.0, -1.0]), np.zeros(3)))


# -- degenerate input -------------------------------------------------------------------------------------
def test_fewer_than_four_pairs_rejected() -> None:
    with pytest.raises(InvalidInputError, match=f"at least {MIN_PAIRS}"):
        fit_rigid_transform(camera_view(CORNERS[:3]), CORNERS[:3])


def test_collinear_points_rejected() -> None:
    line = np.array([[0.0, 0.0, 0.0], [0.1, 0.1, 0.1], [0.2, 0.2, 0.2], [0.5, 0.5, 0.5], [0.9, 0.9, 0.9]])
    with pytest.raises(InvalidInputError, match="collinear"):
        fit_rigid_transform(camera_view(line), line)
    almost = line + np.array([0.0, 1e-5, 0.0]) * np.arange(5)[:, None] ** 2  # 10 µm off the line
    with pytest.raises(InvalidInputError, match="non-collinear"):
        fit_rigid_transform(camera_view(almost), almost)


def test_coincident_points_rejected() -> None:
    same = np.array([[0.3, 0.2, 0.1]] * 3 + [[0.5, 0.5, 0.5]])  # 3 copies of one point + 1: only 2 distinct
    with pytest.raises(InvalidInputError, match="collinear or coincident"):
        fit_rigid_transform(camera_view(same), same)


def test_nan_rejected_with_the_row() -> None:
    camera = camera_view(CORNERS)
    camera[2, 1] = np.nan
    with pytest.raises(InvalidInputError, match=r"rows \[2\]"):
        fit_rigid_transform(camera, CORNERS)
    with pytest.raises(InvalidInputError, match="NaN"):
        fit_rigid_transform(camera_view(CORNERS), np.where(CORNERS > 0.8, np.inf, CORNERS))


@pytest.mark.parametrize(("camera", "base"), [
    (np.zeros((5, 3)), np.zeros((6, 3))),          # different number of points
    (np.zeros((5, 2)), np.zeros((5, 2))),          # 2-D points
    (np.zeros(15), np.zeros(15)),                  # flat arrays
    (np.zeros((5, 3, 1)), np.zeros((5, 3, 1))),
])
def test_mismatched_shapes_rejected(camera: np.ndarray, base: np.ndarray) -> None:
    with pytest.raises(ShapeError):
        fit_rigid_transform(camera, base)


def test_every_rejection_is_a_taskqp_error() -> None:
    for camera, base in ((CORNERS[:2], CORNERS[:2]), ([["a", "b", "c"]] * 4, CORNERS[:4]), (CORNERS, CORNERS[:7])):
        with pytest.raises(TaskqpError):
            fit_rigid_transform(camera, base)
