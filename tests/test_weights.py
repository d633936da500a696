"""Automatic skinning weights (bone heat, envelope), the cotangent Laplacian, and weight painting."""

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay
from strategies import random_rotation

import kinlab as kl
from kinlab import weights as kw

METHODS = list(kw.WEIGHT_METHODS)
N_AROUND = 12


def chain_rig(lengths=(0.4, 0.3, 0.3), radius=0.08, n_along=31):
    """Bones along +x inside one closed tube; vertex ring r sits at x = r·L/(n_along-1)."""
    joints = np.column_stack([np.concatenate([[0], np.cumsum(lengths)]), np.zeros(len(lengths) + 1), np.zeros(4)])
    skel = kl.Skeleton.from_joints(joints)
    V, F = kl.tube_mesh(joints[0], joints[-1], radius, n_around=N_AROUND, n_along=n_along)
    return V, F, skel


def moved(skel, G, scale=1.0):
    """The skeleton under the similarity x -> scale·G x (G rigid 4x4)."""
    rest = skel.rest_T.copy()
    rest[:, :3, 3] *= scale
    return kl.Skeleton(skel.parent, G @ rest, skel.length * scale, skel.weight_index, names=skel.names)


def apply(G, V, scale=1.0):
    return scale * V @ G[:3, :3].T + G[:3, 3]


# --- the cotangent Laplacian ---------------------------------------------------------------------


def laplacian_loop(V, F):
    """Triangle by triangle, angle by angle: L[i, j] += cot(angle opposite ij) / 2."""
    L = np.zeros((len(V), len(V)))
    for tri in F:
        for c in range(3):
            o, i, j = tri[c], tri[(c + 1) % 3], tri[(c + 2) % 3]
            u, v = V[i] - V[o], V[j] - V[o]
            angle = np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1))
            L[i, j] += 0.5 / np.tan(angle)
            L[j, i] += 0.5 / np.tan(angle)
    return L - np.diag(L.sum(axis=1))


def test_cotangent_laplacian_matches_a_triangle_loop():
    V, F = kl.tube_mesh([0, 0, 0], [1, 0.2, 0], 0.3, n_around=5, n_along=4, taper=0.5)
    V = V + np.random.default_rng(0).normal(scale=0.03, size=V.shape)
    np.testing.assert_allclose(kl.cotangent_laplacian(V, F).toarray(), laplacian_loop(V, F), atol=1e-12)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_cotangent_laplacian_symmetric_with_constants_in_its_null_space(seed):
    rng = np.random.default_rng(seed)
    V, F = kl.tube_mesh([0, 0, 0], [1, 0, 0], 0.2, n_around=6, n_along=5)
    V = V + rng.normal(scale=0.05, size=V.shape)
    L = kl.cotangent_laplacian(V, F).toarray()
    np.testing.assert_allclose(L, L.T, atol=1e-12)
    np.testing.assert_allclose(L @ np.ones(len(V)), 0, atol=1e-10)
    assert np.linalg.eigvalsh(L).max() < 1e-9  # negative semi-definite: -uᵀLu is an energy


def test_cotangent_laplacian_is_exact_on_linear_functions_of_a_planar_mesh():
    rng = np.random.default_rng(3)
    xy = np.vstack([rng.uniform(0.1, 0.9, (40, 2)), [[0, 0], [1, 0], [0, 1], [1, 1]]])
    F = Delaunay(xy).simplices
    V = np.column_stack([xy, np.zeros(len(xy))])
    interior = (xy > 0.05).all(axis=1) & (xy < 0.95).all(axis=1)
    L = kl.cotangent_laplacian(V, F)
    f = 2 * xy[:, 0] - 3 * xy[:, 1] + 1
    np.testing.assert_allclose((L @ f)[interior], 0, atol=1e-10)


