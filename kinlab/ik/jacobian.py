"""The kinematic Jacobian ``J = dx/da`` of bone tips with respect to the pose angles.

``J[3k+c, 3j+d] = ∂x_bk,c / ∂a_j,d`` per degree, as the course lays it out.  The exact form: turning angle ``d`` of
bone ``j`` rotates everything below bone ``j`` about a unit axis ``w_jd`` through bone ``j``'s
posed tail ``t_j``, so

    ∂x/∂a_jd = (π/180) · w_jd × (x - t_j)     if ``j`` is ``b_k`` or one of its ancestors, else 0.

With ``R(θ) = Rx(θ3)·Rz(θ2)·Rx(θ1)``, ``w_j3`` is the x-axis of bone ``j``'s frame before its
rotation, ``w_j2`` the z-axis after the θ3 twist, ``w_j1`` the bone's posed x-axis.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._frames import DEG, engine, tip_items
from .._validate import as_index_array, check_type
from ..errors import KinlabValueError
from ..kinematics import forward_kinematics, tips
from ..skeleton import Skeleton

__all__ = ["FD_STEP", "kinematics_jacobian"]

FD_STEP = 1e-7
"""Forward-difference step of the course's textbook Jacobian, in degrees."""


def kinematics_jacobian(skeleton: Skeleton, b: ArrayLike, method: str = "analytic") -> np.ndarray:
    """Jacobian of the tips of bones ``b`` with respect to the stacked pose, per degree.

    skeleton  the rig, posed by ``skeleton.xzx`` (degrees)
    b         (k,) bone indices (end effectors)
    method    "analytic": exact, from the joint axes and the chain (default);
              "fd": the course's forward differences ``(x(a + h δ_j) - x(a)) / h``, ``h = 1e-7``°
    returns   (3k, 3n) with ``J[3i+c, 3j+d] = ∂x_b[i],c / ∂xzx[j, d]``
    """
    check_type(skeleton, Skeleton, "skeleton")
    b = as_index_array(b, "b", skeleton.n_bones)
    n = skeleton.n_bones
    if method == "analytic":
        chain = engine(skeleton).chain(b, tip_items(skeleton, b))
        F = chain.frames(chain.structure.theta(skeleton.xzx.ravel()))
        Jt = chain.jacobian(F, chain.points(F))  # (3n, k, 3) per radian
        return Jt.reshape(3 * n, 3 * b.size).T * DEG
    if method == "fd":
        a = skeleton.xzx.ravel()
        poses = np.concatenate([a[None], a + FD_STEP * np.eye(3 * n)]).reshape(-1, n, 3)
        x = tips(skeleton, b, T=forward_kinematics(skeleton, poses)).reshape(3 * n + 1, 3 * b.size)
        return ((x[1:] - x[0]) / FD_STEP).T
    raise KinlabValueError(f"method: expected 'analytic' or 'fd', got {method!r}")
