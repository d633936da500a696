"""Skinning: deform a rest mesh by posed bone transforms.

Rigid (one bone per vertex), linear blend (LBS), and dual quaternion (DQS, Kavan et al. 2007).
Weights ``W`` are ``(n_vertices, n_weights)``, dense or scipy sparse; column ``weight_index[i]``
belongs to bone ``i`` and bones with ``weight_index == -1`` have none.  Weights are used as given:
negative entries (bounded biharmonic weights carry tiny ones) and rows that do not sum to one are
not clipped nor renormalised, only reported with a :class:`KinlabWarning`; NaN/inf are errors.

For animation, :class:`SkinBinding` prepares a mesh and its weights once (validated, laid out for
the product), so that each frame costs only the product: ``skin.deform(T, method)``, with the
method named in :data:`SKINNING_METHODS` ("lbs", "dqs") and, on request, the posed normals.  The
one-call functions (:func:`linear_blend_skinning`, :func:`dual_quaternion_skinning`) bind without
copying, per call.  :func:`influences` is the one rule for keeping each vertex's k strongest
weights (pruning, glTF, the browser view).

With numba installed (the ``fast`` extra), LBS runs compiled loops that read each weight once and
keep the blends in registers, in parallel over blocks of vertices: a binding's own dense copy is
laid out (n_weights, n_vertices) so that the loop runs in SIMD across vertices, its sparse copy
with few non-zeros per row as fixed-width rows; weights used as given are read row by row.  They
are compiled on first use and cached on disk.  ``KINLAB_NO_NUMBA=1`` in the environment, read
when a binding is made, keeps to numpy and scipy, whose results agree with the loops' to rounding.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from ._numba import kernels
from ._validate import as_array, as_index_array
from .errors import KinlabValueError, WeightsError, warn
from .rotations import quaternion_multiply, rotation_to_quaternion
from .skeleton import Skeleton

__all__ = [
    "SKINNING_METHODS",
    "SkinBinding",
    "check_weights",
    "dual_quaternion_skinning",
    "influences",
    "lbs_matrix",
    "linear_blend_skinning",
    "rigid_skinning",
    "stack_transforms",
    "vertex_normals",
]


def rigid_skinning(V: ArrayLike, skeleton: Skeleton, T: ArrayLike, bone_of_vertex: ArrayLike) -> np.ndarray:
    """Each vertex follows one bone: ``v = T[bone_of_vertex] · v̂``.

    V               (nv, 3) rest positions
    T               (n, 4, 4) posed transforms from :func:`forward_kinematics`
    bone_of_vertex  (nv,) bone index per vertex
    returns         (nv, 3) posed positions
    """
    V = as_array(V, "V", (None, 3))
    T = as_array(T, "T", (skeleton.n_bones, 4, 4))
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
    T = as_array(T, "T", (skeleton.n_bones, 4, 4))
    return _stack(T, skeleton.weight_index, skeleton.n_weights)


def lbs_matrix(V: ArrayLike, W: ArrayLike | sp.spmatrix) -> np.ndarray | sp.csr_matrix:
    """The precomputed LBS matrix ``M`` with ``M[j, 4w + c] = W[j, w] · (x_j, y_j, z_j, 1)[c]``.

    V        (nv, 3) rest positions
    W        (nv, nw) weights, dense or sparse
    returns  (nv, 4·nw), sparse CSR when W is sparse; posed vertices are
             ``M @ stack_transforms(skeleton, T)``, (nv, 3)
    """
    V = as_array(V, "V", (None, 3))
    W = _as_weights(W, V.shape[0], None)
    if sp.issparse(W):
        return _expanded_csr(V, W)
    Vh = np.column_stack([V, np.ones(len(V))])
    return (W[:, :, None] * Vh[:, None, :]).reshape(len(V), -1)


_BLOCK = 2048  # vertices per block of the dense numpy product: its (13, block) blend stays in L2


class SkinBinding:
    """A rest mesh bound to its skinning weights, prepared once; then each frame is one product.

    Validates the vertices and weights once, lays them out for the product and resolves which
    weights column each bone drives, so that :meth:`deform` only checks the (n, 4, 4) transforms
    and multiplies.  Use it when the same mesh is skinned in many poses::

        skin = kl.SkinBinding(rig.vertices, rig.weights, rig.skeleton.weight_index, faces=rig.faces)
        for pose in poses:
            V, N = skin.deform(kl.forward_kinematics(rig.skeleton, pose), "dqs", normals=True)

    vertices      (nv, 3) rest positions
    weights       (nv, nw) weights, dense or scipy sparse, used as given (see the module docstring)
    weight_index  (n,) the weights column of each bone (-1: none), e.g. ``skeleton.weight_index``;
                  ``nw`` must be ``max(weight_index) + 1``.  Default: bone ``i`` uses column ``i``
    faces         (nf, 3) triangles, for ``deform(..., normals=True)``: the rest normals are
                  :func:`vertex_normals` of them (their winding decides the side)
    sparse        store the weights sparse (True) or dense (False); default: as given.  Sparse
                  pays when rows have few non-zeros (e.g. 4, after :func:`prune`) among many columns
    check         report negative weights and rows not summing to one (KinlabWarning); NaN/inf
                  weights and wrong shapes are errors either way
    copy          copy the inputs into the layout of the fastest product (default).  False keeps
                  views of them: nothing copied or precomputed, so the binding is cheaper to make
                  (what the one-call functions use); do not change the inputs while it is in use,
                  and expect its warnings from the first product
    threads       threads of the compiled LBS loops (default: all that numba may start, i.e.
                  ``NUMBA_NUM_THREADS``); 1 leaves the other cores to other work

    Attributes: ``vertices`` (nv, 3), ``weights`` (nv, nw), ``weight_index`` (n,), ``faces``
    (nf, 3) or None, ``sparse``, ``n_vertices``, ``n_bones``, ``n_weights``, ``backend`` (what runs
    LBS: ``"numba"``, compiled loops over the weights in parallel, or ``"numpy"``: BLAS for dense
    weights, scipy for sparse ones), ``threads`` (the compiled loops' threads; 1 for numpy).
    """

    def __init__(
        self,
        vertices: ArrayLike,
        weights: ArrayLike | sp.spmatrix,
        weight_index: ArrayLike | None = None,
        *,
        faces: ArrayLike | None = None,
        sparse: bool | None = None,
        check: bool = True,
        copy: bool = True,
        threads: int | None = None,
    ) -> None:
        V = as_array(vertices, "V", (None, 3))
        W = _as_weights(weights, V.shape[0], None, finite=False)
        self.weight_index = _weight_index(weight_index, W.shape[1])
        self.faces = None if faces is None else _check_faces(faces, V.shape[0])
        converted = sparse is not None and sparse != sp.issparse(W)
        if converted:
            W = sp.csr_matrix(W) if sparse else W.toarray()
        # Without copies, the first product checks W: it yields the row sums for free (one pass fewer).
        self._unchecked = None if copy else check
        if copy:
            _report_weights(W, check)
        self.vertices = V.copy() if copy else V
        self.n_weights = W.shape[1]
        self.sparse = sp.issparse(W)
        self._pivot = self._row = self._rest_normals = None  # built on first use
        self._kernels = kernels("_kernels")
        self.threads = _thread_count(threads, self._kernels)
        self._M = self._Wt = self._ell = None
        if self.sparse:
            if copy and not converted:
                W = W.copy()
                W.sum_duplicates()
            self._W = W
            if copy and self._kernels is not None:
                self._ell = _fixed_width(W)
            # Without numba: LBS as one sparse product with the vertex folded in (lbs_matrix), 4 entries
            # per weight, which costs ~5 products to build, so only a binding that keeps its copies has it.
            if copy and self._kernels is None:
                self._M = _expanded_csr(V, W)
        elif copy or self._kernels is None:
            # (nw, nv): both the compiled loop (vectorised across vertices) and the BLAS product read
            # W in long contiguous rows, block by block.
            self._Wt = np.array(W.T, order="C") if copy else W.T
            self._W = self._Wt.T
            if self._kernels is None:
                self._Vt = np.ascontiguousarray(V.T)
        else:
            self._W = W  # as given: the compiled loop reads each row once (in sequence when C-ordered)

    @property
    def n_vertices(self) -> int:
        return self.vertices.shape[0]

    @property
    def n_bones(self) -> int:
        return self.weight_index.shape[0]

    @property
    def backend(self) -> str:
        return "numpy" if self._kernels is None else "numba"

    @property
    def weights(self) -> np.ndarray | sp.csr_matrix:
        """The (nv, nw) weights (read-only view for dense storage)."""
        if self.sparse:
            return self._W
        W = self._W.view()
        W.flags.writeable = False
        return W

    @property
    def rest_normals(self) -> np.ndarray:
        """(nv, 3) unit rest normals: :func:`vertex_normals` of ``faces``."""
        if self.faces is None:
            raise KinlabValueError(
                "normals: this SkinBinding has no faces; pass faces=(nf, 3) triangles when making it"
            )
        if self._rest_normals is None:
            self._rest_normals = vertex_normals(self.vertices, self.faces)
        return self._rest_normals

    def __repr__(self) -> str:
        kind = f"sparse, {self._W.nnz} non-zeros" if self.sparse else "dense"
        return f"SkinBinding({self.n_vertices} vertices, {self.n_bones} bones, {self.n_weights} weight columns, {kind})"

    def deform(
        self, T: ArrayLike, method: str = "lbs", normals: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """The posed mesh: its positions, and with ``normals`` its unit normals, by ``method``.

        T        (n, 4, 4) posed transforms (from :func:`forward_kinematics`; rigid for "dqs")
        method   a name in :data:`SKINNING_METHODS`: "lbs" (linear blend) or "dqs" (dual quaternion)
        normals  also return the posed normals: the rest normals (see ``faces``) turned by each
                 vertex's blended rotation, as the browser view's shader does, made unit length
        returns  (nv, 3) positions, or (positions, normals) with ``normals``
        """
        skin = SKINNING_METHODS.get(method) if isinstance(method, str) else None
        if skin is None:
            raise KinlabValueError(f"method: expected one of {list(SKINNING_METHODS)}, got {method!r}")
        T = as_array(T, "T", (self.n_bones, 4, 4))
        P, N = skin(self, T, self.rest_normals if normals else None)
        self._report_first()  # for a method that did not check the weights itself
        if not normals:
            return P
        return P, N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)

    def lbs(self, T: ArrayLike) -> np.ndarray:
        """Linear blend skinning ``v_j = Σ_i W[j, weight_index[i]] · T[i] · v̂_j``: ``deform(T, "lbs")``.

        T        (n, 4, 4) posed transforms (from :func:`forward_kinematics`)
        returns  (nv, 3) posed positions
        """
        return self.deform(T, "lbs")

    def dqs(self, T: ArrayLike) -> np.ndarray:
        """Dual quaternion skinning (Kavan et al. 2007): ``deform(T, "dqs")``.

        T        (n, 4, 4) rigid posed transforms
        returns  (nv, 3) posed positions
        """
        return self.deform(T, "dqs")

    def _report_first(self, row_sums: np.ndarray | None = None, row_mins: np.ndarray | None = None) -> None:
        """A binding made without copies checks its weights at its first product (with the row
        sums and minima, (nv,) each, when the product yielded them)."""
        if self._unchecked is not None:
            _report_weights(self.weights, self._unchecked, row_sums=row_sums, row_mins=row_mins)
            self._unchecked = None


def _linear_blend(skin: SkinBinding, T: np.ndarray, N: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """LBS ``v_j = Σ_i W[j, weight_index[i]] · T[i] · v̂_j``; normals turned by the blended 3x3."""
    S = _stack(T, skin.weight_index, skin.n_weights).reshape(-1, 12)  # (nw, 12)
    checking = skin._unchecked is not None  # the first product yields the row sums for the check
    if skin._kernels is not None:
        nv = skin.n_vertices
        posed, normals = np.empty((nv, 3)), None if N is None else np.empty((nv, 3))
        sums, mins = (np.empty(nv), np.empty(nv)) if checking else (None, None)  # None: compiled without
        kernels, V = skin._kernels, skin.vertices
        if skin._ell is not None:
            kernel, args = kernels.lbs_ell, (*skin._ell, S, V, N, posed, normals)
        elif skin.sparse:
            W = skin._W
            kernel, args = kernels.lbs_csr, (W.indptr, W.indices, W.data, S, V, N, posed, normals, sums, mins)
        elif skin._Wt is not None:
            kernel, args = kernels.lbs_columns, (skin._Wt, S, V, N, posed, normals)
        else:
            kernel, args = kernels.lbs_dense, (skin._W, S, V, N, posed, normals, sums, mins)
        kernels.run(kernel, skin.threads, *args)
        if checking:
            skin._report_first(sums, mins)
        return posed, normals
    if skin._M is not None and N is None:
        return skin._M @ S.reshape(-1, 3), None
    # A 13th column of ones makes the blend yield each row's weight sum, for the first check.
    X = np.ones((skin.n_weights, 13))
    X[:, :12] = S
    with np.errstate(invalid="ignore", over="ignore"):  # NaN/inf weights: named by the check
        if skin.sparse:  # blend the 3x4 matrices, then apply them
            P = skin._W @ X
            sums = P[:, 12]
            P = P[:, :12].reshape(-1, 4, 3)
            posed = np.einsum("vck,vc->vk", P[:, :3], skin.vertices) + P[:, 3]
            normals = None if N is None else np.einsum("vck,vc->vk", P[:, :3], N)
        else:
            sums = np.empty(skin.n_vertices) if checking else None
            Nt = None if N is None else np.ascontiguousarray(N.T)
            posed, normals = _blend_and_apply(np.ascontiguousarray(X.T), skin._Wt, skin._Vt, sums, Nt)
    if checking:
        skin._report_first(sums)
    return posed, normals


def _dual_quaternion(skin: SkinBinding, T: np.ndarray, N: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """DQS: blend the rigid ``T`` as unit dual quaternions (Kavan et al. 2007); normals turned by the blend.

    Antipodality is handled per vertex: each bone's quaternion is sign-aligned with that of the
    vertex's strongest influence (:func:`influences`' first) before blending.  For one-hot weights
    this equals rigid skinning.
    """
    skin._report_first()  # before the pivot is chosen: NaN weights are named as such
    nw = skin.n_weights
    Tw = np.tile(np.eye(4), (nw, 1, 1))
    has = skin.weight_index >= 0
    Tw[skin.weight_index[has]] = T[has]
    qr = rotation_to_quaternion(Tw[:, :3, :3])  # (nw, 4) w x y z
    qd = 0.5 * quaternion_multiply(np.column_stack([np.zeros(nw), Tw[:, :3, 3]]), qr)  # ½ (0, t) ⊗ q_r
    Q = np.column_stack([qr, qd])  # (nw, 8)
    flip = np.where(qr @ qr.T < 0, -1.0, 1.0)  # flip[p, w]: align column w's sign with pivot column p's
    W = skin.weights
    if skin._pivot is None:
        skin._pivot = influences(W, None, 1)[0][:, 0]
        if skin.sparse:
            skin._row = np.repeat(np.arange(skin.n_vertices), np.diff(W.indptr))
    if skin.sparse:
        data = W.data * flip[skin._pivot[skin._row], W.indices]
        blended = sp.csr_matrix((data, W.indices, W.indptr), shape=W.shape) @ Q
    else:
        blended = (W * flip[skin._pivot]) @ Q
    br, bd = blended[:, :4], blended[:, 4:]
    norm = np.linalg.norm(br, axis=1, keepdims=True)
    norm[norm == 0] = 1.0  # a vertex without weights stays where it is
    br, bd = br / norm, bd / norm
    w, v = br[:, :1], br[:, 1:]
    V = skin.vertices
    # Rotate V by br (Rodrigues-style on quaternions), translate by 2 · vec(bd ⊗ conj(br)).
    rotated = V + 2.0 * np.cross(v, np.cross(v, V) + w * V)
    trans = 2.0 * (w * bd[:, 1:] - bd[:, :1] * v + np.cross(v, bd[:, 1:]))
    normals = None if N is None else N + 2.0 * np.cross(v, np.cross(v, N) + w * N)
    return rotated + trans, normals


# The skinning methods by name: f(binding, T (n, 4, 4) validated, rest normals (nv, 3) or None)
# -> (positions (nv, 3), normals (nv, 3) or None; any length, deform makes them unit).  Each
# has a GLSL twin in js/src/shaders.js (klSkin), so that the browser view draws the same mesh.
SkinningMethod = Callable[[SkinBinding, np.ndarray, "np.ndarray | None"], "tuple[np.ndarray, np.ndarray | None]"]
SKINNING_METHODS: dict[str, SkinningMethod] = {"lbs": _linear_blend, "dqs": _dual_quaternion}


def influences(
    W: ArrayLike | sp.spmatrix,
    weight_index: ArrayLike | None = None,
    k: int | None = None,
    *,
    locked: ArrayLike | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` strongest influences of each vertex: the one rule for "keep the k largest weights".

    Strength is ``|W|`` (weights are used as given, negative ones too, and never renormalised
    here); ties go to the lower column.  Pruning (:func:`kinlab.prune`), the glTF writer and the
    browser view's skinning attributes all call this, so that they keep the same weights.

    W             (nv, nw) weights, dense or scipy sparse (made dense here)
    weight_index  (n,) the weights column of each bone (-1: none), as :class:`SkinBinding`;
                  default bone ``i`` is column ``i``.  Columns no bone uses are never chosen
    k             influences per vertex (>= 1); default the most non-zero weights any vertex has
    locked        columns ranked before every other (when non-zero): what :func:`kinlab.prune`
                  never removes
    returns       bones (nv, k) int64 bone indices and weights (nv, k) float64, strongest first;
                  a vertex with fewer than ``k`` non-zero weights fills its last slots with bone 0
                  and weight 0 (what glTF and the GPU attributes expect)
    """
    W = _as_weights(W, None, None)
    W = W.toarray() if sp.issparse(W) else W
    cols = _weight_index(weight_index, W.shape[1])
    bone_of_column = np.full(W.shape[1], -1)
    has = cols >= 0
    bone_of_column[cols[has]] = np.flatnonzero(has)
    usable = (W != 0) & (bone_of_column >= 0)
    if k is None:
        k = max(int(usable.sum(axis=1).max(initial=0)), 1)
    k = int(as_array(k, "k", (), dtype=np.int64))
    if k < 1:
        raise KinlabValueError(f"k: expected at least 1 influence per vertex, got {k}")
    score = np.where(usable, np.abs(W), -1.0)  # unusable entries rank last
    if locked is not None:
        lock = np.zeros(W.shape[1], bool)
        lock[as_index_array(locked, "locked", W.shape[1])] = True
        score[usable & lock] = np.inf
    if k == 1:  # the DQS pivot, per binding: argmax's first maximum is the stable sort's first
        order = np.argmax(score, axis=1)[:, None]
    else:
        order = np.argsort(-score, axis=1, kind="stable")[:, :k]  # (nv, min(k, nw))
    kept = np.take_along_axis(usable, order, axis=1)
    bones = np.zeros((len(W), k), np.int64)
    weights = np.zeros((len(W), k))
    bones[:, : order.shape[1]] = np.where(kept, bone_of_column[order], 0)
    weights[:, : order.shape[1]] = np.where(kept, np.take_along_axis(W, order, axis=1), 0.0)
    return bones, weights


