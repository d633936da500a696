import numpy as np
import pytest
from hypothesis import given, settings
from reference import recursive_fk
from strategies import posed_tree, random_tree

import kinlab as kl


@given(posed_tree())
def test_fk_matches_plain_recursion(skel):
    ref = recursive_fk(skel.parent, skel.rest_T, skel.xzx)
    np.testing.assert_allclose(kl.forward_kinematics(skel), ref, atol=1e-10)


@given(random_tree())
def test_rest_pose_gives_identity(skel):
    T = kl.forward_kinematics(skel)
    np.testing.assert_allclose(T, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)


@given(posed_tree())
def test_child_tail_meets_parent_tip(skel):
    tips, tails = kl.tips(skel), kl.tails(skel)
    has_parent = skel.parent >= 0
    np.testing.assert_allclose(tails[has_parent], tips[skel.parent[has_parent]], atol=1e-9)


@given(posed_tree())
def test_posed_transforms_stay_rigid(skel):
    assert kl.rotations.is_rigid(kl.forward_kinematics(skel), atol=1e-9).all()


@settings(max_examples=25)
@given(random_tree())
def test_batched_poses_equal_one_at_a_time(skel):
    rng = np.random.default_rng(1)
    poses = rng.uniform(-180, 180, (5, skel.n_bones, 3))
    batched = kl.forward_kinematics(skel, poses)
    assert batched.shape == (5, skel.n_bones, 4, 4)
    for p in range(5):
        np.testing.assert_allclose(batched[p], kl.forward_kinematics(skel.at(poses[p])), atol=1e-12)
    np.testing.assert_allclose(kl.tips(skel, T=batched)[3], kl.tips(skel.at(poses[3])), atol=1e-12)


def test_root_transform_is_applied_above_every_root():
    skel = kl.demo_rig("character").skeleton.at(np.random.default_rng(2).uniform(-30, 30, (15, 3)))
    W = kl.euler_angles_to_transform([10, 20, 30])
    W[:3, 3] = [1, -2, 3]
    np.testing.assert_allclose(kl.forward_kinematics(skel, root_T=W), W @ kl.forward_kinematics(skel), atol=1e-12)


