"""Compiled Levenberg–Marquardt iterations (numba) for :mod:`kinlab.ik.solver`; imported only when numba is wanted.

:func:`iterate` runs the solver's iteration (``solver._iterate``: the frames of the chain, its
Jacobian, the damped step inside the joint limits, the trial point and the damping's update) on
every row, as many times in a row as nothing happens that the solver's loop must see: it returns
after the first iteration in which a row reaches its targets or ends.  :func:`evaluate` is
``solver._evaluate`` (the start points).  The arithmetic is the numpy path's, the same operations
row by row, but summed in loop order and with fused multiply-adds (results agree to rounding, not
to the bit); every row takes the same arithmetic alone and in a batch.  The solver's numpy
iteration spends most of its time in the per-call overhead of ~100 numpy calls on one-row arrays;
here one call runs whole attempts, with its scratch arrays allocated once per call.

Compiled on first use and cached on disk (``cache=True``: next to this file when that directory is
writable, else numba's user cache directory), as ``kinlab._kernels`` is.
"""

from __future__ import annotations

import numpy as np

from .._kernels import compiler
from . import solver as _s

_jit = compiler(parallel=False)


# The solver's constants, as compile-time globals of the kernels.
_TAU, _MU_MIN, _MU_MAX, _MAX_TURN, _FTOL = _s._TAU, _s._MU_MIN, _s._MU_MAX, _s._MAX_TURN, _s._FTOL
_DOWN, _GOOD, _EXACT, _SLOW, _PASSES = _s._DOWN, _s._GOOD, _s._EXACT, _s._SLOW, _s._PASSES
_STATIONARY, _GAVE_UP = _s._STATIONARY, _s._GAVE_UP


@_jit
def _evaluate(x, parent, A0, A1, A2, item_q, local, sqrt_w, checked, target, ref, lam, F, p, r):
    """Frames F (nq, 4, 4), items p (m, 3) and weighted residuals r (3m,) at unknowns x (nq,),
    written in place; returns (E, gap) as ``solver._evaluate`` does."""
    nq, m = x.shape[0], item_q.shape[0]
    for q in range(nq):
        c, s = np.cos(x[q]), np.sin(x[q])
        for i in range(3):  # the local frame base · Rot(θ), top 3x4 (its bottom row is 0 0 0 1)
            for j in range(4):
                F[q, i, j] = A0[q, i, j] + c * A1[q, i, j] + s * A2[q, i, j]
        up = parent[q]
        if up >= 0:  # F_q = F_parent · local, column by column
            for j in range(4):
                l0, l1, l2 = F[q, 0, j], F[q, 1, j], F[q, 2, j]
                for i in range(3):
                    v = F[up, i, 0] * l0 + F[up, i, 1] * l1 + F[up, i, 2] * l2
                    F[q, i, j] = v + F[up, i, 3] if j == 3 else v
        F[q, 3, 0], F[q, 3, 1], F[q, 3, 2], F[q, 3, 3] = 0.0, 0.0, 0.0, 1.0
    E, gap = 0.0, 0.0
    for k in range(m):
        b = item_q[k]
        sq = 0.0
        for i in range(3):
            if b < 0:  # an item no joint moves: its local value is its posed one
                v = local[k, i]
            else:
                v = F[b, i, 0] * local[k, 0] + F[b, i, 1] * local[k, 1] + F[b, i, 2] * local[k, 2]
                v += F[b, i, 3] * local[k, 3]
            p[k, i] = v
            d = v - target[k, i]
            sq += d * d
            r[3 * k + i] = sqrt_w[k] * d
            E += r[3 * k + i] * r[3 * k + i]
        if checked[k] and sq > gap:
            gap = sq
    if lam:
        for q in range(nq):
            E += lam * (x[q] - ref[q]) ** 2
    return E, gap


@_jit
def _jacobian(F, p, axis_col, local, mask, Jt):
    """Transposed Jacobian per radian Jt (nf, 3m), in place: column j turns about its frame's axis
    ``axis_col[j]`` through its origin, so a point moves by w × (p - t) and a direction by w × p;
    ``mask`` (nf, m) is ``-scale`` where the column moves the item, else 0 (``Chain.mask``)."""
    nf, m = mask.shape
    for j in range(nf):
        a = axis_col[j]
        w0, w1, w2 = F[j, 0, a], F[j, 1, a], F[j, 2, a]
        t0, t1, t2 = F[j, 0, 3], F[j, 1, 3], F[j, 2, 3]
        for k in range(m):
            s = -mask[j, k]
            if s == 0.0:
                Jt[j, 3 * k], Jt[j, 3 * k + 1], Jt[j, 3 * k + 2] = 0.0, 0.0, 0.0
                continue
            lw = local[k, 3]
            l0, l1, l2 = p[k, 0] - t0 * lw, p[k, 1] - t1 * lw, p[k, 2] - t2 * lw
            Jt[j, 3 * k] = s * (w1 * l2 - w2 * l1)
            Jt[j, 3 * k + 1] = s * (w2 * l0 - w0 * l2)
            Jt[j, 3 * k + 2] = s * (w0 * l1 - w1 * l0)


