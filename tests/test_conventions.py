"""Quaternion convention, the paper's 8-vector and the camera projection convention."""
import numpy as np
import pytest

from h2a_dataset.camera import intrinsics_from_fov, project_points
from h2a_dataset.paper_vector import (R_CAM_FROM_PAPER, axis_from_euler, axis_from_image_angles,
                                      decode_rotation, encode_paper_vector)
from h2a_dataset.rotations import (axis_angle_to_quat, matrix_to_quat, quat_angle_rad, quat_conjugate,
                                   quat_multiply, quat_rotate, quat_to_matrix, rot_x, rot_z)


def random_quats(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_quaternion_maps_b_to_a_and_composes_like_names():
    # q_a_from_b: +90° about z maps b's x axis onto a's y axis.
    q_a_from_b = axis_angle_to_quat([0, 0, 1], np.pi / 2)
    np.testing.assert_allclose(quat_rotate(q_a_from_b, [1, 0, 0]), [0, 1, 0], atol=1e-12)
    q_b_from_c = axis_angle_to_quat([1, 0, 0], np.pi / 2)
    q_a_from_c = quat_multiply(q_a_from_b, q_b_from_c)
    v_c = np.array([0.3, -0.2, 0.9])
    np.testing.assert_allclose(quat_rotate(q_a_from_c, v_c), quat_rotate(q_a_from_b, quat_rotate(q_b_from_c, v_c)),
                               atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(q_a_from_b), rot_z(np.pi / 2), atol=1e-12)
    np.testing.assert_allclose(quat_rotate(quat_conjugate(q_a_from_b), [0, 1, 0]), [1, 0, 0], atol=1e-12)


def test_matrix_quaternion_round_trip_including_half_turns():
    q = random_quats(2000)
    q = np.concatenate([q, [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0]]])
    back = matrix_to_quat(quat_to_matrix(q))
    assert np.all(quat_angle_rad(q, back) < 1e-7)
    assert np.all(back[:, 0] >= 0)


def test_paper_frame_is_a_rotation():
    assert np.isclose(np.linalg.det(R_CAM_FROM_PAPER), 1.0)
    np.testing.assert_allclose(R_CAM_FROM_PAPER @ R_CAM_FROM_PAPER.T, np.eye(3))


def test_paper_vector_round_trip_over_random_rotations():
    q = random_quats(5000, seed=1)
    v = encode_paper_vector(q)
    back = decode_rotation(v["pitch_deg"], v["roll_deg"], v["yaw_deg"])
    assert np.max(np.degrees(quat_angle_rad(q, back))) < 1e-6
    # Eqs. 3-4 hold literally
    p, r = np.radians(v["pitch_deg"]), np.radians(v["roll_deg"])
    np.testing.assert_allclose(np.tan(np.radians(v["theta_in_deg"])), np.cos(p) * np.cos(r) / np.sin(p), rtol=1e-6)
    np.testing.assert_allclose(np.tan(np.radians(v["theta_out_deg"])), np.cos(p) * np.sin(r) / np.sin(p), rtol=1e-6)
    assert np.all(np.abs(v["theta_in_deg"]) <= 90) and np.all(np.abs(v["theta_out_deg"]) <= 90)


def test_quadrant_bits_are_the_axis_octant_and_decode_the_axis():
    q = random_quats(3000, seed=2)
    v = encode_paper_vector(q)
    axis_cam = quat_to_matrix(q)[:, :, 2]
    np.testing.assert_array_equal(v["quadrant"], np.where(axis_cam < 0, -1, 1))
    assert v["quadrant"].dtype == np.int8
    a = axis_from_image_angles(np.radians(v["theta_in_deg"]), np.radians(v["theta_out_deg"]), v["quadrant"])
    ok = np.abs(axis_cam[:, 1]) > 1e-3  # singular where the axis is perpendicular to image-down
    np.testing.assert_allclose(a[ok], axis_cam[ok], atol=1e-9)
    np.testing.assert_allclose(axis_from_euler(np.radians(v["pitch_deg"]), np.radians(v["roll_deg"])), axis_cam,
                               atol=1e-9)


def test_angles_mean_what_the_docs_say():
    # Axis along image-down: both image angles zero, yaw is the spin about the axis.
    r_cam_from_body = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # body z -> camera +y
    for spin in (0.0, 0.7, -2.0):
        q = matrix_to_quat(r_cam_from_body @ rot_z(spin))
        v = encode_paper_vector(q)
        assert abs(v["theta_in_deg"]) < 1e-9 and abs(v["theta_out_deg"]) < 1e-9
    # Rotating the axis about the optical axis by +20° gives θ_in = +20°, θ_out = 0.
    q = matrix_to_quat(rot_z(np.radians(20)) @ r_cam_from_body)
    v = encode_paper_vector(q)
    assert np.isclose(v["theta_in_deg"], 20) and abs(v["theta_out_deg"]) < 1e-9
    # Tilting it about the image x axis by +25° (away from the camera) gives θ_out = +25°.
    q = matrix_to_quat(rot_x(np.radians(25)) @ r_cam_from_body)
    v = encode_paper_vector(q)
    assert np.isclose(v["theta_out_deg"], 25) and abs(v["theta_in_deg"]) < 1e-9
    np.testing.assert_array_equal(v["quadrant"], [1, 1, 1])


def test_pixel_centre_convention():
    k = intrinsics_from_fov(64, 48, 20.0)
    assert (k["cx_px"], k["cy_px"]) == (32.0, 24.0)
    uv = project_points(np.array([[0.0, 0.0, 10.0], [1.0, -1.0, 10.0]]), **k)
    np.testing.assert_allclose(uv[0], [32.0, 24.0])
    np.testing.assert_allclose(uv[1], [32.0 + k["fx_px"] / 10, 24.0 - k["fy_px"] / 10])
    # Half the width subtends half the field of view.
    assert np.isclose(np.degrees(2 * np.arctan(32 / k["fx_px"])), 20.0)


def test_bad_quaternion_shape_is_named():
    with pytest.raises(ValueError, match="last axis of length 4"):
        quat_to_matrix(np.zeros((3, 3)))