# --- the visibility test --------------------------------------------------------------------------


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.3, 1.0, 4.0]))
def test_grid_visibility_equals_brute_force_over_all_triangles(seed, cell):
    """The grid only chooses which triangles to test; the answer must be that of all of them,
    here found by solving P + s·D = o + u·e1 + v·e2 for every (segment, triangle) pair."""
    rng = np.random.default_rng(seed)
    parts = [kl.tube_mesh(rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3), 0.3, n_around=8, n_along=4) for _ in range(3)]
    V = np.vstack([p[0] for p in parts])
    F = np.vstack([p[1] + i * len(parts[0][0]) for i, p in enumerate(parts)])
    src = rng.integers(0, len(V), 300)
    Q = rng.uniform(-1.5, 1.5, (300, 3))
    old = kw._CELL
    try:
        kw._CELL = cell
        clear = kw._Occlusion(V, F).clear(src, Q)
    finally:
        kw._CELL = old
    P, D = V[src], Q - V[src]
    T = V[F]
    A = np.stack(
        np.broadcast_arrays(D[:, None], -(T[None, :, 1] - T[None, :, 0]), -(T[None, :, 2] - T[None, :, 0])), -1
    )
    rhs = T[None, :, 0] - P[:, None]
    ok = np.abs(np.linalg.det(A)) > 1e-12
    sol = np.linalg.solve(np.where(ok[..., None, None], A, np.eye(3)), rhs[..., None])[..., 0]
    s, u, v = sol[..., 0], sol[..., 1], sol[..., 2]
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (s > 1e-6) & (s < 1 - 1e-6)
    hit &= ~(F[None] == src[:, None, None]).any(axis=2)  # a triangle at the start vertex never blocks
    np.testing.assert_array_equal(clear, ~hit.any(axis=1))
    assert 0.1 < clear.mean() < 0.9  # both answers occur


# --- automatic weights ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", ["finger", "character"])
def test_weights_are_non_negative_and_sum_to_one(name, method):
    rig = kl.demo_rig(name)
    W = kl.automatic_weights(rig.vertices, rig.faces, rig.skeleton, method)
    assert W.shape == (len(rig.vertices), rig.skeleton.n_weights)
    assert (W >= 0).all()
    np.testing.assert_allclose(W.sum(axis=1), 1, atol=1e-12)
    kl.check_weights(W)


@pytest.mark.parametrize("method", METHODS)
def test_bone_weight_is_one_along_its_segment_and_decays_away_from_it(method):
    lengths, radius = (0.6, 0.5, 0.5), 0.08
    V, F, skel = chain_rig(lengths, radius, n_along=51)
    W = kl.automatic_weights(V, F, skel, method)
    x = V[:, 0]
    ring = np.arange(len(V)) // N_AROUND
    ring_x = x[:-2:N_AROUND]
    ends = np.concatenate([[0], np.cumsum(lengths)])
    for i in range(3):
        # Two radii from its joints, a vertex is (almost) all its nearest bone's.
        inside = (x > ends[i] + 2 * radius) & (x < ends[i + 1] - 2 * radius) & (ring < len(ring_x))
        assert W[inside, i].min() > 0.9, (i, W[inside, i].min())
        mean = np.bincount(ring[:-2], W[:-2, i]) / N_AROUND  # per ring, along x
        after, before = ring_x > ends[i + 1], ring_x < ends[i]
        assert (np.diff(mean[after]) <= 1e-9).all()  # falls as x moves away past the tip
        assert (np.diff(mean[before]) >= -1e-9).all()  # and rises towards the tail
        far = (ring_x > ends[i + 1] + 0.3) | (ring_x < ends[i] - 0.3)
        assert mean[far].max(initial=0) < 0.05


@pytest.mark.parametrize("method", METHODS)
def test_finger_weights_blend_half_and_half_at_a_joint(method):
    rig = kl.demo_rig("finger")
    W = kl.automatic_weights(rig.vertices, rig.faces, rig.skeleton, method)
    x = rig.vertices[:, 0]
    assert W[np.abs(x - 0.2) < 0.02, 0].min() > 0.95
    assert 0.4 < W[np.abs(x - 0.4) < 0.005, 0].mean() < 0.6


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.01, 100.0), st.sampled_from(METHODS))
def test_weights_invariant_to_rigid_motion_and_uniform_scale(seed, scale, method):
    rng = np.random.default_rng(seed)
    V, F, skel = chain_rig(n_along=21)
    G = np.eye(4)
    G[:3, :3], G[:3, 3] = random_rotation(rng), rng.normal(scale=5, size=3)
    W = kl.automatic_weights(V, F, skel, method)
    W2 = kl.automatic_weights(apply(G, V, scale), F, moved(skel, G, scale), method)
    np.testing.assert_allclose(W2, W, atol=1e-7)


