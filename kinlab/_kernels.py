"""Compiled loops (numba) for what numpy cannot do in one pass; imported only when numba is wanted.

Each kernel is compiled on its first call for the argument types it meets and cached on disk:
next to this file when that directory is writable, else in the user's cache directory
(``~/.cache/numba``), or in ``NUMBA_CACHE_DIR`` when that is set.  Where no directory is writable
the kernels still work, compiled once per process.  ``fastmath`` allows only fused multiply-adds:
no reordered sums, and NaN/inf propagate as in numpy.
"""

from __future__ import annotations

import numba
import numpy as np

_OPTIONS = {"nogil": True, "fastmath": {"contract"}}


def _jit(f):
    try:
        return numba.njit(cache=True, **_OPTIONS)(f)
    except RuntimeError:  # numba found no writable cache directory
        return numba.njit(**_OPTIONS)(f)


@_jit
def lbs_csr(
    indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, S: np.ndarray, V: np.ndarray, sums: np.ndarray
) -> np.ndarray:
    """LBS from CSR weights, reading each weight once: per vertex, blend its bones' 3x4 matrices, apply.

    indptr, indices, data  the (nv, nw) weights in CSR form (duplicates add up)
    S                      (nw, 12) stacked transforms: ``S[w, 3c + r]`` is entry ``[r, c]`` of column w's 3x4
    V                      (nv, 3) rest positions
    sums                   (nv,) receives each row's weight sum, or (0,) for none
    returns                (nv, 3) posed positions
    """
    nv = V.shape[0]
    out = np.empty((nv, 3))
    want_sums = sums.shape[0] == nv
    for j in range(nv):
        # Twelve scalars, so that the blend stays in registers.
        m0 = m1 = m2 = m3 = m4 = m5 = m6 = m7 = m8 = m9 = m10 = m11 = total = 0.0
        for p in range(indptr[j], indptr[j + 1]):
            w = data[p]
            s = S[indices[p]]
            m0 += w * s[0]
            m1 += w * s[1]
            m2 += w * s[2]
            m3 += w * s[3]
            m4 += w * s[4]
            m5 += w * s[5]
            m6 += w * s[6]
            m7 += w * s[7]
            m8 += w * s[8]
            m9 += w * s[9]
            m10 += w * s[10]
            m11 += w * s[11]
            total += w
        x, y, z = V[j, 0], V[j, 1], V[j, 2]
        out[j, 0] = m0 * x + m3 * y + m6 * z + m9
        out[j, 1] = m1 * x + m4 * y + m7 * z + m10
        out[j, 2] = m2 * x + m5 * y + m8 * z + m11
        if want_sums:
            sums[j] = total
    return out
