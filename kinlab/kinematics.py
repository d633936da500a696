"""Forward kinematics: posed bone transforms, tips and tails.

T[i] = T[parent[i]] · rest_T[i] · R(xzx[i]) · rest_T[i]^-1,   T[root's parent] = I (or root_T)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ._frames import engine
from ._validate import as_array, as_index_array, check_type
from .errors import ShapeError
from .skeleton import Skeleton

__all__ = ["forward_kinematics", "tails", "tips", "transformed_tips"]


def forward_kinematics(skeleton: Skeleton, xzx: ArrayLike | None = None, root_T: ArrayLike | None = None) -> np.ndarray:
    """Posed transforms of every bone (rest space -> posed space).

    skeleton  the rig
    xzx       (n, 3) or (P, n, 3) angles in degrees; default ``skeleton.xzx``
    root_T    (4, 4) world transform applied above every root; default identity
    returns   (n, 4, 4), or (P, n, 4, 4) for a batch of P poses
    """
    check_type(skeleton, Skeleton, "skeleton")
    n = skeleton.n_bones
    a = skeleton.xzx if xzx is None else as_array(xzx, "xzx", ("...", n, 3))
    if a.ndim > 3:
        raise ShapeError(f"xzx: expected shape ({n}, 3) or (P, {n}, 3), got {a.shape}")
    if n == 0:
        return np.zeros(a.shape[:-1] + (4, 4))
    plan = engine(skeleton).bones
    single = a.ndim == 2
    a = a.reshape(-1, n, 3)
    if single:
        T = plan.compose(a)[:, 0]
    else:
        # Poses in blocks whose working set (~2 MB) stays in cache: on big batches the fresh,
        # cache-cold temporaries of one whole-batch pass cost more than the arithmetic.
        T = np.empty(a.shape[:-1] + (4, 4))
        step = max(1, _BLOCK_BYTES // (128 * n))
        for p in range(0, len(a), step):
            T[p : p + step] = np.moveaxis(plan.compose(a[p : p + step]), 0, 1)
    if root_T is not None:
        T = as_array(root_T, "root_T", (4, 4)) @ T
    return T


_BLOCK_BYTES = 2**21


def _bone_points(skeleton: Skeleton, b: np.ndarray, along: np.ndarray, T: np.ndarray | None) -> np.ndarray:
    """Posed positions of the canonical points ``(along·length, 0, 0)`` of bones ``b``: (..., k, 3)."""
    n = skeleton.n_bones
    T = forward_kinematics(skeleton) if T is None else as_array(T, "T", ("...", n, 4, 4))
    M = T[..., b, :, :] @ skeleton.rest_T[b]
    return M[..., :3, 0] * (along * skeleton.length[b])[:, None] + M[..., :3, 3]


def transformed_tips(skeleton: Skeleton, b: ArrayLike) -> np.ndarray:
    """Posed tip positions of bones ``b``, flattened.

    Course name: the assignment's ``transformed_tips``; the same as ``tips(skeleton, b).ravel()``.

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
    check_type(skeleton, Skeleton, "skeleton")
    b = np.arange(skeleton.n_bones) if b is None else as_index_array(b, "b", skeleton.n_bones)
    return _bone_points(skeleton, b, np.ones(b.shape), T)


def tails(skeleton: Skeleton, b: ArrayLike | None = None, T: np.ndarray | None = None) -> np.ndarray:
    """Posed tails ``T[i] · rest_T[i] · (0, 0, 0, 1)``; arguments and result as :func:`tips`."""
    check_type(skeleton, Skeleton, "skeleton")
    b = np.arange(skeleton.n_bones) if b is None else as_index_array(b, "b", skeleton.n_bones)
    return _bone_points(skeleton, b, np.zeros(b.shape), T)
