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


def einsum_lbs(V, S3, W):
    """The plain-numpy one-liner: blend, then apply (einsum picks BLAS for the blend)."""
    return np.einsum("vw,wck,vc->vk", W, S3[:, :3], V, optimize=True) + W @ S3[:, 3]


def gemm_einsum_lbs(V, S3, W):
    """Plain numpy in two explicit steps: (nv, 12) blend by BLAS, then a per-vertex einsum."""
    M = (W @ S3.reshape(len(S3), 12)).reshape(-1, 4, 3)
    return np.einsum("vck,vc->vk", M[:, :3], V) + M[:, 3]


KINLAB = "kinlab SkinBinding.lbs (per frame; bound once)"
FALLBACK = "kinlab SkinBinding.lbs, numpy/scipy fallback (KINLAB_NO_NUMBA=1)"


def fallback_binding(V, W, weight_index) -> kl.SkinBinding:
    """A binding made as without numba: the environment switch is read when a binding is made."""
    old = os.environ.get("KINLAB_NO_NUMBA")
    os.environ["KINLAB_NO_NUMBA"] = "1"
    try:
        return kl.SkinBinding(V, W, weight_index)
    finally:
        if old is None:
            del os.environ["KINLAB_NO_NUMBA"]
        else:
            os.environ["KINLAB_NO_NUMBA"] = old


