"""The joint-frame engine: one analysis of a skeleton's structure for FK, Jacobians and IK.

Everything here depends on the structure only (parents, rest transforms, joint limits), never on
the pose, so it is built once per skeleton on first use (:func:`engine`) and kept with it: pose
copies (``Skeleton.copy``, ``at``) share it, while pickling and deep copies drop it and rebuild it
when needed.  No input checks: the public functions validate at their boundary.

- :class:`Schedule`: how to compose a forest's transforms ``T[i] = T[parent[i]] · T[i]`` in a few
  batched matmuls, by tree levels or by pointer jumping (ancestor doubling).
- :class:`BonePlan`: forward kinematics of whole bones, for one pose or many.
- :class:`JointStructure` and :class:`Chain`: each bone split into three one-axis joints, whose
  frames give exact Jacobians of chosen end-effector items.
"""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from .rotations import rigid_inverse

if TYPE_CHECKING:
    from .skeleton import Skeleton

__all__ = ["DEG", "BonePlan", "Chain", "Frames", "JointStructure", "Schedule", "engine", "tip_items"]

DEG = np.pi / 180.0
"""Radians per degree."""

Index = int | slice | np.ndarray


def engine(skeleton: Skeleton) -> Frames:
    """The skeleton's :class:`Frames`, built on first use and kept in the skeleton's (private) cache slot."""
    frames = skeleton._frames
    if frames is None:
        frames = Frames(skeleton)
        object.__setattr__(skeleton, "_frames", frames)
    return frames


class Frames:
    """Per-structure data of one skeleton; the parts FK and the Jacobian need are built lazily.

    rest_T, bone_parent, limits   the skeleton's rest transforms, parents and (xzx_min, xzx_max)
    order   (n,) bones parents first, by depth (the skeleton's ``order``); ``pos`` inverts it
    parent  (n,) parents in that order, as positions in it (-1 for roots)
    depth   (n,) depth of each bone in that order (0 for roots)
    """

    CHAINS_KEPT = 8  # recent end-effector sets, see chain()

    def __init__(self, skeleton: Skeleton) -> None:
        self.rest_T, self.bone_parent = skeleton.rest_T, skeleton.parent
        self.limits = skeleton.xzx_min, skeleton.xzx_max
        order = skeleton.order
        self.order = order
        self.pos = np.argsort(order)
        up = skeleton.parent[order]
        self.parent = np.where(up >= 0, self.pos[np.maximum(up, 0)], -1)
        depth = np.zeros(order.size, dtype=np.int64)
        for k, p in enumerate(self.parent.tolist()):  # parents come first
            if p >= 0:
                depth[k] = depth[p] + 1
        self.depth = depth
        self._chains: dict[tuple, Chain] = {}

    @cached_property
    def bones(self) -> BonePlan:
        """Forward kinematics of the bones."""
        return BonePlan(self)

    @cached_property
    def joints(self) -> JointStructure:
        """The three one-axis joints of every bone (for Jacobians and IK)."""
        return JointStructure(self)

    def chain(self, bones: np.ndarray, local: np.ndarray, free: bool = False, scale: np.ndarray | None = None) -> Chain:
        """A :class:`Chain` for these items, differentiating the free joints (``free``) or all of them.

        The last few are kept, as a rig is usually solved again and again for the same end
        effectors (dragging a target).
        """
        key = (bones.tobytes(), local.tobytes(), free, None if scale is None else scale.tobytes())
        chain = self._chains.get(key)
        if chain is None:
            if len(self._chains) >= self.CHAINS_KEPT:
                self._chains.pop(next(iter(self._chains)))
            joints = self.joints
            chain = self._chains[key] = Chain(joints, bones, local, joints.free_q if free else None, scale)
        return chain


class Schedule:
    """Two ways to compose a forest's transforms, as rounds ``T[nodes] = T[parents] @ T[nodes]``.

    parent  (m,) parents first (-1 for roots)
    jumps   pointer jumping: after round r every node holds the product of its 2^r nearest
            ancestors (log2(depth) rounds over most nodes, ~m·log2(depth) products)
    levels  one round per depth, each node times its finished parent (m products); the first
            round holds the roots, with ``None`` for parents
    Indices are ints, slices (a view, not a gather) or index arrays, whichever fits.
    """

    def __init__(self, parent: np.ndarray, depth: np.ndarray) -> None:
        self.jumps: list[tuple[Index, Index]] = []
        self.jump_work = 0
        anc = parent.copy()
        live = np.flatnonzero(anc >= 0)
        while live.size:
            self.jumps.append((_index(live), _index(anc[live])))
            self.jump_work += live.size
            anc[live] = anc[anc[live]]
            live = live[anc[live] >= 0]
        self.levels: list[tuple[Index, Index | None]] = []
        for d in range(int(depth.max(initial=-1)) + 1):
            live = np.flatnonzero(depth == d)
            self.levels.append((_index(live), _index(parent[live]) if d else None))
        self.level_work = int((parent >= 0).sum())


