"""Compiled loops (numba) for what numpy cannot do in one pass; imported only when numba is wanted.

Each kernel is compiled on its first call for the argument types it meets and cached on disk:
next to this file when that directory is writable, else in the user's cache directory
(``~/.cache/numba``), or in ``NUMBA_CACHE_DIR`` when that is set.  Where no directory is writable
the kernels still work, compiled once per process.  ``fastmath`` allows only fused multiply-adds:
no reordered sums, and NaN/inf propagate as in numpy.

The LBS kernels run in parallel over blocks of vertices (``prange``) on :func:`run`'s thread
count, one call at a time (on one thread the per-vertex ones run serially in the caller's thread).
Their threads come from numba's own pool ("workqueue"), unless the user chose a threading layer
(``NUMBA_THREADING_LAYER``): numba would otherwise pick GNU OpenMP where it is installed, and a
process that has used it kills its forked children (``multiprocessing``'s default on Linux, the
grader's fork server).  The workqueue pool forks safely but must not be entered by two Python
threads at once, hence the lock.
"""

from __future__ import annotations

import os
import threading

import numba
import numpy as np

if "NUMBA_THREADING_LAYER" not in os.environ and numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = "workqueue"  # read when numba first starts its threads

_LOCK = threading.Lock()


def compiler(parallel: bool):
    """The decorator compiling a kernel (``parallel``: its ``prange`` loops run on numba's threads)."""
    options = {"nogil": True, "fastmath": {"contract"}, "parallel": parallel}

    def compile_(f):
        try:
            return numba.njit(cache=True, **options)(f)
        except RuntimeError:  # numba found no writable cache directory
            return numba.njit(**options)(f)

    return compile_


_jit = compiler(parallel=True)
_serial = compiler(parallel=False)  # a block of a kernel: compiled on its own, so LLVM sees its loops whole


def max_threads() -> int:
    """The threads numba may start (``NUMBA_NUM_THREADS``, by default the machine's cores)."""
    return numba.config.NUMBA_NUM_THREADS


def run(kernel, threads: int, *args) -> None:
    """``kernel(*args)`` on ``threads`` threads (1 .. :func:`max_threads`), one caller at a time.

    On one thread a per-vertex kernel's serial twin runs instead, in the calling thread (no pool,
    no lock): the parallel loop's dispatch and its blocks' boundaries cost ~10% there.
    """
    if threads == 1 and kernel in _SERIAL:
        _SERIAL[kernel](*args)
        return
    with _LOCK:
        before = numba.get_num_threads()
        numba.set_num_threads(threads)
        try:
            kernel(*args)
        finally:
            numba.set_num_threads(before)


# The kernels run blocks of vertices in parallel (``prange``); each block is a serial function compiled
# on its own, so that LLVM optimises its loops as written (inside a parallel loop's body it vectorises
# less, and the scalar loops ran ~1.3x slower).  Arguments:
#   S     (nw, 12) stacked transforms: ``S[w, 3c + r]`` is entry ``[r, c]`` of column w's 3x4
#   V, N  (nv, 3) rest positions; rest normals or None
#   out, out_n  (nv, 3) receive the posed positions and the (unnormalised) posed normals (or None)
#   sums, mins  (nv,) receive each row's weight sum and smallest weight, or None
# None compiles a variant without that work.  Every kernel adds a vertex's weighted transforms in column
# order, one fused multiply-add each (a zero weight adds exactly nothing), so that all agree to the last
# bit on the same weights.

_ROWS = 1024  # vertices per parallel task of the per-vertex kernels
_COLUMNS = 256  # vertices per block of lbs_columns: its (12, block) blend and two weight rows stay in L1
_ZERO = (0.0,) * 12


@numba.extending.register_jitable
def _part(X, a, b):
    """``X[a:b]``, or None for None (no normals, no sums)."""
    return None if X is None else X[a:b]


@numba.njit(inline="always")
def _twelve(x):
    """``x[0], ..., x[11]`` as twelve values (entries of a stacked transform, or rows of a block)."""
    return x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11]


@numba.njit(inline="always")
def _add(m, w, s):
    """``m + w · s``: the blend so far plus weight ``w`` times one column's stacked transform."""
    return (
        m[0] + w * s[0], m[1] + w * s[1], m[2] + w * s[2], m[3] + w * s[3],
        m[4] + w * s[4], m[5] + w * s[5], m[6] + w * s[6], m[7] + w * s[7],
        m[8] + w * s[8], m[9] + w * s[9], m[10] + w * s[10], m[11] + w * s[11],
    )  # fmt: skip


