"""Forward kinematics: posed bone transforms, tips and tails.

T[i] = T[parent[i]] · rest_T[i] · R(xzx[i]) · rest_T[i]^-1,   T[root's parent] = I (or root_T)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_array, as_index_array
from .rotations import euler_angles_to_rotation, rigid_inverse
from .skeleton import Skeleton

__all__ = ["forward_kinematics", "tails", "tips", "transformed_tips"]


def forward_kinematics(skeleton: Skeleton, xzx: ArrayLike | None = None, root_T: ArrayLike | None = None) -> np.ndarray:
    """Posed transforms of every bone (rest space -> posed space).

    skeleton  the rig
    xzx       (n, 3) or (P, n, 3) angles in degrees; default ``skeleton.xzx``
    root_T    (4, 4) world transform applied above every root; default identity
    returns   (n, 4, 4), or (P, n, 4, 4) for a batch of P poses
    """
    n = skeleton.n_bones
    a = skeleton.xzx if xzx is None else as_array(xzx, "xzx", ("...", n, 3))
    if a.ndim > 3:
        raise ValueError(f"xzx: expected shape ({n}, 3) or (P, {n}, 3), got {a.shape}")
    rest = skeleton.rest_T
    local = np.zeros(a.shape[:-1] + (4, 4))
    local[..., :3, :3] = euler_angles_to_rotation(a)
    local[..., 3, 3] = 1.0
    T = rest @ local @ rigid_inverse(rest)
    T = _compose_ancestors(T, skeleton.parent)
    if root_T is not None:
        T = as_array(root_T, "root_T", (4, 4)) @ T
    return T


def _compose_ancestors(local: np.ndarray, parent: np.ndarray) -> np.ndarray:
    """Products ``local[root] ··· local[parent] · local[i]`` along each bone's ancestry.

    Pointer jumping: after round k every bone holds the product of its 2^k nearest ancestors,
    so the work is log2(depth) batched matmuls rather than one Python step per bone.
    """
    T = local.copy()
    anc = parent.copy()
    live = np.flatnonzero(anc >= 0)
    while live.size:
        T[..., live, :, :] = T[..., anc[live], :, :] @ T[..., live, :, :]
        anc[live] = anc[anc[live]]
        live = live[anc[live] >= 0]
    return T


def _bone_points(skeleton: Skeleton, b: np.ndarray, along: np.ndarray, T: np.ndarray | None) -> np.ndarray:
    """Posed positions of the canonical points ``(along·length, 0, 0)`` of bones ``b``: (..., k, 3)."""
    n = skeleton.n_bones
    T = forward_kinematics(skeleton) if T is None else as_array(T, "T", ("...", n, 4, 4))
    M = T[..., b, :, :] @ skeleton.rest_T[b]
    return M[..., :3, 0] * (along * skeleton.length[b])[:, None] + M[..., :3, 3]


def transformed_tips(skeleton: Skeleton, b: ArrayLike) -> np.ndarray:
    """Posed tip positions of bones ``b``.

    skeleton  the rig, posed by ``skeleton.xzx`` (degrees)
    b         (k,) bone indices
    returns   (3k,) [x0 y0 z0 x1 y1 z1 ...], as the course lays them out
    """
    return tips(skeleton, b).ravel()


def tips(skeleton: Skeleton, b: ArrayLike | None = None, T: np.ndarray | None = None) -> np.ndarray:
    """Posed tips ``T[i] · rest_T[i] · (length, 0, 0, 1)``.

    b        (k,) bone indices; default all bones
    T        (n, 4, 4) or (P, n, 4, 4) posed transforms if already computed;
             default ``forward_kinematics(skeleton)``
    returns  (k, 3), or (P, k, 3) for batched T
    """
    b = np.arange(skeleton.n_bones) if b is None else as_index_array(b, "b", skeleton.n_bones)
    return _bone_points(skeleton, b, np.ones(b.shape), T)


def tails(skeleton: Skeleton, b: ArrayLike | None = None, T: np.ndarray | None = None) -> np.ndarray:
    """Posed tails ``T[i] · rest_T[i] · (0, 0, 0, 1)``; arguments and result as :func:`tips`."""
    b = np.arange(skeleton.n_bones) if b is None else as_index_array(b, "b", skeleton.n_bones)
    return _bone_points(skeleton, b, np.zeros(b.shape), T)
