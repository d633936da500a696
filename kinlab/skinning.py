"""Skinning: deform a rest mesh by posed bone transforms.

Rigid (one bone per vertex), linear blend (LBS), and dual quaternion (DQS, Kavan et al. 2007).
Weights ``W`` are ``(n_vertices, n_weights)``, dense or scipy sparse; column ``weight_index[i]``
belongs to bone ``i`` and bones with ``weight_index == -1`` have none.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from ._validate import as_array, as_index_array
from .errors import KinlabWarning, WeightsError
from .rotations import rotation_to_quaternion
from .skeleton import Skeleton

__all__ = [
    "check_weights",
    "dual_quaternion_skinning",
    "lbs_matrix",
    "linear_blend_skinning",
    "rigid_skinning",
    "stack_transforms",
]


def rigid_skinning(V: ArrayLike, skeleton: Skeleton, T: ArrayLike, bone_of_vertex: ArrayLike) -> np.ndarray:
    """Each vertex follows one bone: ``v = T[bone_of_vertex] · v̂``.

    V               (nv, 3) rest positions
    T               (n, 4, 4) posed transforms from :func:`forward_kinematics`
    bone_of_vertex  (nv,) bone index per vertex
    returns         (nv, 3) posed positions
    """
    V = as_array(V, "V", (None, 3))
    T = _check_transforms(skeleton, T)
    bones = as_index_array(bone_of_vertex, "bone_of_vertex", skeleton.n_bones)
    if bones.shape[0] != V.shape[0]:
        raise WeightsError(f"bone_of_vertex: expected {V.shape[0]} entries (one per vertex), got {bones.shape[0]}")
    M = T[bones]
    return np.einsum("vij,vj->vi", M[:, :3, :3], V) + M[:, :3, 3]


def stack_transforms(skeleton: Skeleton, T: ArrayLike) -> np.ndarray:
    """Posed transforms laid out for :func:`lbs_matrix`: ``(4·nw, 3)``.

    Rows ``4w .. 4w+3`` hold ``T[i][:3, :].T`` of the bone ``i`` with ``weight_index[i] == w``
    (zeros for a column no bone uses), so ``lbs_matrix(V, W) @ stack_transforms(skel, T)`` is LBS.
    """
    T = _check_transforms(skeleton, T)
    nw = skeleton.n_weights
    S = np.zeros((nw, 4, 3))
    has = skeleton.weight_index >= 0
    S[skeleton.weight_index[has]] = np.swapaxes(T[has, :3, :], -1, -2)
    return S.reshape(4 * nw, 3)


def lbs_matrix(V: ArrayLike, W: ArrayLike | sp.spmatrix) -> np.ndarray | sp.csr_matrix:
    """The precomputed LBS matrix ``M`` with ``M[j, 4w + c] = W[j, w] · (x_j, y_j, z_j, 1)[c]``.

    V        (nv, 3) rest positions
    W        (nv, nw) weights, dense or sparse
    returns  (nv, 4·nw), sparse CSR when W is sparse; posed vertices are
             ``M @ stack_transforms(skeleton, T)``, (nv, 3)
    """
    V = as_array(V, "V", (None, 3))
    W = _as_weights(W, V.shape[0], None)
    Vh = np.column_stack([V, np.ones(len(V))])
    if sp.issparse(W):
        W = W.tocoo()
        rows = np.repeat(W.row, 4)
        cols = (4 * W.col[:, None] + np.arange(4)).ravel()
        vals = (W.data[:, None] * Vh[W.row]).ravel()
        return sp.csr_matrix((vals, (rows, cols)), shape=(W.shape[0], 4 * W.shape[1]))
    return (W[:, :, None] * Vh[:, None, :]).reshape(len(V), -1)


def linear_blend_skinning(
    V: ArrayLike, skeleton: Skeleton, T: ArrayLike, W: ArrayLike | sp.spmatrix, *, check: bool = True
) -> np.ndarray:
    """Linear blend skinning ``v_j = Σ_i W[j, weight_index[i]] · T[i] · v̂_j``.

    V        (nv, 3) rest positions
    T        (n, 4, 4) posed transforms
    W        (nv, nw) weights with ``nw = skeleton.n_weights``, dense or scipy sparse
    check    validate W's values (see :func:`check_weights`); NaN/inf weights are an error either
             way.  The check costs one extra pass over W while it is in cache (~15% of the time
             for dense W); pass False in a hot loop once the weights are known good
    returns  (nv, 3) posed positions
    """
    V = as_array(V, "V", (None, 3))
    # Dense W is checked for NaN/inf through its row sums below, which the product yields for free.
    W = _as_weights(W, V.shape[0], skeleton.n_weights, finite=sp.issparse(W))
    S = stack_transforms(skeleton, T).reshape(-1, 12)  # (nw, 12): per column, rows of [R | t]ᵀ
    # Blend the transforms first, one BLAS / sparse product that reads W once, then apply them.
    # The extra all-ones row yields each vertex's weight sum for free (for the check and NaN test).
    St = np.ones((13, S.shape[0]))
    St[:12] = S.T
    if sp.issparse(W):
        P = W @ St.T  # (nv, 13) from scipy's sparse x dense product
        wmin = W.data.min(initial=0.0)
        sums = P[:, 12]
        # Row-major blend: a per-vertex einsum beats transposing it for the blocked apply below.
        posed = np.einsum("vck,vc->vk", P[:, :9].reshape(-1, 3, 3), V) + P[:, 9:12]
    else:
        with np.errstate(invalid="ignore", over="ignore"):  # inf weights: reported below
            B = St @ W.T  # (13, nv); this orientation is the fast one for OpenBLAS
        wmin = W.min(initial=0.0) if check else 0.0
        sums = B[12]  # _apply_blended leaves this row alone
        if not np.isfinite(sums).all():
            as_array(W, "W", (None, None))  # W has NaN/inf: this names the entry
        posed = _apply_blended(B, V)
    if check:
        _report_weights(W, wmin, sums)
    return posed


_BLOCK = 4096  # vertices per block in _apply_blended: the block's temporaries stay in L2


def _apply_blended(B: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Posed points (nv, 3) from blended transforms ``B`` (13, nv), row ``3c + i`` = M[i, c].

    Overwrites ``B``.  Works block by block so the few ufunc passes run in cache.
    """
    nv = V.shape[0]
    posed = np.empty((3, nv))
    Bv = B[:12].reshape(4, 3, nv)  # [c, i, j]: column c of vertex j's blended 3x4 matrix
    for a in range(0, nv, _BLOCK):
        Bb = Bv[:, :, a : a + _BLOCK]
        np.multiply(Bb[:3], V[a : a + _BLOCK].T[:, None, :], out=Bb[:3])
        np.add.reduce(Bb, axis=0, out=posed[:, a : a + _BLOCK])
    return posed.T


