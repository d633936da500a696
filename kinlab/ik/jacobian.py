"""The kinematic Jacobian ``J = dx/da`` of bone tips with respect to the pose angles.

``J[3k+c, 3j+d] = ∂x_bk,c / ∂a_j,d`` per degree (SPEC).  The exact form: turning angle ``d`` of
bone ``j`` rotates everything below bone ``j`` about a unit axis ``w_jd`` through bone ``j``'s
posed tail ``t_j``, so

    ∂x/∂a_jd = (π/180) · w_jd × (x - t_j)     if ``j`` is ``b_k`` or one of its ancestors, else 0.

With ``R(θ) = Rx(θ3)·Rz(θ2)·Rx(θ1)``, ``w_j3`` is the x-axis of bone ``j``'s frame before its
rotation, ``w_j2`` the z-axis after the θ3 twist, ``w_j1`` the bone's posed x-axis.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_index_array
from ..errors import KinlabValueError
from ..kinematics import forward_kinematics, tips
from ..rotations import rigid_inverse
from ..skeleton import Skeleton

__all__ = ["FD_STEP", "kinematics_jacobian"]

FD_STEP = 1e-7
"""Forward-difference step of the course's textbook Jacobian, in degrees."""

_DEG = np.pi / 180.0


def _rotation_parts(axis: int) -> np.ndarray:
    """(3, 4, 4) P, C, S with ``Rot(axis, θ) = P + cos θ · C + sin θ · S`` (homogeneous)."""
    j, k = (axis + 1) % 3, (axis + 2) % 3
    P, C, S = np.zeros((3, 4, 4))
    P[axis, axis] = P[3, 3] = 1.0
    C[j, j] = C[k, k] = 1.0
    S[k, j], S[j, k] = 1.0, -1.0
    return np.stack([P, C, S])


_PARTS = np.stack([_rotation_parts(0), _rotation_parts(2)])  # about x, about z
# Cross matrix [w]× as a gather from a 4x4 frame whose column ``axis`` holds w (entry 12, the
# frame's bottom-left, is always 0) and a sign pattern: [w]× = frame.flat[_CROSS[axis]] * _CROSS_SIGN.
_CROSS = np.array([[[12, 8 + a, 4 + a], [8 + a, 12, a], [4 + a, a, 12]] for a in range(3)])
_CROSS_SIGN = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])
_BATCH_LEVELS = 48  # from this many poses on, compose level by level (fewer flops, more numpy calls)


