"""prt.geometry.rotation: quaternions, slerp, rotation specs and affines (the SH
rotation matrices are tested in tests/sh/test_sh_rotation.py)."""

import math

import numpy as np
import pytest
from support import quat_angle, random_quat

from prt.errors import PrtError
from prt.geometry import rotation as rot


def Rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# ------------------------------------------------------------------ quaternions


def test_hamilton_product_rules():
    i, j, k = np.eye(4)[1], np.eye(4)[2], np.eye(4)[3]
    np.testing.assert_array_equal(rot.quat_mul(i, j), k)
    np.testing.assert_array_equal(rot.quat_mul(j, k), i)
    np.testing.assert_array_equal(rot.quat_mul(k, i), j)
    np.testing.assert_array_equal(rot.quat_mul(i, i), [-1, 0, 0, 0])


def test_quaternion_rotates_like_q_v_qconj(rng):
    for _ in range(10):
        q = random_quat(rng)
        v = rng.normal(size=3)
        qv = rot.quat_mul(rot.quat_mul(q, np.concatenate([[0], v])), rot.quat_conj(q))
        np.testing.assert_allclose(rot.quat_rotate(q, v), qv[1:], atol=1e-14)
        assert abs(qv[0]) < 1e-14


def test_matrix_round_trip_and_composition(rng):
    for _ in range(50):
        q = random_quat(rng)
        R = rot.quat_to_matrix(q)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert abs(np.linalg.det(R) - 1) < 1e-14
        assert rot.quat_equal(rot.matrix_to_quat(R), q, atol=1e-14)
        q2 = random_quat(rng)
        np.testing.assert_allclose(rot.quat_to_matrix(rot.quat_mul(q, q2)),
                                   R @ rot.quat_to_matrix(q2), atol=1e-14)
    # the 180-degree cases that break the naive trace formula
    for axis in np.eye(3):
        q = rot.axis_angle_to_quat(axis, math.pi)
        assert rot.quat_equal(rot.matrix_to_quat(rot.quat_to_matrix(q)), q, atol=1e-14)


def test_axis_angle_and_euler():
    q = rot.axis_angle_to_quat([0, 0, 2], math.pi / 2)  # +90 degrees about z
    np.testing.assert_allclose(rot.quat_rotate(q, [1, 0, 0]), [0, 1, 0], atol=1e-15)
    axis, angle = rot.quat_to_axis_angle(q)
    np.testing.assert_allclose(axis, [0, 0, 1], atol=1e-15)
    assert abs(angle - math.pi / 2) < 1e-15
    # Euler degrees, X then Y then Z about world axes: R = Rz Ry Rx
    ex, ey, ez = 20.0, -35.0, 110.0
    R = Rz(math.radians(ez)) @ Ry(math.radians(ey)) @ Rx(math.radians(ex))
    np.testing.assert_allclose(rot.quat_to_matrix(rot.euler_to_quat([ex, ey, ez])), R, atol=1e-14)


def test_exp_log_round_trip(rng):
    for _ in range(20):
        q = random_quat(rng)
        q = q if q[0] >= 0 else -q
        np.testing.assert_allclose(rot.quat_exp(rot.quat_log(q)), q, atol=1e-14)
    v = np.array([1e-14, -2e-14, 3e-15])
    np.testing.assert_allclose(rot.quat_log(rot.quat_exp(v)), v, rtol=1e-12)


def test_slerp_endpoints_constant_speed_and_exp_form(rng):
    for _ in range(10):
        q0, q1 = random_quat(rng), random_quat(rng)
        assert rot.quat_equal(rot.slerp(q0, q1, 0.0), q0, atol=1e-14)
        assert rot.quat_equal(rot.slerp(q0, q1, 1.0), q1, atol=1e-14)
        ts = np.linspace(0, 1, 11)
        qs = rot.slerp(q0, q1, ts)
        steps = [quat_angle(qs[i], qs[i + 1]) for i in range(10)]
        np.testing.assert_allclose(steps, steps[0], atol=1e-7)  # constant angular velocity
        total = quat_angle(q0, q1)
        assert abs(sum(steps) - total) < 1e-7  # along the shortest arc
        q1s = q1 if np.dot(q0, q1) >= 0 else -q1
        rel = rot.quat_mul(q1s, rot.quat_conj(q0))
        for t in (0.25, 0.5, 0.8):
            ref = rot.quat_mul(rot.quat_exp(t * rot.quat_log(rel)), q0)
            np.testing.assert_allclose(rot.slerp(q0, q1, t), ref, atol=1e-13)


def test_slerp_nearly_equal_inputs_is_stable(rng):
    q0 = random_quat(rng)
    q1 = rot.quat_normalize(q0 + 1e-13 * rng.normal(size=4))
    qs = rot.slerp(q0, q1, np.linspace(0, 1, 5))
    assert np.all(np.isfinite(qs))
    np.testing.assert_allclose(np.linalg.norm(qs, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(qs[2], rot.quat_normalize(q0 + q1), atol=1e-13)
    # opposite-sign representation of the same rotation: no turn at all
    np.testing.assert_allclose(np.abs(rot.slerp(q0, -q0, 0.5)), np.abs(q0), atol=1e-15)


def test_specs_and_parse():
    np.testing.assert_allclose(rot.from_spec({"euler": [0, 90, 0]}),
                               rot.parse("euler:0,90,0"), atol=1e-15)
    np.testing.assert_allclose(rot.from_spec({"axis": [0, 1, 0], "degrees": 90}),
                               rot.parse("axis:0,1,0,90"), atol=1e-15)
    np.testing.assert_allclose(rot.parse("quat:2,0,0,0"), [1, 0, 0, 0])
    for bad in ({"euler": [1, 2]}, {"axis": [0, 0, 0], "degrees": 3}, {"axis": [1, 0, 0]},
                {"spin": 1}, {"euler": [0, 0, 0], "quaternion": [1, 0, 0, 0]}, [1, 2, 3]):
        with pytest.raises(PrtError):
            rot.from_spec(bad)
    for bad in ("euler:1,2", "quat:0,0,0,0", "yaw:3", "euler:a,b,c"):
        with pytest.raises(PrtError):
            rot.parse(bad)


# ------------------------------------------------------------------ affines


def test_affine_compose_invert_points_normals(rng):
    q = random_quat(rng)
    M = rot.affine_from_trs([1, -2, 3], q, [2.0, 0.5, 3.0])
    Minv = rot.affine_inverse(M)
    np.testing.assert_allclose(M @ Minv, np.eye(4), atol=1e-14)
    P = rng.normal(size=(20, 3))
    np.testing.assert_allclose(rot.apply_points(Minv, rot.apply_points(M, P)), P, atol=1e-13)
    T = rot.affine_from_trs([0, 1, 0])
    np.testing.assert_allclose(rot.affine_compose(T, M), T @ M)
    # a normal stays perpendicular to the transformed tangent plane under non-uniform scale
    n = rot.quat_rotate(random_quat(rng), [0, 0, 1.0])
    t = np.cross(n, rng.normal(size=3))
    n2 = rot.apply_normals(M, n[None])[0]
    t2 = rot.apply_vectors(M, t[None])[0]
    assert abs(np.dot(n2, t2)) < 1e-13 * np.linalg.norm(t2)
    assert abs(np.linalg.norm(n2) - 1) < 1e-15
    with pytest.raises(PrtError, match="not invertible"):
        rot.affine_inverse(np.diag([1.0, 0.0, 1.0, 1.0]))
    with pytest.raises(PrtError, match="scale"):
        rot.affine_from_trs(scale=[1, 0, 1])