def run(quick: bool = False) -> Section:
    skel, T, V, W, W4 = setup(20_000 if quick else 100_000)
    S = kl.stack_transforms(skel, T)  # (4 nw, 3), libigl's layout too
    S3 = S.reshape(-1, 4, 3)
    ref = per_bone_loop(V, T, W)
    ref4 = per_bone_loop(V, T, W4.toarray())
    sec = Section("Linear blend skinning" + (" (quick: 20,000 vertices)" if quick else ""))
    try:
        import igl

        t_igl = compare({"igl.lbs_matrix": lambda: igl.lbs_matrix(V, W)}, repeats=3)["igl.lbs_matrix"].median
        M_igl = igl.lbs_matrix(V, W)
        M_igl4 = igl.lbs_matrix(V, W4.toarray())
        M_igl4_csr = sp.csr_matrix(M_igl4)
        igl_note = (
            f"libigl python binding (pip `libigl`): `M = igl.lbs_matrix(V, W)` once per mesh ({fmt_time(t_igl)}), "
            "then `M @ T_stack` per frame (libigl returns a dense M, also for sparse W: that route is the target's; "
            "M converted to scipy CSR by hand is shown too)"
        )
    except ImportError:
        M_igl = None
        igl_note = "libigl (pip `libigl`) is not installed: its route was not measured"
    for label, Wx, refx in [("dense W", W, ref), ("4-sparse W (CSR)", W4, ref4)]:
        dense = not sp.issparse(Wx)
        Wd = Wx if dense else Wx.toarray()
        skin = kl.SkinBinding(V, Wx, skel.weight_index)
        cands = {
            KINLAB: lambda skin=skin: skin.lbs(T),
            "kinlab linear_blend_skinning, one call (check=True)": lambda Wx=Wx: kl.linear_blend_skinning(
                V, skel, T, Wx
            ),
            "kinlab linear_blend_skinning, one call (check=False)": lambda Wx=Wx: kl.linear_blend_skinning(
                V, skel, T, Wx, check=False
            ),
        }
        if skin.backend == "numba":
            fallback = fallback_binding(V, Wx, skel.weight_index)
            cands[FALLBACK] = lambda b=fallback: b.lbs(T)
        if dense:
            cands["numpy einsum one-liner"] = lambda: einsum_lbs(V, S3, W)
            cands["numpy W@S + einsum apply"] = lambda: gemm_einsum_lbs(V, S3, W)
            cands["numpy per-bone loop"] = lambda: per_bone_loop(V, T, W)
        else:
            cands["scipy W@S + einsum apply"] = lambda Wx=Wx: gemm_einsum_lbs(V, S3, Wx)
            cands["numpy per-bone loop (dense W)"] = lambda Wd=Wd: per_bone_loop(V, T, Wd)
        if M_igl is not None:
            Mx = M_igl if dense else M_igl4
            cands["libigl lbs_matrix route (M @ T)"] = lambda Mx=Mx: Mx @ S
            if not dense:
                cands["libigl M made scipy CSR by hand, M @ T"] = lambda: M_igl4_csr @ S
        nbytes = (Wx.nbytes if dense else Wx.data.nbytes + Wx.indices.nbytes + Wx.indptr.nbytes) + V.nbytes
        src = np.ones(nbytes // 8)
        dst = np.empty_like(src)
        cands["memcpy of the same bytes"] = lambda src=src, dst=dst: np.copyto(dst, src)
        for name, f in cands.items():  # every route computes the same thing
            if name.startswith("memcpy"):
                continue
            out = np.asarray(f())
            np.testing.assert_allclose(out, refx, atol=1e-9, err_msg=name)
        res = compare(cands, repeats=7 if quick else 21)
        copy_bw = 2 * nbytes / res["memcpy of the same bytes"].median  # read + write
        floor = nbytes / copy_bw
        kl_t = res[KINLAB].median
        rows = [
            [name, fmt_time(t.median), f"{t.median / kl_t:.2f}×"]
            for name, t in res.items()
            if not name.startswith("memcpy")
        ]
        rows.append(
            [
                f"bandwidth floor: {nbytes / 1e6:.1f} MB read at {copy_bw / 1e9:.1f} GB/s (copy)",
                fmt_time(floor),
                f"{floor / kl_t:.2f}×",
            ]
        )
        sec.body.append(f"**{label}** ({V.shape[0]:,} vertices, {skel.n_bones} bones)")
        sec.body.append(table(["method", "median", "time / kinlab binding"], rows))
        if M_igl is not None:
            r = res["libigl lbs_matrix route (M @ T)"].median / kl_t
            sec.targets.append(Target(f"{label}: libigl route / kinlab binding", r, "≥ 3", r >= 3))
        if dense:
            best = min(res["numpy einsum one-liner"].median, res["numpy W@S + einsum apply"].median)
            what = "best plain-numpy einsum"
        else:
            best = res["scipy W@S + einsum apply"].median
            what = "scipy CSR W@S + einsum apply"
        sec.targets.append(Target(f"{label}: {what} / kinlab binding", best / kl_t, "≥ 1.5", best / kl_t >= 1.5))
        sec.targets.append(Target(f"{label}: kinlab binding / bandwidth floor", kl_t / floor, "≤ 3", kl_t / floor <= 3))
    if skin.backend == "numba":  # the binding of the 4-sparse W
        sec.body.append(
            "**First use of the numba kernel** (4-sparse W; each row a fresh process, `NUMBA_CACHE_DIR` a new "
            f"directory for the cold row, then the same directory; {CLOCK['name']}):"
        )
        sec.body.append(first_use_probe(quick))
    sec.body.append(
        "**OpenBLAS settings** (dense W; each row is a fresh process, since OpenBLAS reads them when it loads; "
        "wall-clock time, because threads are the question; this machine's shell sets none of them):"
    )
    sec.body.append(openblas_probe(quick))
    sec.body.insert(
        0,
        igl_note + ". kinlab's binding is `skin = kl.SkinBinding(V, W, skel.weight_index)` once per mesh, then "
        "`skin.lbs(T)` per frame; the one-call function builds a binding per call. Times are medians of interleaved "
        "rounds; every route is checked against the per-bone loop first.",
    )
    return sec


_PROBE = """
import json, sys
sys.path[:0] = [{bench!r}, {root!r}]
import numpy as np, kinlab as kl, bench_lbs
from _common import compare
skel, T, V, W, W4 = bench_lbs.setup({nv})
S3 = kl.stack_transforms(skel, T).reshape(-1, 4, 3)
skin = kl.SkinBinding(V, W, skel.weight_index)
res = compare({{"kinlab": lambda: skin.lbs(T),
               "einsum": lambda: bench_lbs.gemm_einsum_lbs(V, S3, W)}}, repeats={repeats})
try:
    from threadpoolctl import threadpool_info
    arch = threadpool_info()[0]["architecture"]
except Exception:
    arch = "?"
print(json.dumps({{k: v.median for k, v in res.items()}} | {{"arch": arch}}))
"""


def openblas_probe(quick: bool = False) -> str:
    """Dense LBS under OpenBLAS settings, each in a fresh process (they are read at load time)."""
    here = Path(__file__).resolve().parent
    code = _PROBE.format(
        bench=str(here), root=str(here.parent), nv=20_000 if quick else 100_000, repeats=5 if quick else 15
    )
    base = {k: v for k, v in os.environ.items() if not k.startswith("OPENBLAS")}
    variants = [
        ("as this run", dict(os.environ)),
        ("no OPENBLAS_* set", base),
        ("OPENBLAS_NUM_THREADS=1", base | {"OPENBLAS_NUM_THREADS": "1"}),
        ("OPENBLAS_CORETYPE=Haswell", base | {"OPENBLAS_CORETYPE": "Haswell"}),
        ("OPENBLAS_CORETYPE=SkylakeX", base | {"OPENBLAS_CORETYPE": "SkylakeX"}),
        ("OPENBLAS_L2_SIZE=2097152", base | {"OPENBLAS_L2_SIZE": "2097152"}),
    ]
    rows = []
    for label, env in variants:
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False)
        if out.returncode:
            rows.append([label, "failed", out.stderr.strip().splitlines()[-1][:80], "", ""])
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(
            [label, r["arch"], fmt_time(r["kinlab"]), fmt_time(r["einsum"]), f"{r['einsum'] / r['kinlab']:.2f}×"]
        )
    return table(["OpenBLAS environment", "kernel", "kinlab binding, dense W", "numpy W@S + einsum", "ratio"], rows)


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