def _index(index: np.ndarray) -> Index:
    """One index as an int, a run of consecutive indices as a slice, else the indices."""
    if index.size == 1:
        return int(index[0])
    if index.size and index[-1] - index[0] == index.size - 1 and (np.diff(index) == 1).all():
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


# ----------------------------------------------------------------------------------------------
# Forward kinematics of whole bones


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
# constant monomial q = (0, 0, 0) = 1 (first), which carries the rest translation in BonePlan.K.
_X, _Z = _axis_terms(0), _axis_terms(2)
_E = np.einsum("cij,bjk,akl->abcil", _X, _Z, _X).reshape(27, 3, 3)
_MONOMIALS = np.flatnonzero((np.abs(_E).sum(axis=(1, 2)) > 0) | (np.arange(27) == 0))
_MA, _MB, _MC = np.unravel_index(_MONOMIALS, (3, 3, 3))


class BonePlan:
    """Posed bone transforms ``T[i] = T[parent[i]] · rest_T[i] · R(xzx[i]) · rest_T[i]⁻¹``.

    Bones are handled in depth order (``perm``, None when that is the given order; ``inv`` undoes
    it), so that each tree level is one contiguous range.
    ``K`` (n, q, 12): bone perm[k]'s local 3x4 transform is ``monomials @ K[k]`` (see
    :meth:`local_transforms`).  Of the two :class:`Schedule` s, :meth:`rounds` picks the cheaper:
    levels for many poses, whose work dwarfs the per-round overhead; jumps for one pose of a deep chain.
    """

    # One round's Python/numpy overhead, in units of one batched 4x4 product (measured, roughly).
    STEP_COST = 100

    def __init__(self, frames: Frames) -> None:
        identity = bool((frames.order == np.arange(frames.order.size)).all())
        self.perm = None if identity else frames.order
        self.inv = None if identity else frames.pos
        rest = frames.rest_T[frames.order]
        Q, t = rest[:, :3, :3], rest[:, :3, 3]
        QEQ = np.einsum("nij,qjk,nlk->nqil", Q, _E[_MONOMIALS], Q)  # (n, q, 3, 3): Q E Qᵀ
        K = np.concatenate([QEQ, -np.einsum("nqij,nj->nqi", QEQ, t)[..., None]], axis=-1)  # [QEQᵀ | -QEQᵀ t]
        K[:, 0, :, 3] += t  # the constant monomial
        self.K = K.reshape(len(rest), len(_MONOMIALS), 12)
        self.schedule = Schedule(frames.parent, frames.depth)

    def rounds(self, poses: int) -> list[tuple[Index, Index]]:
        """The cheaper schedule's rounds for ``poses`` poses at once (roots, which wait for
        nothing, left out)."""
        s = self.schedule
        jump = len(s.jumps) * self.STEP_COST + s.jump_work * poses
        level = (len(s.levels) - 1) * self.STEP_COST + s.level_work * poses
        return s.jumps if jump < level else s.levels[1:]

    def compose(self, a: np.ndarray) -> np.ndarray:
        """Posed transforms for poses ``a`` (P, n, 3) in degrees: bone-major (n, P, 4, 4), given bone order.

        Bone-major, bones in depth order: each bone's poses are one contiguous block and each
        tree level one contiguous range.
        """
        a = np.moveaxis(a, 1, 0)
        T = self.local_transforms(a if self.perm is None else a[self.perm])
        for dst, src in self.rounds(T.shape[1]):
            T[dst] = T[src] @ T[dst]
        return T if self.perm is None else T[self.inv]

    def local_transforms(self, a: np.ndarray) -> np.ndarray:
        """``rest_T[i] · R(a[i, p]) · rest_T[i]⁻¹`` for bone-major angles ``a`` (n, P, 3), depth order: (n, P, 4, 4).

        The top 3x4 block is linear in the monomials of (1, cos, sin) of the three angles, so one
        product with the precomputed ``K`` (a BLAS call per bone) replaces building R and two
        matrix products per bone and pose.
        """
        r = np.deg2rad(np.moveaxis(a, -1, 0))  # (3, n, P): contiguous per angle
        u = np.empty((3,) + r.shape)  # [(1, cos, sin), angle k, n, P]
        u[0] = 1.0
        np.cos(r, out=u[1])
        np.sin(r, out=u[2])
        # (u1 ⊗ u2) first: 9 products, then one gather of the q used pairs (the same products, in
        # the same order, as gathering u1[a], u2[b], u3[c] separately, with one gather of q instead of two).
        m = (u[:, None, 0] * u[None, :, 1])[_MA, _MB] * u[_MC, 2]  # (q, n, P)
        T = np.empty(a.shape[:-1] + (4, 4))
        T[..., :3, :] = (m.transpose(1, 2, 0) @ self.K).reshape(a.shape[:-1] + (3, 4))
        T[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
        return T


# ----------------------------------------------------------------------------------------------
# One-axis joints, their frames and exact Jacobians


def _rotation_parts(axis: int) -> np.ndarray:
    """(3, 4, 4) P, C, S with ``Rot(axis, θ) = P + cos θ · C + sin θ · S`` (homogeneous)."""
    P, C, S = np.zeros((3, 4, 4))
    P[:3, :3] = _axis_terms(axis)[0]
    P[3, 3] = 1.0
    C[:3, :3], S[:3, :3] = _axis_terms(axis)[1:]
    return np.stack([P, C, S])


_PARTS = np.stack([_rotation_parts(0), _rotation_parts(2)])  # about x, about z
# Cross matrix [w]× as a gather from a 4x4 frame whose column ``axis`` holds w (entry 12, the
# frame's bottom-left, is always 0) and a sign pattern: [w]× = frame.flat[_CROSS[axis]] * _CROSS_SIGN.
_CROSS = np.array([[[12, 8 + a, 4 + a], [8 + a, 12, a], [4 + a, a, 12]] for a in range(3)])
_CROSS_SIGN = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])


