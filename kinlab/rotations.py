"""Rotations: axis rotations, twist-bend-twist Euler angles, rigid transforms, quaternions.

Angles are in degrees.  ``R(θ1, θ2, θ3) = Rx(θ3) · Rz(θ2) · Rx(θ1)`` (the course's convention): the first twist
about x is applied first, then the bend about z, then the second twist about x.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_array

__all__ = [
    "axis_rotation",
    "euler_angles_to_rotation",
    "euler_angles_to_transform",
    "is_rigid",
    "quaternion_to_rotation",
    "rigid_inverse",
    "rotation_to_quaternion",
]

_AXES = {"x": 0, "y": 1, "z": 2}


def axis_rotation(axis: str, degrees: ArrayLike) -> np.ndarray:
    """Right-handed rotation by ``degrees`` about ``axis`` ("x", "y" or "z").

    degrees  (...) angles in degrees
    returns  (..., 3, 3) rotation matrices
    """
    if axis not in _AXES:
        raise ValueError(f"axis: expected 'x', 'y' or 'z', got {axis!r}")
    theta = np.deg2rad(as_array(degrees, "degrees", ("...",)))
    c, s = np.cos(theta), np.sin(theta)
    i = _AXES[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    R = np.zeros(theta.shape + (3, 3))
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    return R


def euler_angles_to_rotation(xzx: ArrayLike) -> np.ndarray:
    """Twist-bend-twist rotation ``Rx(θ3) · Rz(θ2) · Rx(θ1)``.

    xzx      (..., 3) angles (θ1, θ2, θ3) in degrees
    returns  (..., 3, 3) rotation matrices
    """
    a = np.deg2rad(as_array(xzx, "xzx", ("...", 3)))
    c1, c2, c3 = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    s1, s2, s3 = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    # Closed form of the product: one pass instead of two batched 3x3 matmuls.
    R = np.empty(a.shape[:-1] + (3, 3))
    R[..., 0, 0] = c2
    R[..., 0, 1] = -s2 * c1
    R[..., 0, 2] = s2 * s1
    R[..., 1, 0] = c3 * s2
    R[..., 1, 1] = c3 * c2 * c1 - s3 * s1
    R[..., 1, 2] = -c3 * c2 * s1 - s3 * c1
    R[..., 2, 0] = s3 * s2
    R[..., 2, 1] = s3 * c2 * c1 + c3 * s1
    R[..., 2, 2] = -s3 * c2 * s1 + c3 * c1
    return R


def euler_angles_to_transform(xzx: ArrayLike) -> np.ndarray:
    """Twist-bend-twist rotation as a homogeneous transform with zero translation.

    xzx      (3,) or (..., 3) angles in degrees
    returns  (4, 4) or (..., 4, 4)
    """
    R = euler_angles_to_rotation(xzx)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., 3, 3] = 1.0
    return T


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms ``(..., 4, 4)`` using ``R^T`` (exact for rigid input)."""
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    inv = np.zeros_like(T)
    inv[..., :3, :3] = Rt
    inv[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    inv[..., 3, 3] = 1.0
    return inv


def is_rigid(T: np.ndarray, atol: float = 1e-6) -> np.ndarray:
    """Whether each ``(..., 4, 4)`` transform is a rotation plus translation.

    Checks ``RᵀR = I``, ``det R = +1`` and a bottom row of ``(0, 0, 0, 1)`` to ``atol``.
    returns  (...) booleans
    """
    R = T[..., :3, :3]
    ortho = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2)) <= atol
    proper = np.abs(np.linalg.det(R) - 1.0) <= atol
    bottom = np.abs(T[..., 3, :] - [0.0, 0.0, 0.0, 1.0]).max(axis=-1) <= atol
    return ortho & proper & bottom


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(w, x, y, z)`` of rotation matrices (Shepperd's method, vectorised).

    R        (..., 3, 3) rotations
    returns  (..., 4) unit quaternions with ``w >= 0``
    """
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    # Pick the largest of 4w², 4x², 4y², 4z² per matrix for numerical stability.
    cand = np.stack([trace, m00, m11, m22], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    s21, s02, s10 = R[..., 2, 1] + R[..., 1, 2], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 0] + R[..., 0, 1]
    cases = [
        (1 + trace, d21, d02, d10),
        (d21, 1 + m00 - m11 - m22, s10, s02),
        (d02, s10, 1 - m00 + m11 - m22, s21),
        (d10, s02, s21, 1 - m00 - m11 + m22),
    ]
    for c, (w, x, y, z) in enumerate(cases):
        sel = k == c
        q[sel] = np.stack([w[sel], x[sel], y[sel], z[sel]], axis=-1)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions ``(w, x, y, z)`` (normalised first).

    q        (..., 4)
    returns  (..., 3, 3)
    """
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R
