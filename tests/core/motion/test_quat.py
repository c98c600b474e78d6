# SPDX-License-Identifier: GPL-3.0-or-later
import numpy as np
import pytest

from machinedancing.core.motion import quat


def random_quats(n, seed=0):
    rng = np.random.default_rng(seed)
    return quat.normalize(rng.normal(size=(n, 4)))


def test_multiply_matches_matrix_product():
    a, b = random_quats(50, 1), random_quats(50, 2)
    lhs = quat.to_matrix(quat.multiply(a, b))
    rhs = quat.to_matrix(a) @ quat.to_matrix(b)
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)


def test_rotate_matches_matrix():
    q = random_quats(40, 3)
    v = np.random.default_rng(4).normal(size=(40, 3))
    np.testing.assert_allclose(quat.rotate(q, v), np.einsum("nij,nj->ni", quat.to_matrix(q), v), atol=1e-12)


def test_axis_angle_quarter_turn_about_z():
    q = quat.from_axis_angle(np.array([0.0, 0.0, 2.0]), np.pi / 2)
    np.testing.assert_allclose(quat.rotate(q, np.array([1.0, 0.0, 0.0])), [0.0, 1.0, 0.0], atol=1e-12)
    axis, ang = quat.to_axis_angle(q)
    np.testing.assert_allclose(axis, [0, 0, 1], atol=1e-12)
    assert ang == pytest.approx(np.pi / 2)


def test_from_matrix_roundtrip_all_branches():
    q = random_quats(500, 5)
    q = quat.align_to(q, np.array([0, 0, 0, 1.0]))
    # include near-180-degree rotations (w ~ 0) that exercise the diagonal branches
    q[:3] = quat.from_axis_angle(np.eye(3), np.full(3, np.pi - 1e-3))
    back = quat.from_matrix(quat.to_matrix(q))
    assert np.all(np.abs(np.sum(back * q, axis=-1)) > 1 - 1e-9)


def test_rotation_between_including_antiparallel():
    rng = np.random.default_rng(6)
    u, v = rng.normal(size=(30, 3)), rng.normal(size=(30, 3))
    u[0], v[0] = [0, 1.0, 0], [0, -2.0, 0]
    q = quat.rotation_between(u, v)
    got = quat.rotate(q, u / np.linalg.norm(u, axis=1, keepdims=True))
    np.testing.assert_allclose(got, v / np.linalg.norm(v, axis=1, keepdims=True), atol=1e-9)


def test_make_continuous_removes_sign_flips():
    q = quat.from_axis_angle(np.array([0, 1.0, 0]), np.linspace(0, 3 * np.pi, 200))
    flipped = q * np.where(np.arange(200) % 3 == 0, -1.0, 1.0)[:, None]
    cont = quat.make_continuous(flipped)
    assert np.all(np.sum(cont[1:] * cont[:-1], axis=-1) > 0)
    assert np.all(np.abs(np.sum(cont * q, axis=-1)) > 1 - 1e-12)  # same rotations


def test_slerp_constant_speed_and_endpoints():
    a = quat.identity()
    b = quat.from_axis_angle(np.array([1.0, 0, 0]), 2.0)
    t = np.linspace(0, 1, 11)
    s = quat.slerp(np.broadcast_to(a, (11, 4)), np.broadcast_to(-b, (11, 4)), t)  # -b: same rotation
    np.testing.assert_allclose(quat.angle(s), 2.0 * t, atol=1e-9)


def test_nlerp_is_unit_and_takes_short_arc():
    a = random_quats(20, 7)
    b = -a  # same rotations: blending must not collapse through zero
    out = quat.nlerp(a, b, 0.5)
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat.angle_between(out, a), 0.0, atol=1e-6)


def test_component_major_forms_give_the_same_bits():
    """multiply_cm / conjugate_cm / rotate_cm on (4, ...) / (3, ...) arrays equal multiply /
    conjugate / rotate on (..., 4) / (..., 3), bit for bit (the IK and the bake rely on it)."""
    rng = np.random.default_rng(7)
    a = quat.normalize(rng.normal(size=(5, 30, 4)))
    b = quat.normalize(rng.normal(size=(5, 30, 4)))
    v = rng.normal(size=(5, 30, 3))
    cm = lambda x: np.ascontiguousarray(np.moveaxis(x, -1, 0))
    np.testing.assert_array_equal(np.moveaxis(quat.multiply_cm(cm(a), cm(b)), 0, -1), quat.multiply(a, b))
    np.testing.assert_array_equal(np.moveaxis(quat.conjugate_cm(cm(a)), 0, -1), quat.conjugate(a))
    np.testing.assert_array_equal(np.moveaxis(quat.rotate_cm(cm(a), cm(v)), 0, -1), quat.rotate(a, v))
    np.testing.assert_array_equal(np.moveaxis(quat.multiply_cm(cm(a), cm(b[:1])), 0, -1), quat.multiply(a, b[:1]))
