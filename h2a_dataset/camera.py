"""Pinhole intrinsics and projection in the OpenCV convention.

Pixel convention: pixel (u, v) = (0, 0) covers [0, 1) × [0, 1), so its centre is (0.5, 0.5)
and the principal point of a centred camera is (W/2, H/2). A camera-frame point
(x, y, z), z > 0, lands at u = fx·x/z + cx, v = fy·y/z + cy.
"""
from __future__ import annotations

import math

import numpy as np

from .rotations import quat_to_matrix

__all__ = ["intrinsics_from_fov", "camera_matrix", "project_points", "project_body_points"]


def intrinsics_from_fov(width: int, height: int, fov_x_deg: float) -> dict[str, float]:
    """Square pixels, horizontal field of view fov_x_deg, principal point at the image centre."""
    fx = (width / 2.0) / math.tan(math.radians(fov_x_deg) / 2.0)
    return {"fx_px": fx, "fy_px": fx, "cx_px": width / 2.0, "cy_px": height / 2.0}


def camera_matrix(fx_px: float, fy_px: float, cx_px: float, cy_px: float) -> np.ndarray:
    return np.array([[fx_px, 0.0, cx_px], [0.0, fy_px, cy_px], [0.0, 0.0, 1.0]])


def project_points(p_cam: np.ndarray, fx_px, fy_px, cx_px, cy_px) -> np.ndarray:
    """[..., N, 3] camera-frame points -> [..., N, 2] pixel coordinates (z must be > 0)."""
    p = np.asarray(p_cam, dtype=np.float64)
    z = p[..., 2]
    u = np.asarray(fx_px)[..., None] * p[..., 0] / z + np.asarray(cx_px)[..., None]
    v = np.asarray(fy_px)[..., None] * p[..., 1] / z + np.asarray(cy_px)[..., None]
    return np.stack([u, v], axis=-1)


def project_body_points(points_body: np.ndarray, q_cam_from_body, t_cam_body_m, fx_px, fy_px, cx_px, cy_px):
    """Project body-frame points for a batch of poses: returns ([F, N, 2] px, [F, N] depth m)."""
    r = quat_to_matrix(q_cam_from_body)
    p_cam = np.matmul(np.asarray(points_body, dtype=np.float64), np.swapaxes(r, -1, -2))
    p_cam += np.asarray(t_cam_body_m, dtype=np.float64)[:, None, :]
    return project_points(p_cam, fx_px, fy_px, cx_px, cy_px), p_cam[..., 2]
