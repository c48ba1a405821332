"""Torque-free rigid-body tumble: Euler's equations and quaternion kinematics, fixed-step RK4.

State: q_ref_from_body (scalar-first) and the body rate ω (body axes, rad/s) relative to the
reference frame, which is the Hill frame in the paper's set-up (treated as inertial) or TEME.

    I ω̇ = −ω × (I ω)               (Euler, principal axes)
    q̇  = ½ q ⊗ (0, ω)             (kinematics)

The kernel is compiled with numba: a Python loop over the ~174,000 steps of a three-orbit
sequence at 0.1 s costs seconds, the compiled loop milliseconds.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from h2a_dataset.rotations import matrix_to_quat, rot_x

__all__ = ["integrate_rk4", "flatspin_initial_state", "conic_initial_state", "closed_form_axisymmetric"]


@njit(cache=True, fastmath=False)
def _deriv(q, w, inertia, dq, dw):
    i1, i2, i3 = inertia[0], inertia[1], inertia[2]
    dw[0] = (i2 - i3) * w[1] * w[2] / i1
    dw[1] = (i3 - i1) * w[2] * w[0] / i2
    dw[2] = (i1 - i2) * w[0] * w[1] / i3
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    wx, wy, wz = w[0], w[1], w[2]
    dq[0] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dq[1] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dq[2] = 0.5 * (qw * wy - qx * wz + qz * wx)
    dq[3] = 0.5 * (qw * wz + qx * wy - qy * wx)


@njit(cache=True, fastmath=False)
def _integrate(q0, w0, inertia, dt, n_out, stride):
    q_out = np.empty((n_out, 4))
    w_out = np.empty((n_out, 3))
    q = q0.copy()
    w = w0.copy()
    k1q = np.empty(4); k2q = np.empty(4); k3q = np.empty(4); k4q = np.empty(4)
    k1w = np.empty(3); k2w = np.empty(3); k3w = np.empty(3); k4w = np.empty(3)
    tq = np.empty(4); tw = np.empty(3)
    q_out[0] = q
    w_out[0] = w
    for k in range(1, n_out):
        for _ in range(stride):
            _deriv(q, w, inertia, k1q, k1w)
            for i in range(4):
                tq[i] = q[i] + 0.5 * dt * k1q[i]
            for i in range(3):
                tw[i] = w[i] + 0.5 * dt * k1w[i]
            _deriv(tq, tw, inertia, k2q, k2w)
            for i in range(4):
                tq[i] = q[i] + 0.5 * dt * k2q[i]
            for i in range(3):
                tw[i] = w[i] + 0.5 * dt * k2w[i]
            _deriv(tq, tw, inertia, k3q, k3w)
            for i in range(4):
                tq[i] = q[i] + dt * k3q[i]
            for i in range(3):
                tw[i] = w[i] + dt * k3w[i]
            _deriv(tq, tw, inertia, k4q, k4w)
            for i in range(4):
                q[i] += dt / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i])
            for i in range(3):
                w[i] += dt / 6.0 * (k1w[i] + 2.0 * k2w[i] + 2.0 * k3w[i] + k4w[i])
            n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
            for i in range(4):
                q[i] /= n
        q_out[k] = q
        w_out[k] = w
    return q_out, w_out


def integrate_rk4(q0_ref_from_body, omega0_body_rad_s, inertia, dt_s: float, num_out: int, stride: int):
    """RK4 at dt_s, returning num_out samples every ``stride`` steps (sample 0 = initial state).

    Returns (q_ref_from_body [num_out, 4], omega_body_rad_s [num_out, 3]).
    """
    if stride < 1 or num_out < 1:
        raise ValueError(f"stride and num_out must be >= 1, got stride={stride}, num_out={num_out}")
    q0 = np.asarray(q0_ref_from_body, dtype=np.float64)
    q0 = q0 / np.linalg.norm(q0)
    return _integrate(q0, np.asarray(omega0_body_rad_s, dtype=np.float64),
                      np.asarray(inertia, dtype=np.float64), float(dt_s), int(num_out), int(stride))


def _frame_from_axes(x_axis, z_axis) -> np.ndarray:
    """R_ref_from_body whose body x and z axes point along the given reference-frame vectors."""
    z = np.asarray(z_axis, dtype=np.float64)
    z = z / np.linalg.norm(z)
    x = np.asarray(x_axis, dtype=np.float64)
    x = x - np.dot(x, z) * z
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _perpendicular(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    trial = np.array([0.0, 0.0, 1.0]) if abs(v[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    p = np.cross(v, trial)
    return p / np.linalg.norm(p)


def flatspin_initial_state(spin_axis_ref, symmetry_axis_ref, rate_rad_s: float):
    """End-over-end spin: body x along the spin axis, body z (symmetry axis) along symmetry_axis_ref.

    The spin is about a transverse principal axis, so it is a steady rotation at exactly
    rate_rad_s (for I1 = I2; for I1 ≠ I2 about the major axis it is still steady).
    """
    r = _frame_from_axes(spin_axis_ref, symmetry_axis_ref)
    return matrix_to_quat(r), np.array([rate_rad_s, 0.0, 0.0])


def _momentum_frame(momentum_axis_ref) -> np.ndarray:
    """R_ref_from_N for a frame N whose z axis is along the angular momentum."""
    h = np.asarray(momentum_axis_ref, dtype=np.float64)
    h = h / np.linalg.norm(h)
    x = _perpendicular(h)
    return np.stack([x, np.cross(h, x), h], axis=1)


def conic_initial_state(momentum_axis_ref, nutation_rad: float, precession_period_s: float, inertia):
    """Coning of an axisymmetric body (I1 = I2): the symmetry axis sweeps a cone of half-angle
    nutation_rad about the momentum H once per precession_period_s.

    With 3-1-3 angles (φ, θ, ψ) of body w.r.t. a momentum-aligned frame N: φ̇ = |H|/I1, so
    |H| = I1 φ̇, I3 ω3 = |H| cos θ and the transverse rate is φ̇ sin θ.
    """
    i1, _, i3 = (float(x) for x in inertia)
    phidot = 2 * np.pi / precession_period_s
    h = i1 * phidot
    w3 = h * np.cos(nutation_rad) / i3
    r_ref_from_body = _momentum_frame(momentum_axis_ref) @ rot_x(nutation_rad)
    omega = np.array([0.0, phidot * np.sin(nutation_rad), w3])
    return matrix_to_quat(r_ref_from_body), omega


def closed_form_axisymmetric(momentum_axis_ref, nutation_rad: float, precession_period_s: float, inertia,
                             t_s: np.ndarray) -> np.ndarray:
    """Exact R_ref_from_body(t) for the state of :func:`conic_initial_state` (for tests).

    R = R_ref_from_N · Rz(φ̇ t) · Rx(θ) · Rz(ψ̇ t), ψ̇ = |H| cos θ (1/I3 − 1/I1).
    """
    from h2a_dataset.rotations import rot_z

    i1, _, i3 = (float(x) for x in inertia)
    phidot = 2 * np.pi / precession_period_s
    h = i1 * phidot
    psidot = h * np.cos(nutation_rad) * (1 / i3 - 1 / i1)
    t = np.asarray(t_s, dtype=np.float64)
    return _momentum_frame(momentum_axis_ref) @ rot_z(phidot * t) @ rot_x(nutation_rad) @ rot_z(psidot * t)