@_jit
def _cholesky_solve(M, b):
    """Solve M y = b for a symmetric positive definite M (n, n), in place: M's lower triangle
    becomes its Cholesky factor, b becomes y."""
    n = b.shape[0]
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d -= M[j, k] * M[j, k]
        d = np.sqrt(d)
        M[j, j] = d
        for i in range(j + 1, n):
            v = M[i, j]
            for k in range(j):
                v -= M[i, k] * M[j, k]
            M[i, j] = v / d
    for i in range(n):
        v = b[i]
        for k in range(i):
            v -= M[i, k] * b[k]
        b[i] = v / M[i, i]
    for i in range(n - 1, -1, -1):
        v = b[i]
        for k in range(i + 1, n):
            v -= M[k, i] * b[k]
        b[i] = v / M[i, i]


@_jit
def _damped_step(Jt, r, fixed, x, ref, c, lam, dual, M, y, d):
    """``solver._damped_step`` for one row: d (nf,) minimising ‖r + J·d‖² + λ‖x - ref + d‖² + c'‖d‖²
    over the joints not ``fixed`` (0 on those), c = λ + μ; M (n, n) and y (n,) are scratch, n the
    size of the smaller system (3m when ``dual``, else nf)."""
    nf, n3 = Jt.shape
    if dual:  # (JᵀJ + cI)⁻¹ Jᵀ = Jᵀ (JJᵀ + cI)⁻¹, with the posture term's pull split off
        k = lam / c
        for u in range(n3):
            for v in range(u + 1):
                acc = 0.0
                for j in range(nf):
                    if not fixed[j]:
                        acc += Jt[j, u] * Jt[j, v]
                M[u, v] = acc
            M[u, u] += c
            acc = r[u]
            if lam:
                for j in range(nf):
                    if not fixed[j]:
                        acc -= k * (x[j] - ref[j]) * Jt[j, u]
            y[u] = acc
        _cholesky_solve(M, y)
        for j in range(nf):
            if fixed[j]:
                d[j] = 0.0
                continue
            acc = 0.0
            for u in range(n3):
                acc += Jt[j, u] * y[u]
            d[j] = -acc - k * (x[j] - ref[j]) if lam else -acc
        return
    for i in range(nf):
        for j in range(i + 1):
            acc = 0.0
            if not (fixed[i] or fixed[j]):
                for u in range(n3):
                    acc += Jt[i, u] * Jt[j, u]
            M[i, j] = acc
        M[i, i] += c
        acc = 0.0
        if not fixed[i]:
            for u in range(n3):
                acc += Jt[i, u] * r[u]
            if lam:
                acc += lam * (x[i] - ref[i])
        y[i] = acc
    _cholesky_solve(M, y)
    for i in range(nf):
        d[i] = -y[i]


@_jit
def _box_step(Jt, r, g, x, ref, lo, hi, mu, lam, dual, fixed, moved, x_try, M, y, delta):
    """``solver._box_step`` for one row: the damped step inside the limits, delta (nf,) radians."""
    nf = x.shape[0]
    for j in range(nf):
        fixed[j] = x[j] <= lo[j] if g[j] > 0 else x[j] >= hi[j]
        moved[j] = 0.0
    c = lam + mu
    for _ in range(_PASSES):
        _damped_step(Jt, r, fixed, x, ref, c, lam, dual, M, y, delta)
        out = False
        for j in range(nf):
            delta[j] += moved[j]
            x_try[j] = x[j] + delta[j]
            if not fixed[j] and (x_try[j] < lo[j] or x_try[j] > hi[j]):
                out = True
                fixed[j] = True
                moved[j] = min(max(x_try[j], lo[j]), hi[j]) - x[j]
        if not out:
            break
    big = 0.0
    for j in range(nf):
        big = max(big, abs(delta[j]))
    if big > _MAX_TURN:
        f = _MAX_TURN / big
        for j in range(nf):
            delta[j] *= f


@_jit
def evaluate(
    parent, axis_col, A0, A1, A2, item_q, local, mask, sqrt_w, checked, lo, hi, dual,
    target, ref, x, F, p, r, E, gap, lam,
):  # fmt: skip
    """``solver._evaluate`` on every row: the frames F (A, nf, 4, 4), items p (A, m, 3), weighted
    residuals r (A, 3m), energies E (A,) and worst squared misses gap (A,) at x (A, nf), in place."""
    for a in range(x.shape[0]):
        E[a], gap[a] = _evaluate(
            x[a], parent, A0, A1, A2, item_q, local, sqrt_w, checked, target[a], ref[a], lam, F[a], p[a], r[a]
        )