class _Structure:
    """What FK and Jacobians need from a skeleton, independent of pose and end effectors.

    Each bone's ``R(θ) = Rx(θ3)·Rz(θ2)·Rx(θ1)`` is split into three one-axis *virtual joints*
    (θ3 nearest the parent, carrying the rest offset ``rest_T[parent]⁻¹ · rest_T[j]``, then θ2,
    then θ1), laid out parents first.  The posed frame of virtual joint ``q`` is
    ``F_q = F_parent(q) · (A0_q + cos θ_q · A1_q + sin θ_q · A2_q)``; the last of a bone's three
    is the bone's frame ``T · rest_T``.  A joint's world axis is a fixed column of its own frame.
    """

    def __init__(self, skeleton: Skeleton) -> None:
        parent, rest, order = skeleton.parent, skeleton.rest_T, skeleton.order
        n = skeleton.n_bones
        self.pos = np.argsort(order)  # pos[j]: place of bone j in the parents-first order
        has = parent >= 0
        offset = rest.copy()
        offset[has] = rigid_inverse(rest[parent[has]]) @ rest[has]
        self.bone_of_q = np.repeat(order, 3)
        v = np.tile([0, 1, 2], n)
        self.angle_of_q = 3 * self.bone_of_q + (2 - v)  # virtual joint -> entry of the stacked pose
        self.q_of_angle = np.argsort(self.angle_of_q)
        self.z_axis = v == 1
        first = v == 0
        vparent = np.arange(3 * n) - 1
        up = parent[self.bone_of_q[first]]
        vparent[first] = np.where(up >= 0, 3 * self.pos[np.maximum(up, 0)] + 2, -1)
        parts = _PARTS[self.z_axis.astype(int)]  # (3n, 3, 4, 4)
        parts[first] = offset[self.bone_of_q[first]][:, None] @ parts[first]
        self.A0, self.A1, self.A2 = (np.ascontiguousarray(parts[:, i]) for i in range(3))
        self.jumps, levels = _schedules(vparent)
        # Level by level, a joint's frame is its base (the parent's frame, times the rest offset
        # for a bone's first joint) with two columns turned: j, k = 1, 2 about x and 0, 1 about z.
        self.levels = []
        for live, anc in levels:
            q = np.arange(3 * n)[live]
            j, k = (0, 1) if self.z_axis[q].all() else (1, 2)
            off = offset[self.bone_of_q[q]] if first[q].all() else None
            self.levels.append((live, anc, j, k, off))
        below = np.eye(n)  # below[k, j] = 1 when j is k or an ancestor of k
        for i in order.tolist():
            if parent[i] >= 0:
                below[i] += below[parent[i]]
        self.below = below
        # Joint limits in the same order, radians; joints with equal limits are pinned.
        self.q_lo, self.q_hi = (self.theta(lim.ravel()) for lim in (skeleton.xzx_min, skeleton.xzx_max))
        self.free_q = np.flatnonzero(self.q_lo < self.q_hi)
        self.chains: dict[tuple, _Chain] = {}  # recent end-effector sets, see _chain()

    def theta(self, a: np.ndarray) -> np.ndarray:
        """Stacked poses (..., 3n) in degrees -> virtual-joint angles (..., 3n) in radians."""
        return a[..., self.angle_of_q] * _DEG

    def pose(self, theta: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`theta`: (..., 3n) radians -> stacked poses (..., 3n) in degrees."""
        return theta[..., self.q_of_angle] / _DEG


_STRUCTURES: dict[int, tuple[Skeleton, _Structure]] = {}


def _structure(skeleton: Skeleton) -> _Structure:
    """The skeleton's :class:`_Structure`, cached while the skeleton (or a copy) is in use.

    Keyed on the ``parent`` array: the Skeleton constructor makes it afresh, it is read-only, and
    copies share it (with ``rest_T``, the lengths and the limits), so equal keys mean an equal
    structure.
    """
    key = id(skeleton.parent)
    hit = _STRUCTURES.get(key)
    if hit is not None and hit[0].parent is skeleton.parent and hit[0].rest_T is skeleton.rest_T:
        return hit[1]
    if len(_STRUCTURES) >= 16:
        _STRUCTURES.pop(next(iter(_STRUCTURES)))
    # Holding the skeleton keeps its parent array, so the id cannot be reused while the entry lives.
    _STRUCTURES[key] = (skeleton, _Structure(skeleton))
    return _STRUCTURES[key][1]


class _Chain:
    """A skeleton and a set of end-effector items, prepared once for many fast evaluations.

    Works on ``theta``: the pose as virtual-joint angles in radians, ``(..., 3n)`` in the order of
    :class:`_Structure` (see :meth:`_Structure.theta`).  No input checks: callers validate at their
    boundary.

    items    (m,) bones and (m, 4) homogeneous canonical points (w = 1, e.g. tips) or
             directions (w = 0, e.g. the bone's x-axis) whose posed values are differentiated
    col_q    virtual joints to differentiate (default all, in the stacked pose's order)
    scale    (m,) factor on each item's Jacobian rows (the solver's sqrt weights); default 1
    """

    def __init__(
        self,
        skeleton: Skeleton,
        bones: np.ndarray,
        local: np.ndarray,
        col_q: np.ndarray | None = None,
        scale: np.ndarray | None = None,
    ) -> None:
        st = self.structure = _structure(skeleton)
        col_q = st.q_of_angle if col_q is None else col_q
        self.col_q = col_q
        self.col_cross = 16 * col_q[:, None, None] + _CROSS[np.where(st.z_axis[col_q], 2, 0)]  # (nc, 3, 3)
        self.col_tail = 16 * col_q[:, None, None] + np.array([3, 7, 11])  # (nc, 1, 3): frame translations
        self.item_q = 3 * st.pos[bones] + 2
        self.local = local[:, :, None]
        self.lever_w = None if (local[:, 3] == 1).all() else local[:, 3, None]
        mask = -st.below[bones][:, st.bone_of_q[col_q]].T  # (nc, m); negative: see jacobian()
        if scale is not None:
            mask = mask * scale
        self.mask = mask[:, :, None]  # (nc, m, 1)

    def frames(self, theta: np.ndarray) -> np.ndarray:
        """Posed frames of every virtual joint: theta (..., 3n) radians -> (..., 3n, 4, 4).

        Composed by pointer jumping (log2(depth) batched matmuls) for one or a few poses, level by
        level (depth matmuls, less arithmetic) for batches.
        """
        st = self.structure
        if theta.ndim > 1 and theta.shape[0] >= _BATCH_LEVELS:
            return self._frames_by_level(theta)
        F = st.A0 + np.cos(theta)[..., None, None] * st.A1 + np.sin(theta)[..., None, None] * st.A2
        for live, anc in st.jumps:
            F[..., live, :, :] = F[..., anc, :, :] @ F[..., live, :, :]
        return F

    def _frames_by_level(self, theta: np.ndarray) -> np.ndarray:
        """:meth:`frames` for a batch (A, 3n): one round per depth, turning two columns per joint.

        Worked joint-major, ``G[q, row, col, pose]`` (top 3x4 of each frame), so that every step
        reads and writes contiguous runs of poses; pose-major (A, 3n, 4, 4) would touch one
        cache line per pose and entry.  One transposing copy at the end gives the usual layout.
        """
        st = self.structure
        c, s = np.cos(theta.T), np.sin(theta.T)  # (3n, A)
        G = np.empty(theta.shape[::-1][:1] + (3, 4) + theta.shape[:1])
        for live, anc, j, k, off in st.levels:
            if anc is None:
                base = off[..., :3, :, None]
            elif off is None:
                base = G[anc]
            else:  # (F · off)[row] = offᵀ · F[row]: F's implicit bottom row (0 0 0 1) meets off's
                base = np.swapaxes(off, -1, -2)[..., None, :, :] @ G[anc]
            bj, bk = base[..., j, :], base[..., k, :]
            cl, sl = c[live][..., None, :], s[live][..., None, :]
            G[live] = base
            G[live, :, j] = cl * bj + sl * bk
            G[live, :, k] = cl * bk - sl * bj
        F = np.empty(theta.shape + (4, 4))
        F[..., :3, :] = G.transpose(3, 0, 1, 2)
        F[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
        return F

    def points(self, F: np.ndarray) -> np.ndarray:
        """Posed items ``F_bone · local``: (..., m, 3)."""
        return (F[..., self.item_q, :3, :] @ self.local)[..., 0]

    def jacobian(self, F: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Transposed Jacobian per radian: (..., nc, m, 3), entry [j, i, c] = ∂p[i, c] / ∂θ[col_q[j]].

        Column j turns about the world axis w (a column of its joint's frame) through the joint's
        position t, so a point moves by w × (p - t) and a direction by w × p.  With W the cross
        matrix of w, (w × l)ᵀ = lᵀ Wᵀ = -lᵀ W: the sign sits in ``mask``.  F must be contiguous.
        """
        flat = F.reshape(F.shape[:-3] + (-1,))
        W = flat[..., self.col_cross] * _CROSS_SIGN  # (..., nc, 3, 3)
        t = flat[..., self.col_tail]  # (..., nc, 1, 3)
        lever = p[..., None, :, :] - (t if self.lever_w is None else t * self.lever_w)  # (..., nc, m, 3)
        return (lever @ W) * self.mask


def _chain(skeleton: Skeleton, bones: np.ndarray, local: np.ndarray, free: bool, scale: np.ndarray | None) -> _Chain:
    """A :class:`_Chain` for these items, differentiating the free joints (``free``) or all of them;
    the last few are kept with the skeleton's structure, as a rig is usually solved again and again
    for the same end effectors (dragging a target)."""
    st = _structure(skeleton)
    key = (bones.tobytes(), local.tobytes(), free, None if scale is None else scale.tobytes())
    chain = st.chains.get(key)
    if chain is None:
        if len(st.chains) >= 8:
            st.chains.pop(next(iter(st.chains)))
        chain = st.chains[key] = _Chain(skeleton, bones, local, st.free_q if free else None, scale)
    return chain


def _schedules(parent: np.ndarray) -> tuple[list, list]:
    """Two ways to compose a forest's transforms, as rounds (nodes, the nodes they multiply in).

    jumps   pointer jumping: after round r every node holds the product of its 2^r nearest
            ancestors (log2(depth) rounds, each over most nodes)
    levels  one round per depth (roots first, with no parent), each node times its finished parent
    Rounds are plain slices or ints where the indices allow (a chain), fancy indices otherwise.
    """
    jumps = []
    anc = parent.copy()
    live = np.flatnonzero(anc >= 0)
    while live.size:
        jumps.append(_as_slices(live, anc[live]))
        anc[live] = anc[anc[live]]
        live = live[anc[live] >= 0]
    depth = np.zeros(parent.size, dtype=np.int64)
    for q in range(parent.size):  # parents come first
        if parent[q] >= 0:
            depth[q] = depth[parent[q]] + 1
    levels = []
    for d in range(depth.max(initial=-1) + 1):
        live = np.flatnonzero(depth == d)
        levels.append(_as_slices(live, parent[live]) if d else (_as_slices(live, live)[0], None))
    return jumps, levels


def _as_slices(live: np.ndarray, anc: np.ndarray) -> tuple[object, object]:
    if live.size == 1:
        return int(live[0]), int(anc[0])
    if (np.diff(live) == 1).all() and (np.diff(anc) == 1).all():
        return slice(int(live[0]), int(live[-1]) + 1), slice(int(anc[0]), int(anc[-1]) + 1)
    return live, anc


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
        chain = _Chain(skeleton, b, _tip_items(skeleton, b))
        F = chain.frames(chain.structure.theta(skeleton.xzx.ravel()))
        Jt = chain.jacobian(F, chain.points(F))  # (3n, k, 3) per radian
        return Jt.reshape(3 * n, 3 * b.size).T * _DEG
    if method == "fd":
        a = skeleton.xzx.ravel()
        poses = np.concatenate([a[None], a + FD_STEP * np.eye(3 * n)]).reshape(-1, n, 3)
        x = tips(skeleton, b, T=forward_kinematics(skeleton, poses)).reshape(3 * n + 1, 3 * b.size)
        return ((x[1:] - x[0]) / FD_STEP).T
    raise KinlabValueError(f"method: expected 'analytic' or 'fd', got {method!r}")