def vertex_normals(V: ArrayLike, F: ArrayLike) -> np.ndarray:
    """Area-weighted unit vertex normals of the triangles ``F``, (nv, 3), without a loop over faces.

    V  (nv, 3) positions; F  (nf, 3) vertex indices, counter-clockwise seen from the normals' side.
    A vertex in no triangle (or only in degenerate ones) gets (0, 0, 0).
    """
    V = np.asarray(V, float)
    F = np.asarray(F)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # (nf, 3), length = 2·area
    N = np.zeros_like(V)
    for c in range(3):
        N[:, c] = np.bincount(F.ravel(), weights=np.repeat(fn[:, c], 3), minlength=len(V))
    return N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)


def _check_faces(F: ArrayLike, nv: int) -> np.ndarray:
    F = as_array(F, "faces", (None, 3), dtype=np.int64)
    as_index_array(F.ravel(), "faces (flattened)", nv)
    return F


def _thread_count(threads: int | None, kernels) -> int:
    """The kernels' thread count (1 for numpy, which leaves threads to BLAS); ``threads`` validated either way."""
    most = 1 if kernels is None else kernels.max_threads()
    if threads is None:
        return most
    n = int(as_array(threads, "threads", (), dtype=np.int64))
    if n < 1 or (kernels is not None and n > most):
        raise KinlabValueError(f"threads: expected 1 to {kernels.max_threads() if kernels else 'any'}, got {n}")
    return min(n, most)