def test_heat_weights_of_a_multi_part_character_invariant_to_rigid_motion():
    rig = kl.demo_rig("character")
    G = np.eye(4)
    G[:3, :3], G[:3, 3] = random_rotation(np.random.default_rng(5)), [3.0, -1.0, 2.0]
    W = kl.automatic_weights(rig.vertices, rig.faces, rig.skeleton)
    W2 = kl.automatic_weights(apply(G, rig.vertices, 0.1), rig.faces, moved(rig.skeleton, G, 0.1))
    np.testing.assert_allclose(W2, W, atol=1e-7)


@pytest.mark.parametrize("method", METHODS)
def test_skinned_rest_pose_is_the_mesh(method):
    rig = kl.demo_rig("character")
    skel = rig.skeleton
    T = kl.forward_kinematics(skel)
    for sparse in (False, True):
        W = kl.automatic_weights(rig.vertices, rig.faces, skel, method, sparse=sparse)
        np.testing.assert_allclose(kl.linear_blend_skinning(rig.vertices, skel, T, W), rig.vertices, atol=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_sparse_output_equals_dense_and_skins_the_same(method):
    rig = kl.demo_rig("character")
    skel = rig.skeleton
    W = kl.automatic_weights(rig.vertices, rig.faces, skel, method)
    S = kl.automatic_weights(rig.vertices, rig.faces, skel, method, sparse=True)
    assert sp.isspmatrix_csr(S) and S.nnz == np.count_nonzero(W) < W.size
    np.testing.assert_array_equal(S.toarray(), W)
    T = kl.forward_kinematics(skel, skel.clamp(np.full((skel.n_bones, 3), 30.0)))
    np.testing.assert_allclose(
        kl.linear_blend_skinning(rig.vertices, skel, T, S), kl.linear_blend_skinning(rig.vertices, skel, T, W)
    )


def test_columns_follow_weight_index_and_unweighted_bones_get_nothing():
    V, F, skel = chain_rig()
    wi = np.array([2, -1, 0])  # bone 0 -> column 2, bone 1 -> none, bone 2 -> column 0; column 1 unused
    skel2 = kl.Skeleton(skel.parent, skel.rest_T, skel.length, wi)
    W = kl.automatic_weights(V, F, skel2)
    assert W.shape == (len(V), 3)
    np.testing.assert_array_equal(W[:, 1], 0)
    x = V[:, 0]
    assert W[x < 0.2, 2].min() > 0.9 and W[x > 0.9, 0].min() > 0.9
    np.testing.assert_array_equal(kl.bone_columns(skel2, [0, 2]), [2, 0])
    with pytest.raises(kl.WeightsError, match=r"bone 1 \('bone1'\) has weight_index -1"):
        kl.bone_columns(skel2, "bone1")


def test_multi_part_mesh_each_part_follows_its_own_bone():
    """One closed tube per bone, overlapping at the joints (like the course robot arm)."""
    skel = chain_rig((0.6, 0.5, 0.5))[2]
    ends = kl.tails(skel).tolist() + [kl.tips(skel)[-1].tolist()]
    parts = [kl.tube_mesh(np.add(ends[i], [-0.03, 0, 0]), np.add(ends[i + 1], [0.03, 0, 0]), 0.08) for i in range(3)]
    V = np.vstack([p[0] for p in parts])
    F = np.vstack([p[1] + i * len(parts[0][0]) for i, p in enumerate(parts)])
    part = np.arange(len(V)) // len(parts[0][0])
    W = kl.automatic_weights(V, F, skel)
    assert (W >= 0).all()
    np.testing.assert_allclose(W.sum(axis=1), 1, atol=1e-12)
    for i in range(3):
        away = (part == i) & (V[:, 0] > ends[i][0] + 0.16) & (V[:, 0] < ends[i + 1][0] - 0.16)
        assert W[away, i].min() > 0.9  # two radii from its joints, a part is its own bone's


def test_mesh_with_a_hole_and_a_non_manifold_edge():
    V, F, skel = chain_rig()
    F = np.delete(F, [40, 41, 42, 52, 53], axis=0)  # a hole in the side of the first bone's part
    # A fin: a third triangle on an existing edge (non-manifold), its tip outside the tube.
    e = F[100, :2]
    V = np.vstack([V, V[e].mean(axis=0) + [0, 0.0, 0.3]])
    F = np.vstack([F, [e[1], e[0], len(V) - 1]])
    edges = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    counts = np.unique(edges, axis=0, return_counts=True)[1]
    assert (counts == 1).any() and (counts == 3).any()
    W = kl.automatic_weights(V, F, skel)
    assert (W >= 0).all()
    np.testing.assert_allclose(W.sum(axis=1), 1, atol=1e-12)
    ref = kl.automatic_weights(*chain_rig()[:2], skel)
    assert np.abs(W[: len(ref)] - ref).max() < 0.2  # the defects change the weights only locally
    assert W[-1].argmax() == W[e].sum(axis=0).argmax()  # the fin follows the bone of its edge


def test_a_mesh_split_at_a_seam_is_welded_back():
    """Exporters split vertices at UV seams; the copies must not get different weights (cracks)."""
    V, F, skel = chain_rig()
    seam = np.flatnonzero(np.arange(len(V) - 2) % N_AROUND == 0)  # one line of ring vertices
    copy = np.arange(len(V))
    copy[seam] = len(V) + np.arange(len(seam))  # faces on one side of the seam use copies
    side = (F % N_AROUND == N_AROUND - 1).any(axis=1) & (F < len(V) - 2).all(axis=1)
    F2 = np.where(side[:, None], copy[F], F)
    V2 = np.vstack([V, V[seam]])
    assert np.bincount(F2.ravel(), minlength=len(V2))[len(V) :].min() > 0  # really split
    W = kl.automatic_weights(V, F, skel)
    W2 = kl.automatic_weights(V2, F2, skel)
    np.testing.assert_array_equal(W2[len(V) :], W2[seam])
    np.testing.assert_allclose(W2[: len(V)], W, atol=1e-12)


def test_isolated_vertices_get_envelope_weights_silently():
    V, F, skel = chain_rig()
    V = np.vstack([V, [[0.05, 0.2, 0.0], [0.95, 0.2, 0.0]]])  # in no triangle
    W = kl.automatic_weights(V, F, skel)
    E = kl.automatic_weights(V, F, skel, "envelope")
    np.testing.assert_allclose(W[-2:], E[-2:])
    assert W[-2, 0] > 0.9 and W[-1, 2] > 0.9


def test_blind_component_falls_back_to_envelope_with_a_warning(monkeypatch):
    """A component from which no bone is visible makes the heat system singular."""
    V, F, skel = chain_rig()
    V2, F2 = kl.tube_mesh([0, 1, 0], [1, 1, 0], 0.1, n_around=N_AROUND, n_along=9)
    V, F = np.vstack([V, V2]), np.vstack([F, F2 + len(V)])
    second = np.arange(len(V)) >= len(V) - len(V2)
    clear = kw._Occlusion.clear
    monkeypatch.setattr(kw._Occlusion, "clear", lambda self, src, Q: clear(self, src, Q) & (self.V[src, 1] < 0.5))
    with pytest.warns(
        kl.KinlabWarning,
        match=r"from no vertex of 1 connected component\(s\) \(110 vertices, first: vertex 374\) is the nearest",
    ):
        W = kl.automatic_weights(V, F, skel)
    np.testing.assert_allclose(W[second], kl.automatic_weights(V, F, skel, "envelope")[second])
    np.testing.assert_allclose(W.sum(axis=1), 1, atol=1e-12)


def test_visibility_keeps_a_thin_limb_from_grabbing_a_thick_body():
    """A thin arm hangs beside a thick torso (separate parts): torso vertices facing the arm are
    nearer to the arm's bone, but it is hidden inside the arm, so the torso bone gets them."""
    tail, tip = np.array([[0.0, 0, 0], [0.31, 0, 0]]), np.array([[0.0, 1, 0], [0.31, 1, 0]])
    rest = np.stack([kl.rest_transform(a, b) for a, b in zip(tail, tip, strict=True)])
    skel = kl.Skeleton([-1, -1], rest, [1.0, 1.0])
    torso, arm = kl.tube_mesh(tail[0], tip[0], 0.2, n_around=24, n_along=11), kl.tube_mesh(tail[1], tip[1], 0.05)
    V, F = np.vstack([torso[0], arm[0]]), np.vstack([torso[1], arm[1] + len(torso[0])])
    is_torso = np.arange(len(V)) < len(torso[0])
    nearer_arm = is_torso & (np.linalg.norm(V[:, [0, 2]] - [0.31, 0], axis=1) < 0.2)
    assert nearer_arm.sum() >= 10
    W = kl.automatic_weights(V, F, skel)
    assert W[is_torso, 0].min() > 0.95 and W[~is_torso, 1].min() > 0.95
    blind = kl.automatic_weights(V, F, skel, visibility=False)
    assert blind[nearer_arm, 1].mean() > 0.4


# --- bad input -----------------------------------------------------------------------------------


def test_faces_out_of_range_or_mismatched_with_vertices():
    V, F, skel = chain_rig()
    with pytest.raises(
        kl.ShapeError, match=rf"F\[\d+\] = .* refers to vertex {len(V) - 1}, but V has {len(V) - 1} vertices"
    ):
        kl.automatic_weights(V[:-1], F, skel)
    with pytest.raises(kl.ShapeError, match=r"F\[0\] = \[-1, 1, 2\] refers to vertex -1"):
        kl.automatic_weights(V, np.vstack([[-1, 1, 2], F]), skel)
    with pytest.raises(kl.ShapeError, match=r"F: expected shape \(\*, 3\)"):
        kl.automatic_weights(V, F[:, :2], skel)
    with pytest.raises(kl.ShapeError, match=r"V: expected shape \(\*, 3\)"):
        kl.automatic_weights(V[:, :2], F, skel)
    with pytest.raises(kl.KinlabValueError, match="V: NaN or inf at index"):
        kl.automatic_weights(np.where(V == V.max(), np.nan, V), F, skel)
    with pytest.raises(kl.KinlabTypeError, match="F: expected integers"):
        kl.automatic_weights(V, F + 0.5, skel)


def test_degenerate_triangles_warn_and_are_left_out():
    V, F, skel = chain_rig()
    bad = np.vstack([F, [[0, 0, 1], [0, 1, 2]]])  # a repeated index; three collinear ring-0 points
    V = V.copy()
    V[1] = 0.5 * (V[0] + V[2])
    with pytest.warns(kl.KinlabWarning, match=r"F: \d+ of \d+ triangles have zero area \(first: F\[\d+\]"):
        W = kl.automatic_weights(V, bad, skel)
    assert np.isfinite(W).all() and (W >= 0).all()
    np.testing.assert_allclose(W.sum(axis=1), 1, atol=1e-12)
    L = kl.cotangent_laplacian(V, bad)
    assert np.isfinite(L.data).all()


def test_skeleton_without_weighted_bones_and_other_bad_arguments():
    V, F, skel = chain_rig()
    none = kl.Skeleton(skel.parent, skel.rest_T, skel.length, [-1, -1, -1])
    with pytest.raises(kl.WeightsError, match="none of its 3 bones has weight_index >= 0"):
        kl.automatic_weights(V, F, none)
    with pytest.raises(kl.KinlabValueError, match=r"method: expected one of \['heat', 'envelope'\], got 'bbw'"):
        kl.automatic_weights(V, F, skel, "bbw")
    with pytest.raises(kl.KinlabTypeError, match="skeleton: expected a kinlab Skeleton, got ndarray"):
        kl.automatic_weights(V, F, np.eye(4))
    with pytest.raises(kl.ShapeError, match="V: expected at least one vertex"):
        kl.automatic_weights(np.zeros((0, 3)), np.zeros((0, 3), int), skel)
    with pytest.warns(kl.KinlabWarning, match="F: no triangle with a non-zero area"):
        W = kl.automatic_weights(V, np.zeros((0, 3), int), skel)
    np.testing.assert_allclose(W, kl.automatic_weights(V, F, skel, "envelope"))
    with pytest.raises(kl.KinlabValueError, match="power: expected a positive"):
        kl.automatic_weights(V, F, skel, "envelope", power=0)


# --- post-processing -----------------------------------------------------------------------------


@st.composite
def weights_and_locks(draw, max_rows=30, max_cols=7):
    """Random non-negative weights (rows summing to 1, many zeros) and a random set of locked columns."""
    nv, nw = draw(st.integers(1, max_rows)), draw(st.integers(1, max_cols))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    W = rng.exponential(size=(nv, nw)) * (rng.uniform(size=(nv, nw)) < 0.6)
    W[np.arange(nv), rng.integers(0, nw, nv)] += 0.1
    W /= W.sum(axis=1, keepdims=True)
    locked = np.flatnonzero(rng.uniform(size=nw) < draw(st.sampled_from([0.0, 0.3])))
    if len(locked) == nw:
        locked = locked[:-1]
    return W, locked


def row_sums_ok(W, locked):
    """Rows sum to 1, except those whose locked weights alone exceed 1, or that have no unlocked
    weight left: they keep their locked sum (the module's renormalisation rules)."""
    lock_sum = W[:, locked].sum(axis=1)
    has_free = np.delete(W, locked, axis=1).sum(axis=1) > 0
    return np.allclose(W.sum(axis=1), np.where(has_free, np.maximum(1.0, lock_sum), lock_sum), atol=1e-12)


@pytest.mark.filterwarnings("ignore::kinlab.errors.KinlabWarning")  # rows with only locked weights
@settings(max_examples=40, deadline=None)
@given(weights_and_locks(), st.floats(0.1, 3.0))
def test_normalize_scales_only_unlocked_weights(data, factor):
    W, locked = data
    rng = np.random.default_rng(0)
    X = W * rng.uniform(0.5, 2.0, W.shape) * factor
    N = kl.normalize(X, locked)
    np.testing.assert_array_equal(N[:, locked], X[:, locked])
    assert row_sums_ok(N, locked)
    free = np.setdiff1d(np.arange(W.shape[1]), locked)
    # One factor per row for the unlocked part, so N_free ∝ X_free.
    Nf, Xf = N[:, free], X[:, free]
    np.testing.assert_allclose(Nf * Xf.sum(axis=1, keepdims=True), Xf * Nf.sum(axis=1, keepdims=True), atol=1e-12)


@pytest.mark.filterwarnings("ignore::kinlab.errors.KinlabWarning")  # rows whose locks fill k: tested below
@settings(max_examples=40, deadline=None)
@given(weights_and_locks(), st.integers(1, 5))
def test_prune_keeps_the_k_largest_influences(data, k):
    W, locked = data
    P = kl.prune(W, k, locked)
    np.testing.assert_array_equal(P[:, locked], W[:, locked])
    assert (P >= 0).all() and row_sums_ok(P, locked)
    for j in range(len(W)):  # brute force: which entries survive
        held = [c for c in locked if W[j, c] > 0]
        free = sorted((c for c in range(W.shape[1]) if c not in locked and W[j, c] > 0), key=lambda c: -W[j, c])
        keep = set(held) | set(free[: max(k - len(held), 0)])
        assert set(np.flatnonzero(P[j])) <= keep
        assert np.count_nonzero(P[j]) <= max(k, len(held))
        if np.isclose(W[j, list(keep)].sum(), 1.0) and not held:
            np.testing.assert_allclose(P[j, list(keep)], W[j, list(keep)] / W[j, list(keep)].sum(), atol=1e-12)


def test_prune_to_four_influences_sparse_in_sparse_out():
    rig = kl.demo_rig("character")
    W = kl.automatic_weights(rig.vertices, rig.faces, rig.skeleton, sparse=True)
    P = kl.prune(W, 4)
    assert sp.isspmatrix_csr(P) and np.diff(P.indptr).max() <= 4
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1, atol=1e-12)
    np.testing.assert_array_equal(P.toarray(), kl.prune(W.toarray(), 4))


