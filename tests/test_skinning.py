import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reference import dqs_loop, lbs_loop
from strategies import posed_tree

import kinlab as kl


def random_weights(rng, nv, nw, k=None):
    """Rows summing to 1; the ``k`` largest kept per row when ``k`` is given."""
    W = rng.uniform(0, 1, (nv, nw))
    if k is not None:  # keep the k largest per row
        cut = np.sort(W, axis=1)[:, -k][:, None]
        W = np.where(W >= cut, W, 0)
    return W / W.sum(axis=1, keepdims=True)


@settings(max_examples=30, deadline=None)  # the first sparse product may import and load numba's kernel
@given(posed_tree())
def test_lbs_matches_per_bone_loop_dense_and_sparse(skel):
    rng = np.random.default_rng(0)
    V = rng.normal(size=(50, 3))
    W = random_weights(rng, 50, skel.n_weights, k=min(4, skel.n_weights))
    T = kl.forward_kinematics(skel)
    ref = lbs_loop(V, skel.weight_index, T, W)
    np.testing.assert_allclose(kl.linear_blend_skinning(V, skel, T, W), ref, atol=1e-10)
    np.testing.assert_allclose(kl.linear_blend_skinning(V, skel, T, sp.csr_matrix(W)), ref, atol=1e-10)
    M = kl.lbs_matrix(V, W)
    np.testing.assert_allclose(M @ kl.stack_transforms(skel, T), ref, atol=1e-10)
    Ms = kl.lbs_matrix(V, sp.csr_matrix(W))
    assert sp.issparse(Ms)
    np.testing.assert_allclose(Ms @ kl.stack_transforms(skel, T), ref, atol=1e-10)


def test_lbs_skips_bones_without_weights():
    rig = kl.demo_rig("character")
    skel = rig.skeleton.at(np.random.default_rng(1).uniform(-40, 40, (15, 3)))
    T = kl.forward_kinematics(skel)
    ref = lbs_loop(rig.vertices, skel.weight_index, T, rig.weights)
    np.testing.assert_allclose(kl.linear_blend_skinning(rig.vertices, skel, T, rig.weights), ref, atol=1e-12)


@settings(max_examples=30)
@given(posed_tree())
def test_dqs_and_lbs_equal_rigid_for_one_hot_weights(skel):
    rng = np.random.default_rng(2)
    V = rng.normal(size=(40, 3))
    bone = rng.integers(0, skel.n_bones, 40)
    W = np.eye(skel.n_weights)[skel.weight_index[bone]]
    T = kl.forward_kinematics(skel)
    rigid = kl.rigid_skinning(V, skel, T, bone)
    Vh = np.column_stack([V, np.ones(40)])
    np.testing.assert_allclose(rigid, np.einsum("vij,vj->vi", T[bone], Vh)[:, :3], atol=1e-12)
    np.testing.assert_allclose(kl.linear_blend_skinning(V, skel, T, W), rigid, atol=1e-10)
    np.testing.assert_allclose(kl.dual_quaternion_skinning(V, skel, T, W), rigid, atol=1e-9)
    np.testing.assert_allclose(kl.dual_quaternion_skinning(V, skel, T, sp.csr_matrix(W)), rigid, atol=1e-9)


