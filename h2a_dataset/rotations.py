"""Quaternions and rotation matrices, batched over leading axes.

Convention (docs/conventions.md): scalar-first ``[w, x, y, z]``, Hamilton product, and a
quaternion named ``q_a_from_b`` maps vectors expressed in frame b to frame a:
``v_a = R(q_a_from_b) @ v_b``. Composition therefore reads left to right like the names:
``q_a_from_c = quat_multiply(q_a_from_b, q_b_from_c)``.

Everything here is plain numpy so that the dataset package, the generator and the scorer share
one implementation of the convention.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "quat_multiply",
    "quat_conjugate",
    "quat_normalize",
    "quat_to_matrix",
    "matrix_to_quat",
    "quat_rotate",
    "quat_angle_rad",
    "axis_angle_to_quat",
    "canonical_quat",
    "rot_x",
    "rot_y",
    "rot_z",
]


def _as_quat(q) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1] != 4:
        raise ValueError(f"quaternion must have a last axis of length 4 [w, x, y, z], got shape {q.shape}")
    return q


def quat_multiply(q1, q2) -> np.ndarray:
    """Hamilton product q1 ⊗ q2 (apply q2 first, then q1)."""
    q1, q2 = _as_quat(q1), _as_quat(q2)
    w1, x1, y1, z1 = np.moveaxis(q1, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(q2, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_conjugate(q) -> np.ndarray:
    """Inverse of a unit quaternion: turns q_a_from_b into q_b_from_a."""
    q = _as_quat(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q) -> np.ndarray:
    q = _as_quat(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("cannot normalise a zero quaternion")
    return q / n


def canonical_quat(q) -> np.ndarray:
    """The representative with w >= 0 (q and -q are the same rotation)."""
    q = _as_quat(q)
    sign = np.where(q[..., :1] < 0, -1.0, 1.0)
    return q * sign


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix R with v_a = R v_b for q = q_a_from_b (q is normalised first)."""
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    r = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return r.reshape(r.shape[:-1] + (3, 3))


def matrix_to_quat(m) -> np.ndarray:
    """Inverse of :func:`quat_to_matrix`, returning the w >= 0 representative.

    Uses the largest-diagonal branch per element (Shepperd's method) so it is accurate for
    every rotation, including 180° turns where the trace method loses all precision.
    """
    m = np.asarray(m, dtype=np.float64)
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrix must have trailing shape (3, 3), got {m.shape}")
    batch = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    diag = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    choice = np.argmax(diag, axis=1)
    q = np.empty((m.shape[0], 4))
    for k in range(4):
        idx = choice == k
        if not np.any(idx):
            continue
        r = m[idx]
        if k == 0:
            s = np.sqrt(1.0 + tr[idx]) * 2
            q[idx] = np.stack([0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s,
                               (r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 1, 0] - r[:, 0, 1]) / s], axis=1)
        elif k == 1:
            s = np.sqrt(1.0 + r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2]) * 2
            q[idx] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s, 0.25 * s,
                               (r[:, 0, 1] + r[:, 1, 0]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s], axis=1)
        elif k == 2:
            s = np.sqrt(1.0 + r[:, 1, 1] - r[:, 0, 0] - r[:, 2, 2]) * 2
            q[idx] = np.stack([(r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 0, 1] + r[:, 1, 0]) / s,
                               0.25 * s, (r[:, 1, 2] + r[:, 2, 1]) / s], axis=1)
        else:
            s = np.sqrt(1.0 + r[:, 2, 2] - r[:, 0, 0] - r[:, 1, 1]) * 2
            q[idx] = np.stack([(r[:, 1, 0] - r[:, 0, 1]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s,
                               (r[:, 1, 2] + r[:, 2, 1]) / s, 0.25 * s], axis=1)
    q = canonical_quat(quat_normalize(q))
    return q.reshape(batch + (4,))


def quat_rotate(q_a_from_b, v_b) -> np.ndarray:
    """v_a = R(q_a_from_b) v_b, broadcasting over leading axes."""
    r = quat_to_matrix(q_a_from_b)
    return np.einsum("...ij,...j->...i", r, np.asarray(v_b, dtype=np.float64))


def quat_angle_rad(q1, q2) -> np.ndarray:
    """Geodesic angle between two rotations, 2·arccos|<q1, q2>| in [0, π].

    Evaluated as 2·atan2(|vec(q1* ⊗ q2)|, |w|), which equals the arccos form but keeps full
    precision for tiny angles, where arccos near 1 loses half the digits.
    """
    d = quat_multiply(quat_conjugate(quat_normalize(q1)), quat_normalize(q2))
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))


def axis_angle_to_quat(axis, angle_rad) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("rotation axis must be non-zero")
    half = 0.5 * np.asarray(angle_rad, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis / n], axis=-1)


def _basic(angle, i: int, j: int) -> np.ndarray:
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(a.shape + (3, 3))
    k = 3 - i - j
    m[..., k, k] = 1.0
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., i, j] = -s
    m[..., j, i] = s
    return m


def rot_x(angle_rad) -> np.ndarray:
    """Active right-handed rotation about +x by angle_rad."""
    return _basic(angle_rad, 1, 2)


def rot_y(angle_rad) -> np.ndarray:
    """Active right-handed rotation about +y by angle_rad."""
    return _basic(angle_rad, 2, 0)


def rot_z(angle_rad) -> np.ndarray:
    """Active right-handed rotation about +z by angle_rad."""
    return _basic(angle_rad, 0, 1)
