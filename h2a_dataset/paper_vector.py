"""The paper's 8-vector (Table 2, Eqs. 3-4): encode from a pose, decode back.

Why this reading (derivation in docs/conventions.md): the paper gives
θ_in = arctan(cosΘ cosΨ / sinΘ) and θ_out = arctan(cosΘ sinΨ / sinΘ). With
R_body_from_paper = Rz(Ω)·Ry(Θ)·Rx(Ψ), the third row of that matrix is the body symmetry axis
(+z_B) expressed in a camera-fixed "paper" frame P, and equals (−sinΘ, cosΘ sinΨ, cosΘ cosΨ).
So Eqs. 3-4 are ratios of the symmetry axis' components and Ω is the spin about the axis
itself (barely observable for this axisymmetric stage), which is why Eqs. 3-4 ignore it.

P is chosen so that both image-plane angles are measured from the image's "down" direction
(+y of the OpenCV camera, which the default chaser aligns with nadir):

    P_x = −y_C,  P_y = +z_C,  P_z = −x_C        (a right-handed frame)

which gives, for the axis a_C in the camera frame,

    θ_in  = arctan(−a_x / a_y)   rotation of the projected axis about the optical axis +z_C
    θ_out = arctan( a_z / a_y)   tilt of the axis about the image x axis (towards +z_C, away)

Both lie in [−90°, 90°]; the quadrant bits sign(a_C) (±1, +1 for zero) restore the half
space the arctan loses.
"""
from __future__ import annotations

import numpy as np

from .rotations import matrix_to_quat, quat_to_matrix, rot_x, rot_y, rot_z

__all__ = [
    "R_CAM_FROM_PAPER",
    "PAPER_VECTOR_NAMES",
    "encode_paper_vector",
    "decode_rotation",
    "axis_from_image_angles",
    "axis_from_euler",
    "image_angles_from_axis",
    "quadrant_from_axis",
]

#: Columns of the 8-vector, in the order of Eq. (2): indices 1-2, 3-5, 6-8.
PAPER_VECTOR_NAMES = (
    "theta_in_deg", "theta_out_deg", "pitch_deg", "roll_deg", "yaw_deg",
    "quadrant_x", "quadrant_y", "quadrant_z",
)

#: Columns are P's axes expressed in the OpenCV camera frame C.
R_CAM_FROM_PAPER = np.array(
    [
        [0.0, 0.0, -1.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
    ]
)


def _arctan_ratio(num, den):
    """arctan(num / den) in [−π/2, π/2], defined (as ±π/2) where den == 0."""
    num = np.asarray(num, dtype=np.float64)
    den = np.asarray(den, dtype=np.float64)
    sign = np.where(den < 0, -1.0, 1.0)
    return np.arctan2(num * sign, np.abs(den))


def quadrant_from_axis(axis_cam) -> np.ndarray:
    """Signs of the symmetry axis components in the camera frame, int8 ±1 (0 counts as +1)."""
    a = np.asarray(axis_cam, dtype=np.float64)
    return np.where(a < 0, -1, 1).astype(np.int8)


def image_angles_from_axis(axis_cam):
    """(θ_in, θ_out) in radians from the symmetry axis expressed in the camera frame."""
    a = np.asarray(axis_cam, dtype=np.float64)
    theta_in = _arctan_ratio(-a[..., 0], a[..., 1])
    theta_out = _arctan_ratio(a[..., 2], a[..., 1])
    return theta_in, theta_out


def axis_from_image_angles(theta_in_rad, theta_out_rad, quadrant) -> np.ndarray:
    """Unit symmetry axis in the camera frame from θ_in, θ_out and the quadrant bits.

    a_C ∝ a_y·(−tan θ_in, 1, tan θ_out); multiplied through by cos θ_in cos θ_out so that it
    stays finite at ±90°. Only the y bit is needed; the others are redundant checks.
    Singular where a_y = 0 (axis perpendicular to image-down): both angles are ±90° there.
    """
    ti = np.asarray(theta_in_rad, dtype=np.float64)
    to = np.asarray(theta_out_rad, dtype=np.float64)
    sy = np.where(np.asarray(quadrant)[..., 1] < 0, -1.0, 1.0)
    v = np.stack([-np.sin(ti) * np.cos(to), np.cos(ti) * np.cos(to), np.cos(ti) * np.sin(to)], axis=-1)
    v = v * sy[..., None]
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n == 0, 1.0, n)


def axis_from_euler(pitch_rad, roll_rad) -> np.ndarray:
    """Symmetry axis in the camera frame from pitch Θ and roll Ψ (exact everywhere)."""
    p = np.asarray(pitch_rad, dtype=np.float64)
    r = np.asarray(roll_rad, dtype=np.float64)
    a_paper = np.stack([-np.sin(p), np.cos(p) * np.sin(r), np.cos(p) * np.cos(r)], axis=-1)
    return a_paper @ R_CAM_FROM_PAPER.T


def encode_paper_vector(q_cam_from_body) -> dict[str, np.ndarray]:
    """The 8-vector of Table 2 for each pose; angles in degrees, quadrant as int8 [N, 3]."""
    r_cam_from_body = quat_to_matrix(q_cam_from_body)
    # M = R_body_from_paper = R_cam_from_bodyᵀ · R_cam_from_paper
    m = np.swapaxes(r_cam_from_body, -1, -2) @ R_CAM_FROM_PAPER
    pitch = np.arcsin(np.clip(-m[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(m[..., 2, 1], m[..., 2, 2])
    yaw = np.arctan2(m[..., 1, 0], m[..., 0, 0])
    axis_cam = r_cam_from_body[..., :, 2]
    theta_in, theta_out = image_angles_from_axis(axis_cam)
    return {
        "theta_in_deg": np.degrees(theta_in),
        "theta_out_deg": np.degrees(theta_out),
        "pitch_deg": np.degrees(pitch),
        "roll_deg": np.degrees(roll),
        "yaw_deg": np.degrees(yaw),
        "quadrant": quadrant_from_axis(axis_cam),
    }


def decode_rotation(pitch_deg, roll_deg, yaw_deg) -> np.ndarray:
    """q_cam_from_body from the object-frame angles (inverse of :func:`encode_paper_vector`)."""
    p, r, y = (np.radians(np.asarray(v, dtype=np.float64)) for v in (pitch_deg, roll_deg, yaw_deg))
    m = rot_z(y) @ rot_y(p) @ rot_x(r)  # R_body_from_paper
    r_cam_from_body = R_CAM_FROM_PAPER @ np.swapaxes(m, -1, -2)
    return matrix_to_quat(r_cam_from_body)