class JointStructure:
    """What joint frames and Jacobians need from a skeleton, independent of pose and end effectors.

    Each bone's ``R(θ) = Rx(θ3)·Rz(θ2)·Rx(θ1)`` is split into three one-axis *virtual joints*
    (θ3 nearest the parent, carrying the rest offset ``rest_T[parent]⁻¹ · rest_T[j]``, then θ2,
    then θ1), laid out parents first.  The posed frame of virtual joint ``q`` is
    ``F_q = F_parent(q) · (A0_q + cos θ_q · A1_q + sin θ_q · A2_q)``; the last of a bone's three
    is the bone's frame ``T · rest_T``.  A joint's world axis is a fixed column of its own frame.
    """

    def __init__(self, frames: Frames) -> None:
        parent, rest, order = frames.bone_parent, frames.rest_T, frames.order
        n = order.size
        self.pos = frames.pos  # pos[j]: place of bone j in the parents-first order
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
        vparent[first] = np.where(frames.parent >= 0, 3 * frames.parent + 2, -1)
        parts = _PARTS[self.z_axis.astype(int)]  # (3n, 3, 4, 4)
        parts[first] = offset[self.bone_of_q[first]][:, None] @ parts[first]
        self.A0, self.A1, self.A2 = (np.ascontiguousarray(parts[:, i]) for i in range(3))
        schedule = Schedule(vparent, (3 * frames.depth[:, None] + np.arange(3)).ravel())
        self.jumps = schedule.jumps
        # Level by level, a joint's frame is its base (the parent's frame, times the rest offset
        # for a bone's first joint) with two columns turned: j, k = 1, 2 about x and 0, 1 about z.
        self.levels = []
        for live, anc in schedule.levels:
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
        self.q_lo, self.q_hi = (self.theta(lim.ravel()) for lim in frames.limits)
        self.free_q = np.flatnonzero(self.q_lo < self.q_hi)

    def theta(self, a: np.ndarray) -> np.ndarray:
        """Stacked poses (..., 3n) in degrees -> virtual-joint angles (..., 3n) in radians."""
        return a[..., self.angle_of_q] * DEG

    def pose(self, theta: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`theta`: (..., 3n) radians -> stacked poses (..., 3n) in degrees."""
        return theta[..., self.q_of_angle] / DEG


class Chain:
    """A skeleton's joints and a set of end-effector items, prepared once for many fast evaluations.

    Works on ``theta``: the pose as virtual-joint angles in radians, ``(..., 3n)`` in the order of
    :class:`JointStructure` (see :meth:`JointStructure.theta`).

    items    (m,) bones and (m, 4) homogeneous canonical points (w = 1, e.g. tips) or
             directions (w = 0, e.g. the bone's x-axis) whose posed values are differentiated
    col_q    virtual joints to differentiate (default all, in the stacked pose's order)
    scale    (m,) factor on each item's Jacobian rows (the solver's sqrt weights); default 1
    """

    BATCH_LEVELS = 48  # from this many poses on, compose level by level (fewer flops, more numpy calls)

    def __init__(
        self,
        structure: JointStructure,
        bones: np.ndarray,
        local: np.ndarray,
        col_q: np.ndarray | None = None,
        scale: np.ndarray | None = None,
    ) -> None:
        st = self.structure = structure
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
        if theta.ndim > 1 and theta.shape[0] >= self.BATCH_LEVELS:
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


def tip_items(skeleton: Skeleton, b: np.ndarray) -> np.ndarray:
    """Canonical homogeneous tips (length, 0, 0, 1) of bones ``b``: (k, 4)."""
    local = np.zeros((b.size, 4))
    local[:, 0] = skeleton.length[b]
    local[:, 3] = 1.0
    return local