def test_prune_warns_when_locked_weights_exceed_k():
    W = np.full((2, 4), 0.25)
    with pytest.warns(kl.KinlabWarning) as caught:
        P = kl.prune(W, 1, locked=[0, 1])
    assert "2 rows (first: row 0) have more than k = 1 non-zero locked weights" in str(caught[0].message)
    assert "2 rows (first: row 0) have no unlocked weight to scale" in str(caught[1].message)
    np.testing.assert_allclose(P, [[0.25, 0.25, 0, 0]] * 2)  # locked weights never change


@pytest.mark.filterwarnings("ignore::kinlab.errors.KinlabWarning")  # rows with only locked weights
@settings(max_examples=25, deadline=None)
@given(weights_and_locks(max_rows=1000), st.integers(0, 4), st.floats(0.1, 1.0))
def test_smooth_stays_a_partition_of_unity_and_smooths(data, iterations, step):
    V, F = kl.tube_mesh([0, 0, 0], [1, 0, 0], 0.2, n_around=6, n_along=5)
    W0, locked = data
    W = W0[np.arange(len(V)) % len(W0)]
    S = kl.smooth(W, F, iterations, step, locked)
    np.testing.assert_array_equal(S[:, locked], W[:, locked])
    assert (S >= 0).all() and row_sums_ok(S, locked)
    if not len(locked) and iterations:  # graph Dirichlet energy falls
        edges = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        energy = lambda X: ((X[edges[:, 0]] - X[edges[:, 1]]) ** 2).sum()
        assert energy(S) <= energy(W) + 1e-12
    np.testing.assert_allclose(kl.smooth(np.tile(W[:1], (len(V), 1)), F, iterations, step), W[:1].repeat(len(V), 0))


