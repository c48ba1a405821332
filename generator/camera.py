"""Chaser placement in the Hill frame and the camera's attitude.

The chaser holds on an approach axis (default the V-bar, behind the target) at a distance that
varies slowly and sinusoidally, and points its optical axis at the target with image-down
aligned with nadir (ADRAS-J's images are oriented the same way), plus a small seeded pointing
error so the target is not always centred.
"""
from __future__ import annotations

import numpy as np

from h2a_dataset.rotations import rot_x, rot_y

from .config import CameraConfig

__all__ = ["chaser_positions_hill", "camera_from_hill_matrices"]


def chaser_positions_hill(cam: CameraConfig, t_s: np.ndarray, phase_rad: float) -> np.ndarray:
    """[F, 3] chaser position relative to the target, Hill frame, metres."""
    axis = np.asarray(cam.approach_axis_hill, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    d = cam.hold_distance_m + cam.range_amplitude_m * np.sin(2 * np.pi * np.asarray(t_s) / cam.range_period_s + phase_rad)
    return d[:, None] * axis[None, :]


def camera_from_hill_matrices(chaser_pos_hill_m: np.ndarray, jitter_rad: np.ndarray) -> np.ndarray:
    """[F, 3, 3] R_cam_from_hill: optical axis at the target, image-down towards nadir (−R).

    jitter_rad [F, 2] are small rotations of the camera about its own x and y axes.
    """
    p = np.asarray(chaser_pos_hill_m, dtype=np.float64)
    z = -p / np.linalg.norm(p, axis=-1, keepdims=True)
    nadir = np.array([-1.0, 0.0, 0.0])
    y = nadir - np.sum(nadir * z, axis=-1, keepdims=True) * z
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    x = np.cross(y, z)
    r_hill_from_cam = np.stack([x, y, z], axis=-1)  # columns = camera axes in Hill
    # Perturb: R_hill_from_cam' = R_hill_from_cam · Rx(a) · Ry(b)
    pert = rot_x(jitter_rad[:, 0]) @ rot_y(jitter_rad[:, 1])
    r_hill_from_cam = r_hill_from_cam @ pert
    return np.swapaxes(r_hill_from_cam, -1, -2)