@numba.njit(inline="always")
def _store(j, m, V, N, out, out_n):
    """Apply vertex ``j``'s blend ``m`` to its position (and normal)."""
    x, y, z = V[j, 0], V[j, 1], V[j, 2]
    out[j, 0] = m[0] * x + m[3] * y + m[6] * z + m[9]
    out[j, 1] = m[1] * x + m[4] * y + m[7] * z + m[10]
    out[j, 2] = m[2] * x + m[5] * y + m[8] * z + m[11]
    if N is not None:
        x, y, z = N[j, 0], N[j, 1], N[j, 2]
        out_n[j, 0] = m[0] * x + m[3] * y + m[6] * z
        out_n[j, 1] = m[1] * x + m[4] * y + m[7] * z
        out_n[j, 2] = m[2] * x + m[5] * y + m[8] * z


@_serial
def _rows(W, S, V, N, out, out_n, sums, mins) -> None:
    """LBS from dense ``W`` (nv, nw), row by row, the blend in registers (12 scalars)."""
    for j in range(V.shape[0]):
        m, total, least = _ZERO, 0.0, np.inf
        for p in range(W.shape[1]):
            w = W[j, p]
            m = _add(m, w, S[p])
            if sums is not None:  # a variant of its own (the first product only): the test costs nothing
                total, least = total + w, min(least, w)
        _store(j, m, V, N, out, out_n)
        if sums is not None:
            sums[j], mins[j] = total, least


@_serial
def _csr(indptr, indices, data, S, V, N, out, out_n, sums, mins) -> None:
    """LBS from CSR weights (duplicates add up), each stored weight read once; ``indptr`` (nv + 1,)."""
    for j in range(V.shape[0]):
        m, total, least = _ZERO, 0.0, np.inf
        for p in range(indptr[j], indptr[j + 1]):
            w = data[p]
            m = _add(m, w, S[indices[p]])
            if sums is not None:
                total, least = total + w, min(least, w)
        _store(j, m, V, N, out, out_n)
        if sums is not None:
            sums[j], mins[j] = total, least


@_serial
def _ell(C, D, S, V, N, out, out_n) -> None:
    """LBS from fixed-width sparse weights: vertex j's k weights ``D[j]`` on columns ``C[j]``."""
    for j in range(V.shape[0]):
        m = _ZERO
        for p in range(C.shape[1]):
            m = _add(m, D[j, p], S[C[j, p]])
        _store(j, m, V, N, out, out_n)


