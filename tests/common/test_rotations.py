import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from common.rotations import (
    R_C_B,
    quat_conj,
    quat_from_axis_angle,
    quat_mul,
    quat_normalize,
    quat_to_rot,
    rot_to_quat,
    skew,
)

unit = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1)
vec3 = st.lists(st.floats(-10, 10), min_size=3, max_size=3).map(np.array)


@given(unit)
def test_rotation_is_orthonormal(q):
    R = quat_to_rot(quat_normalize(np.array(q)))
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)


@given(unit, unit)
def test_product_composes_rotations(p, q):
    p, q = quat_normalize(np.array(p)), quat_normalize(np.array(q))
    assert np.allclose(quat_to_rot(quat_mul(p, q)), quat_to_rot(p) @ quat_to_rot(q), atol=1e-12)


@given(unit)
def test_matrix_quaternion_round_trip(q):
    q = quat_normalize(np.array(q))
    q2 = rot_to_quat(quat_to_rot(q))
    assert np.allclose(q2, q, atol=1e-9) or np.allclose(q2, -q, atol=1e-9)
    assert q2[0] >= 0


@given(unit)
def test_conjugate_inverts(q):
    q = quat_normalize(np.array(q))
    assert np.allclose(quat_mul(q, quat_conj(q)), [1, 0, 0, 0], atol=1e-12)


@given(vec3, vec3)
def test_skew_is_cross_product(a, b):
    assert np.allclose(skew(a) @ b, np.cross(a, b))


def test_axis_angle_about_z():
    R = quat_to_rot(quat_from_axis_angle([0, 0, 1], np.pi / 2))
    assert np.allclose(R @ [1, 0, 0], [0, 1, 0])


@settings(max_examples=50)
@given(st.floats(-1.5, 1.5))
def test_gimbal_rotation_matches_paper(theta):
    R = R_C_B(theta)
    assert np.allclose(R @ R.T, np.eye(3))
    assert np.isclose(np.linalg.det(R), 1.0)
    # the optical axis z_C expressed in B
    z_C_in_B = R.T @ [0, 0, 1]
    assert np.allclose(z_C_in_B, [np.sin(theta), 0, -np.cos(theta)])


def test_gimbal_zero_looks_down():
    R = R_C_B(0.0)
    assert np.allclose(R.T @ [0, 0, 1], [0, 0, -1])  # optical axis along -z_B
    assert np.allclose(R.T @ [1, 0, 0], [0, -1, 0])  # image right is body right (-y_B)
