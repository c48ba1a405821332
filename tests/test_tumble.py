"""RK4 tumble against the closed-form torque-free solution, and the two tumble kinds."""
import numpy as np

from generator.tumble import closed_form_axisymmetric, conic_initial_state, flatspin_initial_state, integrate_rk4
from h2a_dataset.rotations import quat_to_matrix

INERTIA = np.array([4.1, 4.1, 1.0])
ORBIT_S = 5807.9


def _rotation_error_rad(r_a, r_b):
    c = (np.trace(np.swapaxes(r_a, -1, -2) @ r_b, axis1=-2, axis2=-1) - 1) / 2
    # arccos loses precision near 0; use the skew part for tiny angles
    skew = np.swapaxes(r_a, -1, -2) @ r_b
    s = np.linalg.norm(np.stack([skew[..., 2, 1] - skew[..., 1, 2], skew[..., 0, 2] - skew[..., 2, 0],
                                 skew[..., 1, 0] - skew[..., 0, 1]], -1), axis=-1) / 2
    return np.arctan2(s, c)


def test_rk4_matches_closed_form_over_three_orbits():
    h_axis = np.array([0.3, -0.5, 0.8])
    nut, period = np.radians(30.0), 4150.0
    q0, w0 = conic_initial_state(h_axis, nut, period, INERTIA)
    steps = int(3 * ORBIT_S / 0.1)
    stride = 100
    n_out = steps // stride + 1
    q, w = integrate_rk4(q0, w0, INERTIA, 0.1, n_out, stride)
    t = np.arange(n_out) * stride * 0.1
    exact = closed_form_axisymmetric(h_axis, nut, period, INERTIA, t)
    err = _rotation_error_rad(quat_to_matrix(q), exact)
    assert err.max() < 1e-6, err.max()
    # energy and inertial angular momentum
    energy = 0.5 * np.sum(INERTIA * w * w, axis=1)
    h_inertial = np.einsum("fij,fj->fi", quat_to_matrix(q), INERTIA * w)
    assert np.max(np.abs(energy / energy[0] - 1)) < 1e-9
    assert np.max(np.linalg.norm(h_inertial - h_inertial[0], axis=1)) / np.linalg.norm(h_inertial[0]) < 1e-9
    # the analytic and numeric body rates agree, ω3 constant
    assert np.max(np.abs(w[:, 2] - w0[2])) < 1e-12


def test_conic_nutation_angle_is_constant_and_as_configured():
    h_axis = np.array([-1.0, 0.0, 0.0])
    q0, w0 = conic_initial_state(h_axis, np.radians(30), 4150.0, INERTIA)
    q, w = integrate_rk4(q0, w0, INERTIA, 0.1, 200, 50)
    axis = quat_to_matrix(q)[:, :, 2]
    nutation = np.degrees(np.arccos(axis @ h_axis))
    np.testing.assert_allclose(nutation, 30.0, atol=1e-8)
    # the symmetry axis precesses once per configured period
    q, w = integrate_rk4(q0, w0, INERTIA, 0.1, 2, 41500)
    np.testing.assert_allclose(quat_to_matrix(q)[1, :, 2], quat_to_matrix(q)[0, :, 2], atol=1e-7)


def test_flatspin_rate_is_exactly_as_configured():
    spin_axis = np.array([0.0, 0.0, 1.0])
    q0, w0 = flatspin_initial_state(spin_axis, [-1.0, 0.0, 0.0], np.radians(1.0))
    q, w = integrate_rk4(q0, w0, INERTIA, 0.1, 101, 10)  # one sample per second
    np.testing.assert_allclose(w, np.tile(w0, (101, 1)), atol=1e-15)
    axis = quat_to_matrix(q)[:, :, 2]
    step = np.degrees(np.arccos(np.clip(np.sum(axis[1:] * axis[:-1], axis=1), -1, 1)))
    np.testing.assert_allclose(step, 1.0, atol=1e-7)
    assert np.max(np.abs(axis @ spin_axis)) < 1e-12  # stays in the plane normal to the spin axis