@_jit
def iterate(
    parent, axis_col, A0, A1, A2, item_q, local, mask, sqrt_w, checked, lo, hi, dual,
    target, ref, x, F, p, r, E, gap, mu, nu, scale, slow, Jt, moved, end,
    lam, tol2, patience, steps,
):  # fmt: skip
    """Up to ``steps`` LM iterations on every row (A rows: ``solver._Rows``' arrays, updated in
    place), stopping after the first in which a row reaches its targets (gap <= tol2) or ends;
    ``end`` (A,) receives each row's code of that iteration (0, _STATIONARY or _GAVE_UP; see
    ``solver._iterate``).  patience < 0: never give up.  Returns the iterations run."""
    A, nf = x.shape
    m, n3 = item_q.shape[0], 3 * item_q.shape[0]
    n = min(n3, nf)
    g, delta, x_try, step_moved = np.empty(nf), np.empty(nf), np.empty(nf), np.empty(nf)
    fixed = np.empty(nf, dtype=np.bool_)
    M, y = np.empty((n, n)), np.empty(n)  # the smaller system's
    F2, p2, r2 = np.empty(F.shape[1:]), np.empty((m, 3)), np.empty(n3)
    for it in range(steps):
        stop = False
        for a in range(A):
            if moved[a]:
                _jacobian(F[a], p[a], axis_col, local, mask, Jt[a])
            J = Jt[a]
            for j in range(nf):
                acc = 0.0
                for u in range(n3):
                    acc += J[j, u] * r[a, u]
                g[j] = acc + lam * (x[a, j] - ref[a, j]) if lam else acc
            if scale[a] < 0:  # the first iteration: damping relative to the largest curvature
                big = 0.0
                for j in range(nf):
                    acc = 0.0
                    for u in range(n3):
                        acc += J[j, u] * J[j, u]
                    big = max(big, acc)
                scale[a] = max(big, 1e-300)
                mu[a] = min(_TAU * scale[a], E[a])
            _box_step(J, r[a], g, x[a], ref[a], lo, hi, mu[a], lam, dual, fixed, step_moved, x_try, M, y, delta)
            still = True
            for j in range(nf):
                x_try[j] = min(max(x[a, j] + delta[j], lo[j]), hi[j])
                delta[j] = x_try[j] - x[a, j]
                still = still and delta[j] == 0.0
            E2, gap2 = _evaluate(
                x_try, parent, A0, A1, A2, item_q, local, sqrt_w, checked, target[a], ref[a], lam, F2, p2, r2
            )
            model = 0.0  # the linear model's energy after the step
            for u in range(n3):
                acc = r[a, u]
                for j in range(nf):
                    acc += delta[j] * J[j, u]
                model += acc * acc
            if lam:
                for j in range(nf):
                    model += lam * (x_try[j] - ref[a, j]) ** 2
            # The damping (solver._adapt: Nielsen's update, capped after a success).
            E1 = E[a]
            accept = E2 < E1
            drop = E1 - E2
            gain = drop / max(E1 - model, 1e-300)
            t = 2 * min(max(gain, 0.0), 1.0) - 1
            down = max(_DOWN, 1 - t * t * t)
            if accept:
                cap = E2 if gain > _EXACT else 0.1 * np.sqrt(E2 * scale[a]) if gain > _GOOD else np.inf
                mu[a] = max(min(mu[a] * down, cap), _MU_MIN * scale[a])
                nu[a] = 2.0
            else:
                mu[a] = max(mu[a] * nu[a], _MU_MIN * scale[a])
                nu[a] = 2 * nu[a]
            stalled = (accept and drop <= _FTOL * E1) or still or mu[a] > _MU_MAX * scale[a]
            end[a] = _STATIONARY if stalled else 0
            if patience >= 0:
                slow[a] = 0.0 if accept and drop > _SLOW * E1 else slow[a] + (1.0 if accept else 0.5)
                if slow[a] >= patience and not stalled:
                    end[a] = _GAVE_UP
            if accept:  # (element loops: slice assignments double numba's compile time)
                for j in range(nf):
                    x[a, j] = x_try[j]
                    for i in range(4):
                        for k in range(4):
                            F[a, j, i, k] = F2[j, i, k]
                for k in range(m):
                    for i in range(3):
                        p[a, k, i] = p2[k, i]
                for u in range(n3):
                    r[a, u] = r2[u]
                E[a], gap[a] = E2, gap2
            moved[a] = accept
            stop = stop or end[a] != 0 or gap[a] <= tol2
        if stop:
            return it + 1
    return steps
