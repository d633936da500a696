"""Forward kinematics: posed bone transforms, tips and tails.

T[i] = T[parent[i]] · rest_T[i] · R(xzx[i]) · rest_T[i]^-1,   T[root's parent] = I (or root_T)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_array, as_index_array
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
    n = skeleton.n_bones
    a = skeleton.xzx if xzx is None else as_array(xzx, "xzx", ("...", n, 3))
    if a.ndim > 3:
        raise ShapeError(f"xzx: expected shape ({n}, 3) or (P, {n}, 3), got {a.shape}")
    if n == 0:
        return np.zeros(a.shape[:-1] + (4, 4))
    plan = _plan(skeleton)
    single = a.ndim == 2
    a = a.reshape(-1, n, 3)
    if single:
        T = _compose(plan, a)[:, 0]
    else:
        # Poses in blocks whose working set (~2 MB) stays in cache: on big batches the fresh,
        # cache-cold temporaries of one whole-batch pass cost more than the arithmetic.
        T = np.empty(a.shape[:-1] + (4, 4))
        step = max(1, _BLOCK_BYTES // (128 * n))
        for p in range(0, len(a), step):
            T[p : p + step] = np.moveaxis(_compose(plan, a[p : p + step]), 0, 1)
    if root_T is not None:
        T = as_array(root_T, "root_T", (4, 4)) @ T
    return T


_BLOCK_BYTES = 2**21


def _compose(plan: _Plan, a: np.ndarray) -> np.ndarray:
    """Posed transforms for poses ``a`` (P, n, 3), bone-major (n, P, 4, 4) in the given bone order.

    Bone-major, bones in the plan's depth order: each bone's poses are one contiguous block and
    each tree level one contiguous range.
    """
    a = np.moveaxis(a, 1, 0)
    T = _local_transforms(plan, a if plan.perm is None else a[plan.perm])
    for dst, src in plan.schedule(T.shape[1]):
        T[dst] = T[src] @ T[dst]
    return T if plan.perm is None else T[plan.inv]


def _axis_terms(axis: int) -> np.ndarray:
    """(3, 3, 3) matrices X with ``R_axis(θ) = X[0] + cos θ · X[1] + sin θ · X[2]``."""
    X = np.zeros((3, 3, 3))
    j, k = (axis + 1) % 3, (axis + 2) % 3
    X[0, axis, axis] = 1.0
    X[1, j, j] = X[1, k, k] = 1.0
    X[2, k, j], X[2, j, k] = 1.0, -1.0
    return X


# R(θ1, θ2, θ3) = Rx(θ3) Rz(θ2) Rx(θ1) is trilinear in u_k = (1, cos θk, sin θk):
# R = Σ_q E[q] · u1[a_q] u2[b_q] u3[c_q] over the monomials q = (a, b, c) with E[q] != 0, plus the
# constant monomial q = (0, 0, 0) = 1 (first), which carries the rest translation in _Plan.K.
_X, _Z = _axis_terms(0), _axis_terms(2)
_E = np.einsum("cij,bjk,akl->abcil", _X, _Z, _X).reshape(27, 3, 3)
_MONOMIALS = np.flatnonzero((np.abs(_E).sum(axis=(1, 2)) > 0) | (np.arange(27) == 0))
_MA, _MB, _MC = np.unravel_index(_MONOMIALS, (3, 3, 3))


def _local_transforms(plan: _Plan, a: np.ndarray) -> np.ndarray:
    """``rest_T[i] · R(a[i, p]) · rest_T[i]^-1`` for bone-major angles ``a`` (n, P, 3): (n, P, 4, 4).

    The top 3x4 block is linear in the monomials of (1, cos, sin) of the three angles, so one
    product with the precomputed ``plan.K`` (a BLAS call per bone) replaces building R and two
    matrix products per bone and pose.
    """
    r = np.deg2rad(np.moveaxis(a, -1, 0))  # (3, n, P): contiguous per angle
    u = np.empty((3,) + r.shape)  # [(1, cos, sin), angle k, n, P]
    u[0] = 1.0
    np.cos(r, out=u[1])
    np.sin(r, out=u[2])
    # (u1 ⊗ u2) first: 9 products, then one gather of the q used pairs (the same products, in the
    # same order, as gathering u1[a], u2[b], u3[c] separately, with one gather of q instead of two).
    m = (u[:, None, 0] * u[None, :, 1])[_MA, _MB] * u[_MC, 2]  # (q, n, P)
    T = np.empty(a.shape[:-1] + (4, 4))
    T[..., :3, :] = (m.transpose(1, 2, 0) @ plan.K).reshape(a.shape[:-1] + (3, 4))
    T[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
    return T


class _Plan:
    """Per-skeleton FK structure, built once and cached on the (read-only) skeleton.

    Bones are handled in depth order ``perm`` (None when that is the given order; ``inv`` undoes it).
    ``K`` (n, q, 12): bone perm[k]'s local 3x4 transform is ``monomials @ K[k]`` (see _local_transforms).
    Two schedules compose ``T[i] = T[parent[i]] · T[i]`` without a per-bone Python loop; each step
    is one batched matmul ``T[dst] = T[src] @ T[dst]`` (index ranges become slices):
    - ``levels``: one step per tree depth (bones of depth d take their parent's finished product),
      ``n`` products in all: best for many poses, whose work dwarfs the per-step overhead;
    - ``jumps``: pointer jumping, after step k every bone holds the product of its 2^k nearest
      ancestors: only log2(depth) steps but ~n·log2(depth) products: best for one pose of a deep chain.
    """

    # One step's Python/numpy overhead, in units of one batched 4x4 product (measured, roughly).
    STEP_COST = 100

    def __init__(self, skeleton: Skeleton) -> None:
        depth = np.zeros(skeleton.n_bones, dtype=np.int64)
        for i in skeleton.order.tolist():
            if skeleton.parent[i] >= 0:
                depth[i] = depth[skeleton.parent[i]] + 1
        # Work in depth order (perm[k] = the bone at position k), so that levels are slices.
        perm = np.argsort(depth, kind="stable")
        identity = bool((perm == np.arange(perm.size)).all())
        self.perm = None if identity else perm
        self.inv = None if identity else np.argsort(perm)
        parent = (
            skeleton.parent if identity else np.where(skeleton.parent[perm] >= 0, self.inv[skeleton.parent[perm]], -1)
        )
        depth = depth[perm]
        rest = skeleton.rest_T[perm]
        Q, t = rest[:, :3, :3], rest[:, :3, 3]
        QEQ = np.einsum("nij,qjk,nlk->nqil", Q, _E[_MONOMIALS], Q)  # (n, q, 3, 3): Q E Qᵀ
        K = np.concatenate([QEQ, -np.einsum("nqij,nj->nqi", QEQ, t)[..., None]], axis=-1)  # [QEQᵀ | -QEQᵀ t]
        K[:, 0, :, 3] += t  # the constant monomial
        self.K = K.reshape(len(parent), len(_MONOMIALS), 12)
        self.levels = [
            (_as_slice(b), _as_slice(parent[b]))
            for b in (np.flatnonzero(depth == d) for d in range(1, int(depth.max(initial=0)) + 1))
        ]
        self.jumps = []
        anc = parent.copy()
        live = np.flatnonzero(anc >= 0)
        self.jump_work = 0
        while live.size:
            self.jumps.append((_as_slice(live), _as_slice(anc[live])))
            self.jump_work += live.size
            anc[live] = anc[anc[live]]
            live = live[anc[live] >= 0]
        self.level_work = int((parent >= 0).sum())

    def schedule(self, poses: int) -> list[tuple[np.ndarray | slice, np.ndarray | slice]]:
        """The cheaper schedule for ``poses`` poses at once."""
        jump = len(self.jumps) * self.STEP_COST + self.jump_work * poses
        level = len(self.levels) * self.STEP_COST + self.level_work * poses
        return self.jumps if jump < level else self.levels


def _as_slice(index: np.ndarray) -> np.ndarray | slice:
    """A run of consecutive indices as a slice (a view instead of a gather), else the indices."""
    if index.size and index[-1] - index[0] == index.size - 1 and (np.diff(index) == 1).all():
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


def _plan(skeleton: Skeleton) -> _Plan:
    plan = skeleton._fk_plan
    if plan is None:
        plan = _Plan(skeleton)
        object.__setattr__(skeleton, "_fk_plan", plan)
    return plan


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