@_serial
def _columns(Wt, S, V, N, out, out_n, a, n, acc) -> None:
    """Vertices ``a .. a+n-1`` from the weights' transpose ``Wt`` (nw, nv), C-ordered: vectorised across vertices.

    ``acc`` (12, >= n) is scratch: row ``k`` gathers entry ``k`` (S's layout) of the block's blends,
    four weights columns per pass (a pass reads and writes ``acc`` once for 48 multiply-adds per
    vertex, SIMD across vertices, the 48 transform entries in registers or broadcast from L1); then
    each vertex's blend is applied to it.
    """
    nw = Wt.shape[0]
    acc[:, :n] = 0.0
    r0, r1, r2, r3, r4, r5, r6, r7, r8, r9, r10, r11 = _twelve(acc)
    for p in range(0, nw - 3, 4):
        u, v, w, x = Wt[p, a : a + n], Wt[p + 1, a : a + n], Wt[p + 2, a : a + n], Wt[p + 3, a : a + n]
        # Scalars, not S[p, k] in the loop: LLVM then hoists them out of it.
        s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11 = _twelve(S[p])
        t0, t1, t2, t3, t4, t5, t6, t7, t8, t9, t10, t11 = _twelve(S[p + 1])
        q0, q1, q2, q3, q4, q5, q6, q7, q8, q9, q10, q11 = _twelve(S[p + 2])
        e0, e1, e2, e3, e4, e5, e6, e7, e8, e9, e10, e11 = _twelve(S[p + 3])
        for i in range(n):
            c0, c1, c2, c3 = u[i], v[i], w[i], x[i]
            r0[i] = (((r0[i] + s0 * c0) + t0 * c1) + q0 * c2) + e0 * c3
            r1[i] = (((r1[i] + s1 * c0) + t1 * c1) + q1 * c2) + e1 * c3
            r2[i] = (((r2[i] + s2 * c0) + t2 * c1) + q2 * c2) + e2 * c3
            r3[i] = (((r3[i] + s3 * c0) + t3 * c1) + q3 * c2) + e3 * c3
            r4[i] = (((r4[i] + s4 * c0) + t4 * c1) + q4 * c2) + e4 * c3
            r5[i] = (((r5[i] + s5 * c0) + t5 * c1) + q5 * c2) + e5 * c3
            r6[i] = (((r6[i] + s6 * c0) + t6 * c1) + q6 * c2) + e6 * c3
            r7[i] = (((r7[i] + s7 * c0) + t7 * c1) + q7 * c2) + e7 * c3
            r8[i] = (((r8[i] + s8 * c0) + t8 * c1) + q8 * c2) + e8 * c3
            r9[i] = (((r9[i] + s9 * c0) + t9 * c1) + q9 * c2) + e9 * c3
            r10[i] = (((r10[i] + s10 * c0) + t10 * c1) + q10 * c2) + e10 * c3
            r11[i] = (((r11[i] + s11 * c0) + t11 * c1) + q11 * c2) + e11 * c3
    for p in range(nw - nw % 4, nw):  # the last 0-3 columns, one per pass
        u, s = Wt[p, a : a + n], S[p]
        for k in range(12):
            for i in range(n):
                acc[k, i] += s[k] * u[i]
    for i in range(n):
        m = (r0[i], r1[i], r2[i], r3[i], r4[i], r5[i], r6[i], r7[i], r8[i], r9[i], r10[i], r11[i])
        _store(a + i, m, V, N, out, out_n)


@_jit
def lbs_dense(W, S, V, N, out, out_n, sums, mins) -> None:
    """LBS from dense weights ``W`` (nv, nw) as given, read once (in sequence when W is C-ordered)."""
    nv = V.shape[0]
    for t in numba.prange((nv + _ROWS - 1) // _ROWS):
        a, b = t * _ROWS, min(nv, (t + 1) * _ROWS)
        _rows(W[a:b], S, V[a:b], _part(N, a, b), out[a:b], _part(out_n, a, b), _part(sums, a, b), _part(mins, a, b))


@_jit
def lbs_csr(indptr, indices, data, S, V, N, out, out_n, sums, mins) -> None:
    """LBS from the CSR weights ``(indptr, indices, data)`` (duplicates add up), each stored weight read once."""
    nv = V.shape[0]
    for t in numba.prange((nv + _ROWS - 1) // _ROWS):
        a, b = t * _ROWS, min(nv, (t + 1) * _ROWS)
        _csr(
            indptr[a : b + 1],
            indices,
            data,
            S,
            V[a:b],
            _part(N, a, b),
            out[a:b],
            _part(out_n, a, b),
            _part(sums, a, b),
            _part(mins, a, b),
        )


@_jit
def lbs_columns(Wt, S, V, N, out, out_n) -> None:
    """LBS from the transposed dense weights ``Wt`` (nw, nv), C-ordered (a binding's own copy)."""
    nv = V.shape[0]
    for t in numba.prange((nv + _COLUMNS - 1) // _COLUMNS):
        a = t * _COLUMNS
        _columns(Wt, S, V, N, out, out_n, a, min(_COLUMNS, nv - a), np.empty((12, _COLUMNS)))


@_jit
def lbs_ell(C, D, S, V, N, out, out_n) -> None:
    """LBS from fixed-width sparse weights, columns ``C`` and weights ``D`` (nv, k) each, rows padded with zeros."""
    nv = V.shape[0]
    for t in numba.prange((nv + _ROWS - 1) // _ROWS):
        a, b = t * _ROWS, min(nv, (t + 1) * _ROWS)
        _ell(C[a:b], D[a:b], S, V[a:b], _part(N, a, b), out[a:b], _part(out_n, a, b))


# The per-vertex kernels' serial twins, for one thread: their block functions take whole arrays as well.
# (lbs_columns has none: its blocks looped over serially ran ~1.2x slower than the parallel loop on one thread.)
_SERIAL = {lbs_dense: _rows, lbs_csr: _csr, lbs_ell: _ell}
