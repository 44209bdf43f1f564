"""Quaternion / Euler helpers against scipy's Rotation (the one (x, y, z, w) conversion)."""

import numpy as np
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from hitl_bridge.core.rotations import (
    euler_rate_matrix,
    euler_to_quat,
    q_wxyz_from_scipy_xyzw,
    q_wxyz_to_scipy_xyzw,
    quat_multiply,
    quat_normalize,
    quat_to_euler,
    quat_to_rotmat,
)

RNG = np.random.default_rng(1)
EULERS = np.column_stack([RNG.uniform(-np.pi, np.pi, 50), RNG.uniform(-1.5, 1.5, 50),
                          RNG.uniform(-np.pi, np.pi, 50)])


def test_euler_quat_matrix_match_scipy_zyx() -> None:
    for phi, theta, psi in EULERS:
        q = euler_to_quat(phi, theta, psi)
        ref = Rotation.from_euler("ZYX", [psi, theta, phi])  # intrinsic yaw, pitch, roll
        # 1e-12: a handful of float64 operations on unit-magnitude numbers
        assert_allclose(quat_to_rotmat(q), ref.as_matrix(), atol=1e-12)
        q_ref = q_wxyz_from_scipy_xyzw(ref.as_quat())
        assert_allclose(abs(np.dot(q, q_ref)), 1.0, atol=1e-12)
        assert_allclose(quat_to_euler(q), [phi, theta, psi], atol=1e-9)


def test_product_composes_rotations_and_scipy_order_round_trips() -> None:
    a = euler_to_quat(0.3, -0.2, 1.0)
    b = euler_to_quat(-1.1, 0.4, -2.0)
    ab = quat_multiply(a, b)
    assert_allclose(quat_to_rotmat(ab), quat_to_rotmat(a) @ quat_to_rotmat(b), atol=1e-12)
    assert_allclose(q_wxyz_from_scipy_xyzw(q_wxyz_to_scipy_xyzw(ab)), ab, atol=0)
    n = quat_normalize(-3.0 * ab)
    assert_allclose(np.linalg.norm(n), 1.0, atol=1e-15)
    assert n[0] >= 0.0


def test_euler_rate_matrix_matches_finite_difference() -> None:
    # Theta_dot = R2 omega: rotate by omega*h in the body and difference the Euler angles.
    eul = np.array([0.4, -0.3, 2.0])
    omega = np.array([0.2, -0.5, 0.7])
    h = 1e-6
    q = euler_to_quat(*eul)
    dq = np.concatenate(([1.0], 0.5 * omega * h))
    q2 = quat_normalize(quat_multiply(q, dq))
    rate = (quat_to_euler(q2) - eul) / h
    # 1e-5: first-order finite difference with h = 1e-6
    assert_allclose(euler_rate_matrix(eul) @ omega, rate, atol=1e-5)