def test_dqs_handles_antipodal_quaternions():
    # Twisting 350 degrees equals -10: the blend must take the short way, as with -10.
    skel = kl.Skeleton.from_joints([[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    V = np.array([[1.0, 0.5, 0.0]])
    W = np.array([[0.5, 0.5]])
    a = kl.dual_quaternion_skinning(V, skel, kl.forward_kinematics(skel, [[0, 0, 0], [350, 0, 0]]), W)
    b = kl.dual_quaternion_skinning(V, skel, kl.forward_kinematics(skel, [[0, 0, 0], [-10, 0, 0]]), W)
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_candy_wrapper_dqs_keeps_volume_lbs_collapses():
    rig = kl.demo_rig("finger")
    skel = rig.skeleton
    # Twist the second bone by 170 degrees about its axis: LBS pinches the joint, DQS does not.
    unlimited = kl.Skeleton(skel.parent, skel.rest_T, skel.length, skel.weight_index)
    T = kl.forward_kinematics(unlimited, [[0, 0, 0], [170, 0, 0], [0, 0, 0], [0, 0, 0]])
    V = rig.vertices
    axis_dist = lambda P: np.linalg.norm(P[:, 1:], axis=1)  # the finger lies along x
    joint = np.abs(V[:, 0] - 0.4) < 0.03
    rest_r = axis_dist(V[joint]).mean()
    lbs_r = axis_dist(kl.linear_blend_skinning(V, unlimited, T, rig.weights)[joint]).mean()
    dqs_r = axis_dist(kl.dual_quaternion_skinning(V, unlimited, T, rig.weights)[joint]).mean()
    assert lbs_r < 0.6 * rest_r
    assert dqs_r > 0.9 * rest_r


def test_skinned_rest_pose_equals_mesh():
    for name in kl.demo_rigs():
        rig = kl.demo_rig(name)
        T = kl.forward_kinematics(rig.skeleton)
        np.testing.assert_allclose(
            kl.linear_blend_skinning(rig.vertices, rig.skeleton, T, rig.weights), rig.vertices, atol=1e-12
        )
        np.testing.assert_allclose(rig.deform(method="dqs"), rig.vertices, atol=1e-12)


class TestErrors:
    skel = kl.Skeleton.from_joints([[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    T = kl.forward_kinematics(skel)
    V = np.zeros((4, 3))

    def test_wrong_rows(self):
        with pytest.raises(kl.WeightsError, match=r"W: expected 4 rows \(one per vertex\), got shape \(3, 2\)"):
            kl.linear_blend_skinning(self.V, self.skel, self.T, np.full((3, 2), 0.5))

    def test_wrong_columns(self):
        with pytest.raises(kl.WeightsError, match="expected 2 columns"):
            kl.dual_quaternion_skinning(self.V, self.skel, self.T, np.full((4, 3), 1 / 3))

    def test_negative_weights_are_used_as_given_with_a_warning(self):
        W = np.full((4, 2), 0.5)
        W[2] = [-0.5, 1.5]
        T = kl.forward_kinematics(self.skel, [[0, 0, 0], [0, 40, 0]])
        V = np.random.default_rng(3).normal(size=(4, 3))
        for Wx in (W, sp.csr_matrix(W)):
            with pytest.warns(kl.KinlabWarning, match=r"W\[2, 0\] = -0.5 is the most negative of 1 negative") as rec:
                got = kl.linear_blend_skinning(V, self.skel, T, Wx)
            np.testing.assert_allclose(got, lbs_loop(V, self.skel.weight_index, T, W), atol=1e-12)
            assert {w.filename for w in rec} == {__file__}  # attributed to the caller, not to kinlab

    def test_not_normalised_warns(self):
        with pytest.warns(kl.KinlabWarning, match="1 of 4 rows do not sum to 1"):
            W = np.full((4, 2), 0.5)
            W[1] = [0.2, 0.2]
            kl.linear_blend_skinning(self.V, self.skel, self.T, W)

    def test_nan(self):
        W = np.full((4, 2), 0.5)
        W[0, 0] = np.nan
        with pytest.raises(kl.KinlabError, match="W: NaN"):
            kl.linear_blend_skinning(self.V, self.skel, self.T, W)

    def test_bad_transforms_and_vertices(self):
        with pytest.raises(kl.ShapeError, match=r"T: expected shape \(2, 4, 4\)"):
            kl.linear_blend_skinning(self.V, self.skel, self.T[:1], np.full((4, 2), 0.5))
        with pytest.raises(kl.ShapeError, match=r"V: expected shape \(\*, 3\)"):
            kl.linear_blend_skinning(np.zeros((4, 2)), self.skel, self.T, np.full((4, 2), 0.5))

    def test_rigid_bone_of_vertex(self):
        with pytest.raises(kl.KinlabError, match=r"bone_of_vertex\[1\] = 7 is out of range"):
            kl.rigid_skinning(self.V, self.skel, self.T, [0, 7, 0, 0])
        with pytest.raises(kl.WeightsError, match="expected 4 entries"):
            kl.rigid_skinning(self.V, self.skel, self.T, [0, 1])


def test_lbs_many_vertices_crosses_blocks():
    # More vertices than one block of the blocked apply, with a ragged last block.
    from kinlab.skinning import _BLOCK

    rng = np.random.default_rng(5)
    skel = kl.demo_rig("character").skeleton.at(rng.uniform(-40, 40, (15, 3)))
    nv = 2 * _BLOCK + 17
    V = rng.normal(size=(nv, 3))
    W = random_weights(rng, nv, skel.n_weights, k=3)
    T = kl.forward_kinematics(skel)
    ref = lbs_loop(V, skel.weight_index, T, W)
    for Wx in (W, np.asfortranarray(W), sp.csr_matrix(W)):
        np.testing.assert_allclose(kl.linear_blend_skinning(V, skel, T, Wx), ref, atol=1e-10)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_lbs_rejects_non_finite_weights_even_unchecked(bad):
    skel = kl.Skeleton.from_joints([[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    W = np.full((5, 2), 0.5)
    W[3, 1] = bad
    for check in (True, False):
        with pytest.raises(kl.KinlabError, match=r"W: NaN or inf at index \(3, 1\)"):
            kl.linear_blend_skinning(np.zeros((5, 3)), skel, kl.forward_kinematics(skel), W, check=check)


# --- SkinBinding: prepared once, then one product per frame ----------------------------------------


@st.composite
def binding_case(draw):
    """A posed tree, a random weight column per bone (some bones without one), and weights that
    carry small negatives (as bounded biharmonic weights do), dense, k-sparse or with empty rows."""
    skel = draw(posed_tree(max_bones=8))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = skel.n_bones
    col = rng.permutation(n + 1)[:n]  # one column per bone, some columns belong to no bone
    col[rng.random(n) < 0.25] = -1  # some bones have no column
    if n not in col:
        col[rng.integers(n)] = n  # nw = n + 1 columns
    nw = n + 1
    nv = draw(st.integers(1, 40))
    W = rng.uniform(0, 1, (nv, nw))
    small = rng.random((nv, nw)) < 0.2
    W[small] = -rng.uniform(0, 1e-4, small.sum())
    k = draw(st.sampled_from([None, 1, 2, 4]))
    if k is not None and k < nw:
        cut = np.sort(np.abs(W), axis=1)[:, -k][:, None]
        W = np.where(np.abs(W) >= cut, W, 0.0)
    W /= np.where(W.sum(axis=1, keepdims=True) > 0, W.sum(axis=1, keepdims=True), 1.0)
    V = rng.normal(size=(nv, 3))
    return skel, col, V, W


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(binding_case(), st.sampled_from([None, True, False]), st.booleans())
def test_binding_matches_per_bone_and_per_vertex_loops(backend, case, sparse, copy):
    skel, col, V, W = case
    T = kl.forward_kinematics(skel)
    ref_lbs = lbs_loop(V, col, T, W)
    ref_dqs = dqs_loop(V, col, T, W)
    for Wx in (W, sp.csr_matrix(W)):
        skin = kl.SkinBinding(V, Wx, col, sparse=sparse, check=False, copy=copy)
        assert skin.sparse == (sp.issparse(Wx) if sparse is None else sparse)
        assert skin.backend == backend
        np.testing.assert_allclose(skin.lbs(T), ref_lbs, atol=1e-10)
        np.testing.assert_allclose(skin.dqs(T), ref_dqs, atol=1e-9)
        np.testing.assert_allclose(skin.lbs(T), ref_lbs, atol=1e-10)  # the lazily built product, again


def test_sparse_lbs_edge_cases(backend):
    # Negative weights, empty rows, unsorted and duplicate CSR entries, bones without a column and
    # columns without a bone, float32 input, more vertices than one block.
    rng = np.random.default_rng(7)
    skel = kl.demo_rig("character").skeleton.at(rng.uniform(-40, 40, (15, 3)))
    col = np.full(15, -1)
    col[rng.permutation(15)[:11]] = rng.permutation(13)[:11]  # 4 bones without a column, gaps among 13
    col[col == col.max()] = 12  # max(weight_index) + 1 = 13 columns
    nv = 2 * 2048 + 17
    W = random_weights(rng, nv, 13, k=4)
    W[rng.random(W.shape) < 0.05] = -1e-4
    W[::97] = 0.0  # empty rows: those vertices go to the origin, as the per-bone loop says
    V = rng.normal(size=(nv, 3))
    T = kl.forward_kinematics(skel)
    ref = lbs_loop(V, col, T, W)
    csr = sp.csr_matrix(W)
    rows = np.repeat(np.arange(nv), np.diff(csr.indptr))
    # Every entry split in two halves, each row's entries in reverse order: duplicates must add up.
    r2, c2 = np.r_[rows, rows][::-1], np.r_[csr.indices, csr.indices][::-1]
    d2 = np.r_[csr.data, csr.data][::-1] / 2
    by_row = np.argsort(r2, kind="stable")
    messy = sp.csr_matrix((d2[by_row], c2[by_row], 2 * csr.indptr), shape=csr.shape)
    assert not messy.has_sorted_indices
    for Wx in (csr, messy):
        for copy in (True, False):
            np.testing.assert_allclose(kl.SkinBinding(V, Wx, col, check=False, copy=copy).lbs(T), ref, atol=1e-10)
    # float32 input is computed in float64: as the loop on the float32 values, made float64.
    V32, T32, W32 = V.astype(np.float32), T.astype(np.float32), W.astype(np.float32)
    ref32 = lbs_loop(V32.astype(float), col, T32.astype(float), W32.astype(float))
    for copy in (True, False):
        skin = kl.SkinBinding(V32, sp.csr_matrix(W32), col, check=False, copy=copy)
        np.testing.assert_allclose(skin.lbs(T32), ref32, atol=1e-10)
    skel = kl.Skeleton(skel.parent, skel.rest_T, skel.length, col)
    with pytest.warns(kl.KinlabWarning) as rec:
        np.testing.assert_allclose(kl.linear_blend_skinning(V, skel, T, csr), ref, atol=1e-10)
    messages = [str(w.message) for w in rec]
    assert len(messages) == 2 and "is the most negative of" in messages[0], messages
    assert "rows do not sum to 1 (row 0 sums to 0)" in messages[1]  # row 0 is empty
    bad = csr.copy()
    bad.data[5] = np.nan
    for copy in (True, False):
        with pytest.raises(kl.WeightsError, match="W: NaN or inf at index"):
            kl.SkinBinding(V, bad, col, check=False, copy=copy).lbs(T)


_FIRST_USE = """
import sys, numpy as np, scipy.sparse as sp, kinlab as kl
assert "numba" not in sys.modules  # importing kinlab compiles nothing
skin = kl.SkinBinding(np.eye(3), sp.csr_matrix(np.eye(3)), check=False)
T = np.eye(4)[None].repeat(3, axis=0)
T[:, :3, 3] = [[1, 0, 0], [0, 2, 0], [0, 0, 3]]
assert skin.backend == "numba"
np.testing.assert_allclose(skin.lbs(T), np.eye(3) + np.diag([1.0, 2, 3]))
"""


@pytest.mark.parametrize("cache", ["dir", "none"])
def test_numba_kernel_compiles_on_first_use_and_caches_where_it_can(cache, tmp_path):
    pytest.importorskip("numba", reason="numba (the `fast` extra) is not installed")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "KINLAB_NO_NUMBA"))}
    env["PYTHONPATH"] = os.pathsep.join([str(Path(kl.__file__).parents[1]), env.get("PYTHONPATH", "")])
    if cache == "dir":
        env["NUMBA_CACHE_DIR"] = str(tmp_path)
    else:  # no writable cache directory anywhere: the kernel is compiled for this process only
        env["NUMBA_CACHE_LOCATOR_CLASSES"] = "IPythonCacheLocator"  # finds nothing outside IPython
    out = subprocess.run([sys.executable, "-c", _FIRST_USE], env=env, capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    cached = list(tmp_path.rglob("*lbs_ell*.nbi"))  # the kernel of a bound sparse W with rows of one width
    assert len(cached) == (cache == "dir"), cached


_FORK_AFTER_USE = """
import multiprocessing, numpy as np, kinlab as kl
rig = kl.demo_rig("character")
posed = rig.deform()  # the parent has run the parallel kernels: their threads exist
def child(_):
    return float(np.abs(rig.deform() - posed).max())
with multiprocessing.get_context("fork").Pool(2) as pool:
    assert pool.map_async(child, range(2)).get(timeout=60) == [0.0, 0.0]
"""


def test_forked_children_skin_after_the_parent_did():
    # numba's OpenMP layer kills a forked child of a process that used it; kinlab keeps to its own pool.
    pytest.importorskip("numba", reason="numba (the `fast` extra) is not installed")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_THREADING", "KINLAB_NO_NUMBA"))}
    env["PYTHONPATH"] = os.pathsep.join([str(Path(kl.__file__).parents[1]), env.get("PYTHONPATH", "")])
    out = subprocess.run(
        [sys.executable, "-c", _FORK_AFTER_USE], env=env, capture_output=True, text=True, timeout=180, check=False
    )
    assert out.returncode == 0, out.stderr


def test_binding_reused_across_poses_and_independent_of_later_edits():
    rig = kl.demo_rig("character")
    skel = rig.skeleton
    W = rig.weights.copy()
    skin = kl.SkinBinding(rig.vertices, W, skel.weight_index)
    W[:] = 0.0  # the binding copied what it needs
    rng = np.random.default_rng(4)
    for _ in range(3):
        T = kl.forward_kinematics(skel, rng.uniform(-40, 40, (skel.n_bones, 3)))
        np.testing.assert_allclose(skin.lbs(T), lbs_loop(rig.vertices, skel.weight_index, T, rig.weights), atol=1e-12)
        np.testing.assert_allclose(
            skin.dqs(T), kl.dual_quaternion_skinning(rig.vertices, skel, T, rig.weights), atol=1e-12
        )
    assert repr(skin) == f"SkinBinding({len(rig.vertices)} vertices, 15 bones, {skel.n_weights} weight columns, dense)"
    assert kl.SkinBinding(rig.vertices, sp.csr_matrix(rig.weights), skel.weight_index).sparse


def test_binding_validates_once_and_names_what_is_wrong():
    V = np.zeros((3, 3))
    W = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    with pytest.raises(kl.WeightsError, match=r"weight_index: expected columns in \[-1, 2\)"):
        kl.SkinBinding(V, W, [0, 2])
    with pytest.raises(kl.WeightsError, match=r"bones \[0, 1\] share weights column 1"):
        kl.SkinBinding(V, W, [1, 1, 0])
    with pytest.raises(kl.WeightsError, match=r"W: expected 3 rows"):
        kl.SkinBinding(V, W[:2])
    W_nan = W.copy()
    W_nan[1, 1] = np.inf
    for Wx in (W_nan, sp.csr_matrix(W_nan)):
        with pytest.raises(kl.KinlabError, match=r"W: NaN or inf at index \(1, 1\)"):
            kl.SkinBinding(V, Wx, check=False)
    skin = kl.SkinBinding(V, W, [1, -1, 0])
    with pytest.raises(kl.ShapeError, match=r"T: expected shape \(3, 4, 4\)"):
        skin.lbs(np.eye(4)[None].repeat(2, axis=0))
    T = np.eye(4)[None].repeat(3, axis=0)
    T[0, :3, 3] = [1, 0, 0]  # bone 0 drives column 1
    np.testing.assert_allclose(skin.lbs(T), [[0, 0, 0], [0.5, 0, 0], [1, 0, 0]], atol=1e-15)


def test_quaternion_multiply_composes_rotations():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(6)
    a, b = rng.normal(size=(5, 4)), rng.normal(size=(5, 4))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    ab = kl.quaternion_multiply(a, b)
    wxyz = lambda q: Rotation.from_quat(np.roll(q, -1, axis=-1))  # scipy stores (x, y, z, w)
    np.testing.assert_allclose(wxyz(ab).as_matrix(), (wxyz(a) * wxyz(b)).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(kl.quaternion_multiply(a[0], b), kl.quaternion_multiply(a[:1].repeat(5, 0), b))
    np.testing.assert_allclose(kl.quaternion_multiply([1, 0, 0, 0], b), b)  # the identity
    with pytest.raises(kl.ShapeError, match=r"b: expected shape \(\.\.\., 4\), got \(3,\)"):
        kl.quaternion_multiply(a, [1, 0, 0])
    with pytest.raises(kl.ShapeError, match="do not broadcast"):
        kl.quaternion_multiply(a, b[:2])


# --- deform: the skinning methods by name, with normals ----------------------------------------------


def rotations_only(T):
    """T with its translations removed: what turns a normal."""
    R = T.copy()
    R[:, :3, 3] = 0.0
    return R


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(binding_case(), st.booleans())
def test_deform_normals_are_the_rest_normals_turned_by_the_blend(backend, case, sparse):
    # LBS turns a normal by the blended 3x3 (the loop over bones, translations left out); DQS by
    # the blended unit quaternion (the per-vertex loop on pure rotations): the shader's rules.
    skel, col, V, W = case
    T = kl.forward_kinematics(skel)
    F = np.random.default_rng(len(V)).integers(0, len(V), (len(V), 3))  # any triangles give some normals
    N0 = kl.vertex_normals(V, F)
    refs = {"lbs": (lbs_loop(V, col, T, W), lbs_loop(N0, col, rotations_only(T), W))}
    refs["dqs"] = (dqs_loop(V, col, T, W), dqs_loop(N0, col, rotations_only(T), W))
    skin = kl.SkinBinding(V, sp.csr_matrix(W) if sparse else W, col, faces=F, check=False)
    assert set(kl.SKINNING_METHODS) == set(refs)
    for method, (ref_P, ref_N) in refs.items():
        P, N = skin.deform(T, method, normals=True)
        np.testing.assert_allclose(P, ref_P, atol=1e-9)
        length = np.linalg.norm(ref_N, axis=1, keepdims=True)
        moved = length[:, 0] > 1e-9  # a vertex without weights has no normal
        np.testing.assert_allclose(N[moved], (ref_N / np.where(length > 0, length, 1))[moved], atol=1e-8)
        np.testing.assert_allclose(skin.deform(T, method), ref_P, atol=1e-9)


def test_rigid_parts_keep_their_normals_in_every_method(backend):
    # Each part of the character follows one bone: its posed normals are those of the posed mesh.
    rig = kl.demo_rig("character")
    skel = rig.skeleton
    bone = np.asarray(rig.weights.argmax(axis=1))
    W = np.eye(skel.n_weights)[bone]
    rng = np.random.default_rng(9)
    T = kl.forward_kinematics(skel, rng.uniform(-60, 60, (skel.n_bones, 3)))
    skin = kl.SkinBinding(rig.vertices, W, skel.weight_index, faces=rig.faces)
    np.testing.assert_allclose(skin.rest_normals, kl.vertex_normals(rig.vertices, rig.faces))
    for method in kl.SKINNING_METHODS:
        P, N = skin.deform(T, method, normals=True)
        # a face whose corners follow different bones bends; compare where all neighbours agree
        same = np.ones(len(P), bool)
        for f in rig.faces:
            if len(set(bone[f])) > 1:
                same[f] = False
        np.testing.assert_allclose(N[same], kl.vertex_normals(P, rig.faces)[same], atol=1e-9)


def test_deform_names_the_methods_and_needs_faces_for_normals():
    skin = kl.SkinBinding(np.eye(3), np.eye(3))
    T = np.eye(4)[None].repeat(3, axis=0)
    with pytest.raises(kl.KinlabValueError, match=r"method: expected one of \['lbs', 'dqs'\], got 'LBS'"):
        skin.deform(T, "LBS")
    with pytest.raises(kl.KinlabValueError, match="no faces; pass faces="):
        skin.deform(T, normals=True)
    with pytest.raises(kl.KinlabValueError, match=r"faces \(flattened\)\[3\] = 3 is out of range"):
        kl.SkinBinding(np.eye(3), np.eye(3), faces=[[0, 1, 2], [3, 0, 1]])
    rig = kl.demo_rig("finger")
    with pytest.raises(kl.KinlabValueError, match=r"expected one of \['lbs', 'dqs'\]"):
        rig.deform(method="rigid")
    pose = np.random.default_rng(3).uniform(-40, 40, (rig.skeleton.n_bones, 3))
    T = kl.forward_kinematics(rig.skeleton, pose)
    P, N = rig.deform(pose, "dqs", normals=True)
    skin = kl.SkinBinding(rig.vertices, rig.weights, rig.skeleton.weight_index, faces=rig.faces)
    np.testing.assert_allclose(P, skin.dqs(T), atol=1e-12)
    np.testing.assert_allclose(N, skin.deform(T, "dqs", normals=True)[1], atol=1e-12)


def test_threads_change_nothing_but_the_speed(backend):
    rng = np.random.default_rng(10)
    skel = kl.demo_rig("character").skeleton.at(rng.uniform(-40, 40, (15, 3)))
    V = rng.normal(size=(3000, 3))
    W = random_weights(rng, 3000, skel.n_weights)
    T = kl.forward_kinematics(skel)
    ref = lbs_loop(V, skel.weight_index, T, W)
    for Wx in (W, sp.csr_matrix(W)):
        for threads in (None, 1):
            np.testing.assert_allclose(
                kl.SkinBinding(V, Wx, skel.weight_index, threads=threads).lbs(T), ref, atol=1e-10
            )
    with pytest.raises(kl.KinlabValueError, match="threads: expected 1 to"):
        kl.SkinBinding(V, W, skel.weight_index, threads=0)


def test_every_compiled_kernel_gives_the_same_bits(monkeypatch):
    # A binding's dense copy (SIMD across vertices), dense weights as given (row by row), sparse rows of
    # one width (fixed-width) or not (CSR), bound or as given: each kernel adds a vertex's weighted
    # transforms in column order, one fused multiply-add each, so all agree exactly, on any number of
    # threads, normals too.  More vertices than a block, ragged last blocks, odd and even column counts.
    pytest.importorskip("numba", reason="numba (the `fast` extra) is not installed")
    monkeypatch.delenv("KINLAB_NO_NUMBA", raising=False)
    rng = np.random.default_rng(12)
    nv = 3 * 1024 + 101
    V = rng.normal(size=(nv, 3))
    faces = rng.integers(0, nv, (2 * nv, 3))
    for nw in (7, 8):
        skel = kl.Skeleton.from_joints(np.cumsum(rng.normal(size=(nw + 1, 3)), axis=0)).at(
            rng.uniform(-40, 40, (nw, 3))
        )
        T = kl.forward_kinematics(skel)
        even = random_weights(rng, nv, nw, k=3)  # 3 weights in every row
        uneven = even.copy()
        uneven[::2] = np.eye(nw)[rng.integers(0, nw, len(uneven[::2]))]  # half the rows have one weight
        for W, fixed_width in ((even, True), (uneven, False)):
            ref = lbs_loop(V, skel.weight_index, T, W)
            results = []
            for Wx in (W, sp.csr_matrix(W)):
                for copy in (True, False):
                    for threads in (1, None):
                        skin = kl.SkinBinding(V, Wx, skel.weight_index, faces=faces, copy=copy, threads=threads)
                        assert skin.backend == "numba"
                        if skin.sparse and copy:  # both sparse layouts are exercised
                            assert (skin._ell is not None) == fixed_width
                        P, N = skin.deform(T, normals=True)
                        np.testing.assert_allclose(P, ref, atol=1e-10)
                        results.append((P, N))
            for P, N in results[1:]:
                np.testing.assert_array_equal(P, results[0][0])
                np.testing.assert_array_equal(N, results[0][1])


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(binding_case())
def test_compiled_kernels_agree_bit_for_bit_on_drawn_rigs(monkeypatch, case):
    # The same rule as above on small drawn cases: one column, one vertex, empty rows, negative weights,
    # columns without a bone.
    pytest.importorskip("numba", reason="numba (the `fast` extra) is not installed")
    monkeypatch.delenv("KINLAB_NO_NUMBA", raising=False)
    skel, col, V, W = case
    T = kl.forward_kinematics(skel)
    first = kl.SkinBinding(V, W, col, check=False).lbs(T)
    for Wx in (W, sp.csr_matrix(W)):
        for copy in (True, False):
            np.testing.assert_array_equal(kl.SkinBinding(V, Wx, col, check=False, copy=copy).lbs(T), first)


def test_fixed_width_rows_hold_exactly_the_csr_entries():
    from kinlab.skinning import _fixed_width

    rng = np.random.default_rng(13)
    W = random_weights(rng, 500, 9, k=4)
    W[rng.random(W.shape) < 0.03] = 0.0  # a few rows one or two short (some maybe empty)
    csr = sp.csr_matrix(W)
    columns, weights = _fixed_width(csr)
    assert columns.shape == weights.shape == (500, np.diff(csr.indptr).max())
    dense = np.zeros_like(W)
    np.add.at(dense, (np.arange(500)[:, None].repeat(columns.shape[1], 1), columns), weights)  # padding adds 0
    np.testing.assert_array_equal(dense, W)
    np.testing.assert_array_equal(_fixed_width(sp.csr_matrix(np.eye(9)))[0], np.arange(9)[:, None])  # one-hot
    lopsided = np.zeros((100, 9))
    lopsided[:, 0] = 1.0
    lopsided[0] = 1 / 9  # one full row: padding every other row to 9 would be 8 of every 9 entries
    assert _fixed_width(sp.csr_matrix(lopsided)) is None


def test_one_call_sees_weights_changed_in_place(backend):
    # The one-call functions keep nothing between calls: an array edited in place is read anew.
    rng = np.random.default_rng(11)
    skel = kl.demo_rig("character").skeleton.at(rng.uniform(-40, 40, (15, 3)))
    V = rng.normal(size=(200, 3))
    W = random_weights(rng, 200, skel.n_weights)
    T = kl.forward_kinematics(skel)
    for _ in range(2):
        np.testing.assert_allclose(kl.linear_blend_skinning(V, skel, T, W), lbs_loop(V, skel.weight_index, T, W))
        np.testing.assert_allclose(kl.dual_quaternion_skinning(V, skel, T, W), dqs_loop(V, skel.weight_index, T, W))
        W[:] = np.roll(W, 1, axis=1)
    W[5, 0] = np.nan
    with pytest.raises(kl.KinlabValueError, match=r"W: NaN or inf at index \(5, 0\)"):
        kl.linear_blend_skinning(V, skel, T, W)


# --- influences: the one "k strongest weights" rule ---------------------------------------------------


@st.composite
def weights_with_orphans(draw):
    """Weights with negatives, zeros and ties, a weight_index with bones lacking columns and
    columns lacking bones."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    nv, nw = draw(st.integers(1, 30)), draw(st.integers(1, 9))
    W = rng.choice([0.0, 0.25, -0.25, 0.5], size=(nv, nw)) + rng.normal(size=(nv, nw)) * (rng.random((nv, nw)) < 0.5)
    n = nw + 2
    col = np.full(n, -1)
    col[rng.permutation(n)[:nw]] = rng.permutation(nw)
    col[rng.random(n) < 0.2] = -1
    col[np.argmax(col)] = nw - 1 if col.max() >= 0 else -1
    if col.max() < nw - 1:
        col[0] = nw - 1
    return W, col


@settings(max_examples=60, deadline=None)
@given(weights_with_orphans(), st.one_of(st.none(), st.integers(1, 6)), st.booleans())
def test_influences_equal_a_per_vertex_sort(case, k, sparse):
    W, col = case
    bone_of = {int(c): i for i, c in enumerate(col) if c >= 0}
    bones, weights = kl.influences(sp.csr_matrix(W) if sparse else W, col, k)
    counts = [sum(1 for c in bone_of if W[j, c] != 0) for j in range(len(W))]
    width = k if k is not None else max(max(counts), 1)
    assert bones.shape == weights.shape == (len(W), width)
    for j, row in enumerate(W):  # brute force: sort the usable entries by |w|, ties to the lower column
        ranked = sorted((c for c in bone_of if row[c] != 0), key=lambda c: (-abs(row[c]), c))[:width]
        expect_b = [bone_of[c] for c in ranked] + [0] * (width - len(ranked))
        expect_w = [row[c] for c in ranked] + [0.0] * (width - len(ranked))
        assert bones[j].tolist() == expect_b
        assert weights[j].tolist() == expect_w  # as given: negative, not renormalised


def test_influences_locked_columns_first_and_bad_k():
    W = np.array([[0.1, 0.5, -0.3, 0.0], [0.0, 0.2, 0.2, 0.6]])
    b, w = kl.influences(W, k=2, locked=[0, 3])
    assert b.tolist() == [[0, 1], [3, 1]] and w.tolist() == [[0.1, 0.5], [0.6, 0.2]]
    with pytest.raises(kl.KinlabValueError, match="k: expected at least 1 influence per vertex, got 0"):
        kl.influences(W, k=0)
