"""LBS: 100,000 vertices, 30 bones, dense and 4-nonzero sparse weights."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from _common import CLOCK, Section, Target, compare, fmt_time, table

import kinlab as kl


def setup(nv: int = 100_000, nb: int = 30, seed: int = 0):
    rng = np.random.default_rng(seed)
    joints = np.cumsum(rng.normal(size=(nb + 1, 3)), axis=0)
    skel = kl.Skeleton.from_joints(joints).at(rng.uniform(-40, 40, (nb, 3)))
    T = kl.forward_kinematics(skel)
    V = rng.normal(size=(nv, 3))
    W = rng.uniform(0, 1, (nv, nb))
    W /= W.sum(axis=1, keepdims=True)
    keep = W >= np.sort(W, axis=1)[:, -4:-3]  # the 4 largest per row
    W4 = np.where(keep, W, 0.0)
    W4 /= W4.sum(axis=1, keepdims=True)
    return skel, T, V, W, sp.csr_matrix(W4)


def per_bone_loop(V, T, W):
    out = np.zeros_like(V)
    for i in range(T.shape[0]):  # weight_index = arange(n) here
        out += W[:, i : i + 1] * (V @ T[i, :3, :3].T + T[i, :3, 3])
    return out


def einsum_lbs(Vh, T34, W):
    """The plain-numpy one-liner: ``einsum('vb,bij,vj->vi', optimize=True)`` (einsum picks BLAS for the blend)."""
    return np.einsum("vb,bij,vj->vi", W, T34, Vh, optimize=True)


def gemm_einsum_lbs(V, S3, W):
    """Two explicit steps, dense or scipy CSR W: the (nv, 12) blend ``(W @ T).reshape``, then an einsum apply."""
    M = (W @ S3.reshape(len(S3), 12)).reshape(-1, 4, 3)
    return np.einsum("vck,vc->vk", M[:, :3], V) + M[:, 3]


KINLAB = "kinlab SkinBinding.lbs (per frame; bound once)"
ONE_CALL = "kinlab linear_blend_skinning, one call (check=True)"
EINSUM = "numpy einsum('vb,bij,vj->vi', optimize=True)"
CSR = "scipy CSR (W @ T).reshape, then einsum apply"
COPY = "np.copyto of the bytes read and written"


def without_numba(make):
    """``make()`` with ``KINLAB_NO_NUMBA=1``: the environment switch is read when a binding is made."""
    old = os.environ.get("KINLAB_NO_NUMBA")
    os.environ["KINLAB_NO_NUMBA"] = "1"
    try:
        return make()
    finally:
        if old is None:
            del os.environ["KINLAB_NO_NUMBA"]
        else:
            os.environ["KINLAB_NO_NUMBA"] = old


def run(quick: bool = False) -> Section:
    skel, T, V, W, W4 = setup(20_000 if quick else 100_000)
    S = kl.stack_transforms(skel, T)  # (4 nw, 3), libigl's layout too
    S3 = S.reshape(-1, 4, 3)
    Vh = np.column_stack([V, np.ones(len(V))])
    T34 = np.ascontiguousarray(T[:, :3, :])
    ref = per_bone_loop(V, T, W)
    ref4 = per_bone_loop(V, T, W4.toarray())
    sec = Section("Linear blend skinning" + (" (quick: 20,000 vertices)" if quick else ""))
    cpu_clock = "CPU" in CLOCK["name"]
    try:
        import igl

        t_igl = compare({"igl.lbs_matrix": lambda: igl.lbs_matrix(V, W)}, repeats=3)["igl.lbs_matrix"].median
        M_igl = igl.lbs_matrix(V, W)
        M_igl4 = igl.lbs_matrix(V, W4.toarray())
        igl_note = (
            f"libigl python binding (pip `libigl`): `M = igl.lbs_matrix(V, W)` once per mesh ({fmt_time(t_igl)}), "
            "then `M @ T_stack` per frame (libigl returns a dense M, also for sparse W)"
        )
    except ImportError:
        M_igl = None
        igl_note = "libigl (pip `libigl`) is not installed: its route was not measured"
    for label, Wx, refx in [("dense W", W, ref), ("4-sparse W (CSR)", W4, ref4)]:
        dense = not sp.issparse(Wx)
        # CPU time adds up the threads: there a kernel's threads show only as overhead, so bind one.
        skin = kl.SkinBinding(V, Wx, skel.weight_index, threads=1 if cpu_clock else None)
        cands = {
            KINLAB: lambda skin=skin: skin.lbs(T),
            ONE_CALL: lambda Wx=Wx: kl.linear_blend_skinning(V, skel, T, Wx),
            "kinlab linear_blend_skinning, one call (check=False)": lambda Wx=Wx: kl.linear_blend_skinning(
                V, skel, T, Wx, check=False
            ),
        }
        numba = kl.SkinBinding(V[:1], W[:1]).backend == "numba"
        if numba and not cpu_clock:
            one = kl.SkinBinding(V, Wx, skel.weight_index, threads=1)
            cands[f"kinlab SkinBinding.lbs, threads=1 (of {skin.threads}; backend {one.backend})"] = lambda b=one: (
                b.lbs(T)
            )
        if numba and dense:  # without copies the loop reads W as given, row by row (what the one call runs)
            loop = kl.SkinBinding(V, Wx, skel.weight_index, threads=1, copy=False)
            cands["kinlab SkinBinding(copy=False) on one thread: W as given, row by row"] = lambda b=loop: b.lbs(T)
        if skin.backend == "numba":
            fallback = without_numba(lambda Wx=Wx: kl.SkinBinding(V, Wx, skel.weight_index))
            cands["kinlab SkinBinding.lbs, numpy/scipy fallback (KINLAB_NO_NUMBA=1)"] = lambda b=fallback: b.lbs(T)
        if dense:
            cands[EINSUM] = lambda: einsum_lbs(Vh, T34, W)
            cands["numpy W @ T, then einsum apply"] = lambda: gemm_einsum_lbs(V, S3, W)
            cands["numpy per-bone loop"] = lambda: per_bone_loop(V, T, W)
        else:
            cands[CSR] = lambda Wx=Wx: gemm_einsum_lbs(V, S3, Wx)
        if M_igl is not None:
            Mx = M_igl if dense else M_igl4
            cands["libigl lbs_matrix route (M @ T)"] = lambda Mx=Mx: Mx @ S
        read = (Wx.nbytes if dense else Wx.data.nbytes + Wx.indices.nbytes + Wx.indptr.nbytes) + V.nbytes
        moved = read + ref.nbytes  # LBS reads W and V and writes the (nv, 3) result
        src = np.ones(moved // 8)
        dst = np.empty_like(src)
        cands[COPY] = lambda src=src, dst=dst: np.copyto(dst, src)
        for name, f in cands.items():  # every route computes the same thing
            if name != COPY:
                np.testing.assert_allclose(np.asarray(f()), refx, atol=1e-9, err_msg=name)
        res = compare(cands, repeats=7 if quick else 21)
        bandwidth = 2 * moved / res[COPY].median  # a copy reads and writes
        floor = moved / bandwidth
        kl_t = res[KINLAB].median
        rows = [[name, fmt_time(t.median), f"{t.median / kl_t:.2f}×"] for name, t in res.items() if name != COPY]
        rows.append(
            [
                f"memory floor: {read / 1e6:.1f} MB read + {ref.nbytes / 1e6:.1f} MB written at "
                f"{bandwidth / 1e9:.1f} GB/s (a {moved / 1e6:.0f} MB np.copyto)",
                fmt_time(floor),
                f"{floor / kl_t:.2f}×",
            ]
        )
        nnz = Wx.size if dense else Wx.nnz
        sec.body.append(
            f"**{label}** ({V.shape[0]:,} vertices, {skel.n_bones} bones; kinlab binding on {skin.threads} "
            f"thread{'s' if skin.threads > 1 else ''}, backend {skin.backend})"
        )
        sec.body.append(table(["method", "median", "time / kinlab binding"], rows))
        sec.body.append(
            f"Where the binding's time goes: {12 * nnz / 1e6:.1f} M multiply-adds per frame (12 per stored weight) at "
            f"{12 * nnz / kl_t / 1e9:.2f} G/s, and {moved / kl_t / 1e9:.1f} GB/s of memory traffic, "
            f"{moved / kl_t / bandwidth:.0%} of the copy's {bandwidth / 1e9:.1f} GB/s."
        )
        if dense:
            r = res[EINSUM].median / kl_t
            sec.targets.append(Target(f"{label}: einsum / kinlab binding", r, "≥ 1.5", r >= 1.5))
            r = res[EINSUM].median / res[ONE_CALL].median
            sec.targets.append(Target(f"{label}: einsum / one call of linear_blend_skinning", r, "≥ 1", r >= 1))
        else:
            r = res[CSR].median / kl_t
            sec.targets.append(Target(f"{label}: scipy CSR route / kinlab binding", r, "≥ 4", r >= 4))
        limit = 4 if dense else 3
        r = kl_t / floor
        sec.targets.append(Target(f"{label}: kinlab binding / memory floor", r, f"≤ {limit}", r <= limit))
        if M_igl is not None:
            r = res["libigl lbs_matrix route (M @ T)"].median / kl_t
            sec.targets.append(Target(f"{label}: libigl route / kinlab binding", r, "≥ 3", r >= 3))
    if skin.backend == "numba":  # the binding of the 4-sparse W: the compiled loop
        sec.body.append(
            "**First use of the numba kernels** (4-sparse W; each row a fresh process, `NUMBA_CACHE_DIR` a new "
            f"directory for the cold row, then the same directory; {CLOCK['name']}):"
        )
        sec.body.append(first_use_probe(quick))
    sec.body.insert(
        0,
        igl_note + ". kinlab's binding is `skin = kl.SkinBinding(V, W, skel.weight_index)` once per mesh, then "
        "`skin.lbs(T)` per frame; the one-call function binds W without copying it, per call. Times are medians of "
        "interleaved rounds; every route is checked against the per-bone loop first. The memory floor is the bytes "
        "LBS must move at the bandwidth of a large `np.copyto` measured in the same run.",
    )
    return sec


_FIRST_USE = """
import json, sys, time
now = time.{clock}
t0 = now()
import kinlab as kl
t1 = now()
numba_at_import = "numba" in sys.modules
sys.path.insert(0, {bench!r})
import bench_lbs
skel, T, V, W, W4 = bench_lbs.setup({nv})
t2 = now()
import numba
t3 = now()
skin = kl.SkinBinding(V, W4, skel.weight_index)
t4 = now()
skin.lbs(T)
t5 = now()
skin.lbs(T)
t6 = now()
print(json.dumps(dict(kinlab=t1 - t0, numba_at_import=numba_at_import, numba=t3 - t2, first=t5 - t4, next=t6 - t5)))
"""


def first_use_probe(quick: bool = False) -> str:
    """The sparse kernel's first call in fresh processes: compiled (empty cache), then loaded from the cache."""
    here = Path(__file__).resolve().parent
    clock = "process_time" if "CPU" in CLOCK["name"] else "perf_counter"
    code = _FIRST_USE.format(clock=clock, bench=str(here), nv=20_000 if quick else 100_000)
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        env = {k: v for k, v in os.environ.items() if k != "KINLAB_NO_NUMBA"} | {"NUMBA_CACHE_DIR": cache}
        env["PYTHONPATH"] = os.pathsep.join([str(here.parent), env.get("PYTHONPATH", "")])
        for label in ("cold cache: compiles and writes the cache", "warm cache: loads it"):
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            rows.append(
                [
                    label,
                    f"{fmt_time(r['kinlab'])} ({'imports' if r['numba_at_import'] else 'without'} numba)",
                    fmt_time(r["numba"]),
                    fmt_time(r["first"]),
                    fmt_time(r["next"]),
                    fmt_time(r["first"] - r["next"]),
                ]
            )
    header = ["process", "import kinlab", "import numba", "first lbs(T)", "second lbs(T)", "first − second"]
    return table(header, rows)