def _blend_and_apply(
    X: np.ndarray, Wt: np.ndarray, Vt: np.ndarray, sums: np.ndarray | None = None, Nt: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """LBS from the stacked transforms ``X`` (13, nw), weights ``Wt`` (nw, nv), vertices ``Vt`` (3, nv).

    Row ``3c + r`` of ``X @ Wt`` is entry ``[r, c]`` of every vertex's blended 3x4 matrix, row 12
    (X's row of ones) its weight sum, written to ``sums`` (nv,) if given.  Block by block, so that
    blend and apply run in cache and no (nv, 12) temporary is made.  With the rest normals ``Nt``
    (3, nv), also the normals turned by the blended 3x3.
    returns  (nv, 3) positions, (nv, 3) normals or None
    """
    nv = Vt.shape[1]
    X = X if sums is not None else X[:12]
    posed = np.empty((3, nv))
    normals = None if Nt is None else np.empty((3, nv))
    buf = np.empty((X.shape[0], min(_BLOCK, nv)))
    for a in range(0, nv, _BLOCK):
        b = min(a + _BLOCK, nv)
        B = np.matmul(X, Wt[:, a:b], out=buf[:, : b - a])
        if sums is not None:
            sums[a:b] = B[12]
        M = B[:12].reshape(4, 3, b - a)  # [c, r, vertex]
        if Nt is not None:
            np.einsum("crv,cv->rv", M[:3], Nt[:, a:b], out=normals[:, a:b])
        np.multiply(M[:3], Vt[:, None, a:b], out=M[:3])
        np.add.reduce(M, axis=0, out=posed[:, a:b])
    return posed.T, None if normals is None else normals.T


def _expanded_csr(V: np.ndarray, W: sp.csr_matrix) -> sp.csr_matrix:
    """``lbs_matrix`` of sparse W, built straight in CSR form: entry (j, w) becomes 4 entries."""
    Vh = np.column_stack([V, np.ones(len(V))])
    rows = np.repeat(np.arange(W.shape[0]), np.diff(W.indptr))
    data = (W.data[:, None] * Vh[rows]).ravel()
    indices = (4 * W.indices[:, None] + np.arange(4, dtype=W.indices.dtype)).ravel()
    return sp.csr_matrix((data, indices, 4 * W.indptr), shape=(W.shape[0], 4 * W.shape[1]))


def _fixed_width(W: sp.csr_matrix, padding: float = 0.25) -> tuple[np.ndarray, np.ndarray] | None:
    """W's rows as fixed-width arrays, (nv, k) columns and (nv, k) weights with k the longest row,
    padded with zero weights on column 0 (the compiled loop runs them ~1.2x faster than CSR); None
    when padding would add more than ``padding`` of W's stored entries (then the loop reads CSR)."""
    counts = np.diff(W.indptr)
    k = int(counts.max(initial=0))
    if k * W.shape[0] > (1 + padding) * W.nnz:
        return None
    rows = np.repeat(np.arange(W.shape[0]), counts)
    slot = np.arange(W.nnz) - W.indptr[rows]  # position of each entry within its row
    columns = np.zeros((W.shape[0], k), W.indices.dtype)
    weights = np.zeros((W.shape[0], k))
    columns[rows, slot] = W.indices
    weights[rows, slot] = W.data
    return columns, weights


def _stack(T: np.ndarray, weight_index: np.ndarray, nw: int) -> np.ndarray:
    """(4·nw, 3): rows ``4w .. 4w+3`` are ``T[i][:3, :].T`` for the bone ``i`` of column ``w``."""
    S = np.zeros((nw, 4, 3))
    has = weight_index >= 0
    S[weight_index[has]] = np.swapaxes(T[has, :3, :], -1, -2)
    return S.reshape(4 * nw, 3)


def linear_blend_skinning(
    V: ArrayLike, skeleton: Skeleton, T: ArrayLike, W: ArrayLike | sp.spmatrix, *, check: bool = True
) -> np.ndarray:
    """Linear blend skinning ``v_j = Σ_i W[j, weight_index[i]] · T[i] · v̂_j``, weights as given.

    V        (nv, 3) rest positions
    T        (n, 4, 4) posed transforms
    W        (nv, nw) weights with ``nw = skeleton.n_weights``, dense or scipy sparse
    check    report negative weights and rows not summing to one (KinlabWarning); NaN/inf weights
             are an error either way
    returns  (nv, 3) posed positions

    Each call validates and prepares W; to skin one mesh in many poses, make a
    :class:`SkinBinding` once and call its ``lbs`` per pose.
    """
    return _bind(V, skeleton, W, check).lbs(T)


def dual_quaternion_skinning(
    V: ArrayLike, skeleton: Skeleton, T: ArrayLike, W: ArrayLike | sp.spmatrix, *, check: bool = True
) -> np.ndarray:
    """Dual quaternion skinning: blend the rigid T as unit dual quaternions (Kavan et al. 2007).

    V, T, W, check  as :func:`linear_blend_skinning` (T must be rigid); see :meth:`SkinBinding.dqs`
    returns         (nv, 3) posed positions
    """
    return _bind(V, skeleton, W, check).dqs(T)


def _bind(V: ArrayLike, skeleton: Skeleton, W: ArrayLike | sp.spmatrix, check: bool) -> SkinBinding:
    """A binding for one call: W must have the skeleton's columns; nothing is copied."""
    V = as_array(V, "V", (None, 3), finite=False)  # the binding checks the values: one pass over V
    _as_weights(W, V.shape[0], skeleton.n_weights, finite=False)  # the shape errors name the skeleton
    return SkinBinding(V, W, skeleton.weight_index, check=check, copy=False)


def check_weights(W: ArrayLike | sp.spmatrix, atol: float = 1e-6, *, sums: bool = True) -> None:
    """Report suspicious weights with a :class:`KinlabWarning`; they are still used as given.

    A warning names the most negative entry (bounded biharmonic weights carry tiny negatives; LBS
    uses them as they are), another the rows that do not sum to one within ``atol`` (they scale the
    mesh towards the origin, which is sometimes intended; ``sums=False`` skips this one).

    W        (nv, nw) weights, dense or scipy sparse
    raises   WeightsError for NaN or inf, ShapeError unless W is 2-D
    """
    W = _as_weights(W, None, None, finite=False)
    _report_weights(W, True, atol, sums)


def _report_weights(
    W: np.ndarray | sp.csr_matrix,
    check: bool,
    atol: float = 1e-6,
    sums: bool = True,
    row_sums: np.ndarray | None = None,
    row_mins: np.ndarray | None = None,
) -> None:
    """Raise for NaN/inf in ``W``; when ``check``, warn about negative entries and row sums.

    ``row_sums`` and ``row_mins`` (nv,) each, when the caller has them (NaN/inf in a row make its
    sum NaN/inf), save a pass over W each.
    """
    if row_sums is None:
        row_sums = np.asarray(W @ np.ones(W.shape[1])).ravel()
    if not np.isfinite(row_sums).all():
        _raise_non_finite(W)
    if not check:
        return
    if row_mins is None:
        data = W.data if sp.issparse(W) else W
        negative = data.size and data.min() < 0
    else:
        negative = row_mins.size and row_mins.min() < 0
    if negative:
        _warn_negative(W)
    off = np.abs(row_sums - 1.0) > atol
    if sums and off.any():
        j = int(np.argmax(off))
        warn(
            f"W: {int(off.sum())} of {len(row_sums)} rows do not sum to 1 (row {j} sums to {row_sums[j]:.6g}); "
            "normalise them unless the scaling is intended"
        )


def _raise_non_finite(W: np.ndarray | sp.csr_matrix) -> None:
    """Name W's first NaN/inf entry, if any (rows of finite weights whose sum overflows pass)."""
    if not sp.issparse(W):
        as_array(W, "W", (None, None))
        return
    bad = ~np.isfinite(W.data)
    if bad.any():
        k = int(np.argmax(bad))
        j = int(np.searchsorted(W.indptr, k, side="right")) - 1
        raise WeightsError(f"W: NaN or inf at index ({j}, {W.indices[k]}) (value {W.data[k]}); expected finite numbers")


def _warn_negative(W: np.ndarray | sp.csr_matrix) -> None:
    if sp.issparse(W):
        k = int(np.argmin(W.data))
        j = int(np.searchsorted(W.indptr, k, side="right")) - 1
        c, val, count = int(W.indices[k]), W.data[k], int((W.data < 0).sum())
    else:
        j, c = (int(i) for i in np.unravel_index(np.argmin(W), W.shape))
        val, count = W[j, c], int((W < 0).sum())
    warn(
        f"W[{j}, {c}] = {val:.3g} is the most negative of {count} negative weights; kinlab uses them as given "
        "(no clipping, no renormalising)"
    )


def _weight_index(weight_index: ArrayLike | None, nw: int) -> np.ndarray:
    if weight_index is None:
        return np.arange(nw)
    cols = as_array(weight_index, "weight_index", (None,), dtype=np.int64)
    if cols.size and ((cols < -1).any() or cols.max() + 1 != nw):
        raise WeightsError(
            f"weight_index: expected columns in [-1, {nw}) with max(weight_index) + 1 = {nw} (the weights' columns), "
            f"got {cols.tolist()[:20]}"
        )
    if not cols.size and nw:
        raise WeightsError(f"weight_index: no bones, but the weights have {nw} columns")
    used, counts = np.unique(cols[cols >= 0], return_counts=True)
    if (counts > 1).any():
        c = int(used[np.argmax(counts > 1)])
        raise WeightsError(
            f"weight_index: bones {np.flatnonzero(cols == c).tolist()} share weights column {c}; "
            "expected one bone per column"
        )
    return cols


def _as_weights(W: object, nv: int | None, nw: int | None, finite: bool = True) -> np.ndarray | sp.csr_matrix:
    if sp.issparse(W):
        W = W.tocsr().astype(np.float64, copy=False)
        if W.ndim != 2:
            raise WeightsError(f"W: expected a 2-D matrix, got shape {W.shape}")
        if finite:
            _raise_non_finite(W)
    else:
        W = as_array(W, "W", (None, None), finite=finite)
    if nv is not None and W.shape[0] != nv:
        raise WeightsError(f"W: expected {nv} rows (one per vertex), got shape {W.shape}")
    if nw is not None and W.shape[1] != nw:
        raise WeightsError(
            f"W: expected {nw} columns (skeleton.n_weights = max(weight_index) + 1), got shape {W.shape}"
        )
    return W