@settings(max_examples=30, deadline=None)
@given(weights_and_locks(max_rows=1000), st.floats(0.0, 1.0), st.floats(0.0, 0.5), st.sampled_from(kw.FALLOFFS))
def test_paint_sets_the_value_under_the_brush_and_fades_out(data, value, radius, falloff):
    V = kl.tube_mesh([0, 0, 0], [1, 0, 0], 0.2, n_around=6, n_along=5)[0]
    W0, locked = data
    W = W0[np.arange(len(V)) % len(W0)]
    column = int(np.setdiff1d(np.arange(W.shape[1]), locked)[0])
    brush = [0, 7]
    P = kl.paint(W, V, brush, column, value, radius=radius, falloff=falloff, locked=locked)
    np.testing.assert_array_equal(P[:, locked], W[:, locked])
    assert (P >= 0).all()
    np.testing.assert_allclose(P.sum(axis=1), 1, atol=1e-12)  # these W have locked sums < 1
    d = np.min(np.linalg.norm(V[:, None] - V[brush][None], axis=2), axis=1)
    far = d >= radius
    far[brush] = False
    np.testing.assert_array_equal(P[far], W[far])
    room = 1 - W[brush][:, locked].sum(axis=1)
    others = np.delete(W[brush], np.append(locked, column).astype(int), axis=1).sum(axis=1)
    expect = np.where(others > 0, np.minimum(value, room), room)
    np.testing.assert_allclose(P[brush, column], expect, atol=1e-12)


