"""The kinematic Jacobian ``J = dx/da`` of bone tips with respect to the pose angles.

``J[3k+c, 3j+d] = ∂x_bk,c / ∂a_j,d`` per degree (SPEC).  The exact form: turning angle ``d`` of
bone ``j`` rotates everything below bone ``j`` about the unit axis ``w_jd`` through bone ``j``'s
posed tail ``t_j``, so

    ∂x/∂a_jd = (π/180) · w_jd × (x - t_j)     if ``j`` is ``b_k`` or one of its ancestors, else 0.

With ``R(θ) = Rx(θ3)·Rz(θ2)·Rx(θ1)`` and ``F_j`` the posed frame of bone ``j`` (canonical to
posed), the axes are, in bone ``j``'s posed frame, ``u1 = e_x``, ``u2 = Rx(θ1)ᵀ e_z`` and
``u3 = (Rz(θ2) Rx(θ1))ᵀ e_x``; ``w_jd = F_j u_d``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_index_array
from .errors import KinlabValueError
from .kinematics import forward_kinematics, tips
from .rotations import _rotation_from_cos_sin, rigid_inverse
from .skeleton import Skeleton

__all__ = ["FD_STEP", "kinematics_jacobian"]

FD_STEP = 1e-7
"""Forward-difference step of the course's textbook Jacobian, in degrees."""

_DEG = np.pi / 180.0


class _Chain:
    """A skeleton's structure prepared once for many fast FK + Jacobian evaluations (no checks).

    offset[j]  ``rest_T[parent]⁻¹ · rest_T[j]`` (``rest_T[j]`` for roots), so the posed frame of
               bone ``j`` is ``F_j = F_parent · offset[j] · R(a_j)``
    rounds     pointer-jumping schedule: (bones, their 2^r-th ancestors) per round
    below      (n, n) float mask, ``below[k, j] = 1`` when ``j`` is ``k`` or an ancestor of ``k``
    lo, hi     (n, 3) joint limits in degrees
    """

    def __init__(self, skeleton: Skeleton) -> None:
        parent, rest = skeleton.parent, skeleton.rest_T
        n = skeleton.n_bones
        has = parent >= 0
        self.n = n
        self.offset = rest.copy()
        self.offset[has] = rigid_inverse(rest[parent[has]]) @ rest[has]
        self.rounds = []
        anc = parent.copy()
        live = np.flatnonzero(anc >= 0)
        while live.size:
            self.rounds.append((live, anc[live]))
            anc[live] = anc[anc[live]]
            live = live[anc[live] >= 0]
        below = np.eye(n)
        for i in skeleton.order.tolist():  # parents first: a bone inherits its parent's ancestry
            if parent[i] >= 0:
                below[i] += below[parent[i]]
        self.below = below
        self.lo, self.hi = skeleton.xzx_min, skeleton.xzx_max
        self.length = skeleton.length

    def frames(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Posed canonical frames ``F = T · rest_T`` of every bone: a (..., n, 3) degrees.

        returns  F (..., n, 4, 4), and cos, sin of the angles (..., n, 3) for :meth:`axes`
        """
        rad = a * _DEG
        c, s = np.cos(rad), np.sin(rad)
        F = self.offset @ _homogeneous(_rotation_from_cos_sin(c, s))
        for live, anc in self.rounds:
            F[..., live, :, :] = F[..., anc, :, :] @ F[..., live, :, :]
        return F, c, s

    def axes(self, F: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
        """World rotation axes: (..., n, 3 angles, 3 coordinates), unit vectors ``w_jd``."""
        U = np.zeros(c.shape[:-1] + (3, 3))  # rows: u1, u2, u3 in the bone's posed frame
        U[..., 0, 0] = 1.0
        U[..., 1, 1] = s[..., 0]
        U[..., 1, 2] = c[..., 0]
        U[..., 2, 0] = c[..., 1]
        U[..., 2, 1] = -s[..., 1] * c[..., 0]
        U[..., 2, 2] = s[..., 1] * s[..., 0]
        return U @ np.swapaxes(F[..., :3, :3], -1, -2)

    @staticmethod
    def points(F: np.ndarray, bones: np.ndarray, local: np.ndarray) -> np.ndarray:
        """Posed ``F[bones] · local``: local (m, 4) homogeneous (w = 1 points, w = 0 directions) -> (..., m, 3)."""
        return (F[..., bones, :3, :] @ local[:, :, None])[..., 0]

    def jacobian(self, F: np.ndarray, W: np.ndarray, bones: np.ndarray, local: np.ndarray, p: np.ndarray) -> np.ndarray:
        """d p / d a per radian for the items of :meth:`points`: (..., m, 3, n, 3).

        Points (``local[:, 3] = 1``) swing about each joint's tail; directions (``local[:, 3] = 0``)
        only turn, so they use the axis alone.
        """
        lever = p[..., :, None, :] - local[:, 3, None, None] * F[..., None, :, :3, 3]  # (..., m, n, 3)
        J = np.cross(W[..., None, :, :, :], lever[..., :, :, None, :])  # (..., m, n, d, c)
        J *= self.below[bones][:, :, None, None]
        return np.moveaxis(J, -1, -3)


def _homogeneous(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 4, 4) transforms with zero translation."""
    M = np.zeros(R.shape[:-2] + (4, 4))
    M[..., :3, :3] = R
    M[..., 3, 3] = 1.0
    return M


def _tip_items(skeleton: Skeleton, b: np.ndarray) -> np.ndarray:
    """Canonical homogeneous tips (length, 0, 0, 1) of bones ``b``: (k, 4)."""
    local = np.zeros((b.size, 4))
    local[:, 0] = skeleton.length[b]
    local[:, 3] = 1.0
    return local


def kinematics_jacobian(skeleton: Skeleton, b: ArrayLike, method: str = "analytic") -> np.ndarray:
    """Jacobian of the tips of bones ``b`` with respect to the stacked pose, per degree.

    skeleton  the rig, posed by ``skeleton.xzx`` (degrees)
    b         (k,) bone indices (end effectors)
    method    "analytic": exact, from the joint axes and the chain (default);
              "fd": the course's forward differences ``(x(a + h δ_j) - x(a)) / h``, ``h = 1e-7``°
    returns   (3k, 3n) with ``J[3i+c, 3j+d] = ∂x_b[i],c / ∂xzx[j, d]``
    """
    b = as_index_array(b, "b", skeleton.n_bones)
    n = skeleton.n_bones
    if method == "analytic":
        chain = _Chain(skeleton)
        F, c, s = chain.frames(skeleton.xzx)
        local = _tip_items(skeleton, b)
        J = chain.jacobian(F, chain.axes(F, c, s), b, local, chain.points(F, b, local))
        return J.reshape(3 * b.size, 3 * n) * _DEG
    if method == "fd":
        a = skeleton.xzx.ravel()
        poses = np.concatenate([a[None], a + FD_STEP * np.eye(3 * n)]).reshape(-1, n, 3)
        x = tips(skeleton, b, T=forward_kinematics(skeleton, poses)).reshape(3 * n + 1, 3 * b.size)
        return ((x[1:] - x[0]) / FD_STEP).T
    raise KinlabValueError(f"method: expected 'analytic' or 'fd', got {method!r}")