def test_transformed_tips_layout():
    joints = [[0, 0, 0], [1, 0, 0], [1, 2, 0]]
    s = kl.Skeleton.from_joints(joints)
    np.testing.assert_allclose(kl.transformed_tips(s, [1, 0]), [1, 2, 0, 1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(kl.transformed_tips(s, np.array([0])), [1, 0, 0], atol=1e-12)
    # Bending the first bone by 90 degrees (about z) swings the whole chain.
    s.xzx = [[0, 90, 0], [0, 0, 0]]
    np.testing.assert_allclose(kl.transformed_tips(s, [0, 1]), [0, 1, 0, -2, 1, 0], atol=1e-12)


@pytest.mark.parametrize(
    ("b", "match"), [([3], r"b\[0\] = 3 is out of range"), ([-1], r"b\[0\] = -1"), ([0.5], "expected integers")]
)
def test_bad_bone_lists(b, match):
    s = kl.Skeleton.from_joints([[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    with pytest.raises(kl.KinlabError, match=match):
        kl.transformed_tips(s, b)


def test_bad_pose_shapes():
    s = kl.Skeleton.from_joints([[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    with pytest.raises(kl.ShapeError, match=r"xzx: expected shape \(\.\.\., 2, 3\)"):
        kl.forward_kinematics(s, np.zeros((3, 3)))
    with pytest.raises(kl.KinlabError, match="NaN"):
        kl.forward_kinematics(s, np.full((2, 3), np.nan))
    with pytest.raises(kl.ShapeError, match="root_T"):
        kl.forward_kinematics(s, root_T=np.eye(3))


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (lambda s: kl.forward_kinematics(s, root_T=np.full((4, 4), np.nan)), kl.KinlabValueError, "root_T: NaN"),
        (lambda s: kl.tips(s, T=np.zeros((2, 3, 4))), kl.ShapeError, r"T: expected shape \(\.\.\., 2, 4, 4\)"),
        (lambda s: kl.tails(s, T=np.full((2, 4, 4), np.inf)), kl.KinlabValueError, "T: NaN or inf"),
        (lambda s: kl.tails(s, [2]), kl.KinlabValueError, r"b\[0\] = 2 is out of range"),
        (lambda s: kl.tips(s, "a"), kl.KinlabTypeError, "b: expected numbers"),
        (
            lambda s: kl.forward_kinematics(kl.Rig(s)),
            kl.KinlabTypeError,
            r"skeleton: expected a kinlab Skeleton, got Rig",
        ),
        (lambda s: kl.tips(s.xzx), kl.KinlabTypeError, "skeleton: expected a kinlab Skeleton, got ndarray"),
        (lambda s: kl.tails(None), kl.KinlabTypeError, "skeleton: expected a kinlab Skeleton, got NoneType"),
        (lambda s: kl.transformed_tips(kl.Rig(s), [0]), kl.KinlabTypeError, r"pass its \.skeleton"),
        (lambda s: kl.kinematics_jacobian({}, [0]), kl.KinlabTypeError, "skeleton: expected a kinlab Skeleton"),
    ],
)
def test_kinematics_rejects_bad_input_naming_the_field(call, error, match):
    s = kl.Skeleton.from_joints([[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    with pytest.raises(error, match=match):
        call(s)


def test_long_chain_and_big_tree():
    # Deep trees exercise the pointer-jumping composition (log depth rounds).
    rng = np.random.default_rng(3)
    n = 300
    joints = np.cumsum(rng.normal(size=(n + 1, 3)), axis=0)
    s = kl.Skeleton.from_joints(joints).at(rng.uniform(-5, 5, (n, 3)))
    np.testing.assert_allclose(kl.forward_kinematics(s), recursive_fk(s.parent, s.rest_T, s.xzx), atol=1e-8)


@settings(max_examples=25)
@given(posed_tree(max_bones=30))
def test_both_composition_schedules_match_recursion(skel):
    # forward_kinematics picks levels or pointer jumping by cost; force each and compare.
    from kinlab._frames import BonePlan

    rng = np.random.default_rng(4)
    poses = rng.uniform(-180, 180, (3, skel.n_bones, 3))
    ref = np.array([recursive_fk(skel.parent, skel.rest_T, p) for p in poses])
    default = BonePlan.STEP_COST
    try:
        for step_cost in (0, 10**9):  # 0: fewest products (levels); huge: fewest steps (jumps)
            BonePlan.STEP_COST = step_cost
            np.testing.assert_allclose(kl.forward_kinematics(skel, poses), ref, atol=1e-10)
            np.testing.assert_allclose(kl.forward_kinematics(skel.at(poses[1])), ref[1], atol=1e-10)
    finally:
        BonePlan.STEP_COST = default


def test_too_many_pose_axes():
    s = kl.Skeleton.from_joints([[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    with pytest.raises(kl.ShapeError, match=r"expected shape \(2, 3\) or \(P, 2, 3\)"):
        kl.forward_kinematics(s, np.zeros((2, 2, 2, 3)))


@settings(max_examples=10, deadline=None)
@given(random_tree(max_bones=12))
def test_batches_split_into_blocks_match_recursion(skel):
    """Big batches are composed in cache-sized blocks of poses; force several blocks (3 poses
    each) and a ragged last one, and check every pose against the plain recursion."""
    from kinlab import kinematics

    rng = np.random.default_rng(skel.n_bones)
    poses = rng.uniform(-90, 90, (8, skel.n_bones, 3))
    block = kinematics._BLOCK_BYTES
    try:
        kinematics._BLOCK_BYTES = 3 * 128 * skel.n_bones
        T = kl.forward_kinematics(skel, poses)
    finally:
        kinematics._BLOCK_BYTES = block
    for p in range(len(poses)):
        np.testing.assert_allclose(T[p], recursive_fk(skel.parent, skel.rest_T, poses[p]), atol=1e-10)