def dual_quaternion_skinning(
    V: ArrayLike, skeleton: Skeleton, T: ArrayLike, W: ArrayLike | sp.spmatrix, *, check: bool = True
) -> np.ndarray:
    """Dual quaternion skinning: blend the rigid T as unit dual quaternions (Kavan et al. 2007).

    Antipodality is handled per vertex: each bone's quaternion is sign-aligned with that of the
    vertex's most weighted bone before blending.  For one-hot weights this equals rigid skinning.

    V, T, W, check  as :func:`linear_blend_skinning` (T must be rigid)
    returns         (nv, 3) posed positions
    """
    V = as_array(V, "V", (None, 3))
    W = _as_weights(W, V.shape[0], skeleton.n_weights)
    if check:
        check_weights(W)
    T = _check_transforms(skeleton, T)
    nw = skeleton.n_weights
    Tw = np.tile(np.eye(4), (nw, 1, 1))
    has = skeleton.weight_index >= 0
    Tw[skeleton.weight_index[has]] = T[has]
    qr = rotation_to_quaternion(Tw[:, :3, :3])  # (nw, 4) w x y z
    t = Tw[:, :3, 3]
    qd = 0.5 * _qmul(np.column_stack([np.zeros(nw), t]), qr)  # dual part: ½ (0, t) ⊗ q_r
    if sp.issparse(W):
        W = W.tocsr()
        pivot = np.asarray(abs(W).argmax(axis=1)).ravel()
        Wc = W.tocoo()
        sign = np.sign(np.einsum("ij,ij->i", qr[Wc.col], qr[pivot[Wc.row]]))
        sign[sign == 0] = 1.0
        Ws = sp.csr_matrix((Wc.data * sign, (Wc.row, Wc.col)), shape=W.shape)
    else:
        pivot = np.argmax(W, axis=1)
        sign = np.where(qr[pivot] @ qr.T < 0, -1.0, 1.0)  # (nv, nw)
        Ws = W * sign
    br = np.asarray(Ws @ qr)
    bd = np.asarray(Ws @ qd)
    norm = np.linalg.norm(br, axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    br, bd = br / norm, bd / norm
    w, v = br[:, :1], br[:, 1:]
    # Rotate V by br (Rodrigues-style on quaternions), translate by 2 · vec(bd ⊗ conj(br)).
    rotated = V + 2.0 * np.cross(v, np.cross(v, V) + w * V)
    trans = 2.0 * (br[:, :1] * bd[:, 1:] - bd[:, :1] * br[:, 1:] + np.cross(br[:, 1:], bd[:, 1:]))
    return rotated + trans


def check_weights(W: np.ndarray | sp.spmatrix, atol: float = 1e-6) -> None:
    """Negative weights are an error; rows that do not sum to one are a :class:`KinlabWarning`.

    (Rows not summing to one scale the mesh towards the origin, which is sometimes intended.)
    """
    data = W.data if sp.issparse(W) else W
    _report_weights(W, data.min(initial=0.0), np.asarray(W.sum(axis=1)).ravel(), atol)


def _report_weights(W: np.ndarray | sp.spmatrix, wmin: float, sums: np.ndarray, atol: float = 1e-6) -> None:
    """:func:`check_weights` given W's smallest entry and row sums (LBS computes them on the way)."""
    if wmin < -atol:
        if sp.issparse(W):
            Wc = W.tocoo()
            k = int(np.argmin(Wc.data))
            j, c, val = int(Wc.row[k]), int(Wc.col[k]), Wc.data[k]
        else:
            j, c = (int(v) for v in np.unravel_index(np.argmin(W), W.shape))
            val = W[j, c]
        raise WeightsError(f"W[{j}, {c}] = {val:g} is negative; expected weights >= 0")
    off = np.abs(sums - 1.0) > atol
    if off.any():
        j = int(np.argmax(off))
        warnings.warn(
            f"W: {int(off.sum())} of {len(sums)} rows do not sum to 1 (row {j} sums to {sums[j]:.6g}); "
            "normalise them unless the scaling is intended",
            KinlabWarning,
            stacklevel=3,
        )


def _as_weights(W: object, nv: int, nw: int | None, finite: bool = True) -> np.ndarray | sp.csr_matrix:
    if sp.issparse(W):
        W = W.tocsr().astype(np.float64, copy=False)
        if finite and not np.all(np.isfinite(W.data)):
            raise WeightsError("W: NaN or inf among the weights; expected finite numbers")
    else:
        W = as_array(W, "W", (None, None), finite=finite)
    if W.shape[0] != nv:
        raise WeightsError(f"W: expected {nv} rows (one per vertex), got shape {W.shape}")
    if nw is not None and W.shape[1] != nw:
        raise WeightsError(
            f"W: expected {nw} columns (skeleton.n_weights = max(weight_index) + 1), got shape {W.shape}"
        )
    return W


def _check_transforms(skeleton: Skeleton, T: ArrayLike) -> np.ndarray:
    return as_array(T, "T", (skeleton.n_bones, 4, 4))


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of quaternions (w, x, y, z): (..., 4) x (..., 4) -> (..., 4)."""
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    w = aw * bw - np.sum(av * bv, axis=-1, keepdims=True)
    v = aw * bv + bw * av + np.cross(av, bv)
    return np.concatenate([w, v], axis=-1)