def test_paint_strength_falls_with_distance():
    V = np.column_stack([np.linspace(0, 1, 11), np.zeros(11), np.zeros(11)])
    W = np.tile([0.5, 0.5], (11, 1))
    P = kl.paint(W, V, [0], 0, 1.0, radius=0.55, falloff="smooth")
    assert P[0, 0] == 1.0 and (np.diff(P[:, 0]) <= 0).all() and P[6:, 0].tolist() == [0.5] * 5
    lin = kl.paint(W, V, [0], 0, 1.0, radius=0.5, falloff="linear")
    np.testing.assert_allclose(lin[:6, 0], 0.5 + 0.5 * (1 - V[:6, 0] / 0.5))
    S = kl.paint(sp.csr_matrix(W), V, [0], 0, 1.0, radius=0.55)
    assert sp.isspmatrix_csr(S)
    np.testing.assert_array_equal(S.toarray(), P)


def test_post_processing_bad_input():
    W = np.tile([0.5, 0.5], (3, 1))
    V = np.zeros((3, 3))
    with pytest.raises(kl.WeightsError, match="column 1 is locked; unlock it to paint it"):
        kl.paint(W, V, [0], 1, 1.0, locked=[1])
    with pytest.raises(kl.KinlabValueError, match=r"value: expected a weight in \[0, 1\], got 1.5"):
        kl.paint(W, V, [0], 0, 1.5)
    with pytest.raises(kl.KinlabValueError, match=r"column\[0\] = 2 is out of range"):
        kl.paint(W, V, [0], 2, 1.0)
    with pytest.raises(kl.KinlabValueError, match=r"locked\[0\] = 5 is out of range"):
        kl.normalize(W, locked=[5])
    with pytest.raises(kl.KinlabValueError, match="k: expected at least 1"):
        kl.prune(W, 0)
    with pytest.raises(
        kl.ShapeError, match=r"F\[0\] = \[0, 1, 3\] refers to vertex 3, but W \(a row per vertex\) has 3 vertices"
    ):
        kl.smooth(W, [[0, 1, 3]])
    with pytest.warns(kl.KinlabWarning, match="1 rows .* cannot be normalised"):
        kl.normalize(np.array([[0.0, 0.0], [0.2, 0.2]]))


def test_cli_weights_writes_a_dmat_the_rig_reader_takes(tmp_path, capsys):
    from kinlab.cli import main

    out = tmp_path / "w.dmat"
    assert main(["weights", "demo:finger", "--prune", "2", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "heat weights: 1466 vertices x 4 columns" in text and "argmax agreement" in text
    W = kl.read_dmat(out)
    rig = kl.demo_rig("finger")
    np.testing.assert_allclose(W, kl.prune(kl.automatic_weights(rig.vertices, rig.faces, rig.skeleton), 2))
    assert main(["weights", "demo:dragon"]) == 1
    assert "demo rig 'dragon' does not exist" in capsys.readouterr().err


def test_heat_weights_on_the_course_rigs(course_rig_path):
    """Real models: several parts, holes, zero-area triangles, split seams (skips without ../shared)."""
    rig = kl.read_rig(course_rig_path)
    with pytest.warns(kl.KinlabWarning) as caught:
        W = kl.automatic_weights(rig.vertices, rig.faces, rig.skeleton, sparse=True)
    assert "triangles have zero area" in str(caught[0].message)
    assert all("zero area" in str(w.message) or "nearest bone visible" in str(w.message) for w in caught)
    kl.check_weights(W)
    D = W.toarray()
    assert D.min() >= 0
    assert np.mean(D.argmax(axis=1) == rig.weights.argmax(axis=1)) > 0.7  # the course's rigid weights
    T = kl.forward_kinematics(rig.skeleton)
    np.testing.assert_allclose(kl.linear_blend_skinning(rig.vertices, rig.skeleton, T, W), rig.vertices, atol=1e-12)


def test_weight_operations_use_negative_weights_as_given():
    """Bounded biharmonic weights carry tiny negatives: each operation keeps them, and says so."""
    rng = np.random.default_rng(8)
    V, F = kl.tube_mesh([0, 0, 0], [1, 0, 0], 0.2, n_around=6, n_along=4)
    nv = len(V)
    W = rng.uniform(0, 1, (nv, 5))
    W /= W.sum(axis=1, keepdims=True)
    small = rng.uniform(size=W.shape) < 0.3
    W[small] = -rng.uniform(0, 1e-4, small.sum())
    W[3, 2] = -1e-4  # the most negative
    j, c = np.unravel_index(np.argmin(W), W.shape)
    most = rf"W\[{j}, {c}\] = {W[j, c]:.3g} is the most negative of {int((W < 0).sum())} negative weights"

    def warns():
        return pytest.warns(kl.KinlabWarning, match=most)

    with warns():
        N = kl.normalize(W)
    np.testing.assert_allclose(N, W / W.sum(axis=1, keepdims=True), atol=1e-15)  # negatives scaled too
    with warns():
        P = kl.prune(sp.csr_matrix(W), 3)
    for row, p in zip(W, P.toarray(), strict=True):  # brute force: the 3 largest in magnitude
        keep = sorted(range(5), key=lambda i: -abs(row[i]))[:3]
        expect = np.zeros(5)
        expect[keep] = row[keep] / row[keep].sum()
        np.testing.assert_allclose(p, expect, atol=1e-12)
    with warns():
        S = kl.smooth(W, F, iterations=1, step=0.5)
    neighbours = [set() for _ in range(nv)]
    for f in F:
        for a, b in ((0, 1), (1, 2), (2, 0)):
            neighbours[f[a]].add(f[b])
            neighbours[f[b]].add(f[a])
    expect = np.array([0.5 * W[i] + 0.5 * W[sorted(neighbours[i])].mean(axis=0) for i in range(nv)])
    np.testing.assert_allclose(S, expect, atol=1e-12)
    with warns():
        Q = kl.paint(W, V, [3], 0, 0.6)
    expect = W.copy()
    others = [1, 2, 3, 4]
    expect[3, others] *= (1 - 0.6) / W[3, others].sum()
    expect[3, 0] = 0.6
    np.testing.assert_allclose(Q, expect, atol=1e-12)
    assert Q[3, 2] < 0  # scaled, not clipped
