"""solve_ik / solve_ik_batch: reaching, limits, closest feasible poses, orientations, weights,
the regulariser, batching, callbacks and input errors; each on the compiled iteration (numba) and
on numpy."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares
from strategies import random_tree

import kinlab as kl


@pytest.fixture(autouse=True)
def _on_each_backend(backend):
    """Every test here runs on the compiled LM iteration (numba, the `fast` extra) and on numpy."""


def random_poses(skel, count, seed):
    """Poses drawn uniformly inside the joint limits (infinite limits read as ±180°): (count, n, 3)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(skel.xzx_min, -180), np.minimum(skel.xzx_max, 180)
    return rng.uniform(lo, hi, (count, *lo.shape))


def within_limits(skel, angles):
    return bool(((skel.xzx_min <= angles) & (angles <= skel.xzx_max)).all())


def chain(n=10, length=1.0, bend=90.0, twist=180.0):
    """A straight chain along +x of n bones and total ``length``; bends within ±bend, twists ±twist."""
    joints = np.column_stack([np.linspace(0, length, n + 1), np.zeros(n + 1), np.zeros(n + 1)])
    hi = np.tile([twist, bend, twist], (n, 1))
    return kl.Skeleton.from_joints(joints, xzx_min=-hi, xzx_max=hi)


def energy(skel, bones, targets, angles):
    return float(np.sum((kl.tips(skel.at(angles), bones) - targets) ** 2))


@pytest.mark.parametrize("name", ["robot-arm", "finger", "character"])
def test_reaches_targets_made_by_posing_the_demo_rigs(name):
    rig = kl.demo_rig(name)
    skel, bones = rig.skeleton, rig.ik_bones
    poses = random_poses(skel, 6, seed=1)
    targets = kl.tips(skel, bones, T=kl.forward_kinematics(skel, poses))  # (6, k, 3)
    res = kl.solve_ik_batch(rig, targets)  # bones default to the rig's ik_bones
    assert (res.reason == "reached").all() and res.converged.all()
    assert res.residual.max() <= 1e-6
    assert within_limits(skel, res.angles)
    # The reported tips are the FK tips of the reported angles.
    reached = kl.tips(skel, bones, T=kl.forward_kinematics(skel, res.angles))
    np.testing.assert_allclose(res.tips, reached, atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(reached - targets, axis=-1), res.residual, atol=1e-10)


def test_reaches_targets_on_a_limited_ten_bone_chain():
    skel = chain(bend=90.0, twist=0.0)  # planar, bends only: local minima at the limits are common
    poses = random_poses(skel, 40, seed=2)
    targets = kl.tips(skel, [9], T=kl.forward_kinematics(skel, poses))
    res = kl.solve_ik_batch(skel, targets, [9])
    assert res.residual.max() <= 1e-6 and within_limits(skel, res.angles)
    assert not res.angles[..., [0, 2]].any()  # pinned twists stay at 0


def test_reaches_targets_on_the_course_rigs(course_rig_path):
    rig = kl.read_rig(course_rig_path)
    skel = rig.skeleton
    bones = rig.ik_bones or [skel.n_bones - 1]  # ikea-lamp names its effector; robot-arm: the last bone
    poses = random_poses(skel, 8, seed=3)
    targets = kl.tips(skel, bones, T=kl.forward_kinematics(skel, poses))
    res = kl.solve_ik_batch(skel, targets, bones)
    assert res.residual.max() <= 1e-6
    assert within_limits(skel, res.angles)
    one = kl.solve_ik(skel, targets[0], bones)
    assert one.reason == "reached" and one.residual.max() <= 1e-6


@settings(max_examples=25, deadline=None)
@given(random_tree(max_bones=8), st.integers(0, 1000))
def test_never_worse_than_the_start_and_always_feasible(skel, seed):
    rng = np.random.default_rng(seed)
    bones = rng.choice(skel.n_bones, size=rng.integers(1, min(3, skel.n_bones) + 1), replace=False)
    targets = kl.tips(skel, bones) + rng.normal(scale=0.5, size=(bones.size, 3))
    a0 = skel.clamp(random_poses(skel, 1, seed)[0])
    lam = 1e-3  # a posture term towards a0 (it adds nothing at a0 itself)
    res = kl.solve_ik(skel, targets, bones, a0=a0, max_iters=30, regularization=lam)
    assert within_limits(skel, res.angles)
    posture = lam * np.sum(np.radians(res.angles - a0) ** 2)
    assert np.isclose(res.energy, energy(skel, bones, targets, res.angles) + posture, rtol=1e-9, atol=1e-12)
    assert res.energy <= energy(skel, bones, targets, a0) + 1e-12


def test_unreachable_target_ends_at_the_straight_chain_pointing_at_it():
    skel = chain(n=4, bend=180.0)
    target = np.array([1.0, 2.0, -2.0])  # distance 3 from the base, the chain reaches 1
    res = kl.solve_ik(skel, target, [3])
    assert res.reason == "out of reach: closest point" and res.converged
    np.testing.assert_allclose(res.residual, [2.0], atol=1e-6)
    np.testing.assert_allclose(res.tips[0], target / 3.0, atol=1e-5)


def test_unreachable_target_with_limits_matches_a_scipy_reference():
    skel = chain(n=5, bend=30.0, twist=0.0)  # can curl at most 150° in the plane
    target = np.array([-1.5, 0.4, 0.0])  # behind the base: out of reach
    res = kl.solve_ik(skel, target, [4])
    assert res.reason == "at the joint limits" and res.converged
    bend = np.arange(1, 15, 3)  # the free entries of the stacked pose

    def residual(x):
        a = np.zeros(15)
        a[bend] = x
        return kl.transformed_tips(skel.at(a), [4]) - target

    starts = random_poses(skel, 8, 4)[:, :, 1]
    fits = [least_squares(residual, x0, bounds=(-30, 30), xtol=1e-14, ftol=1e-14) for x0 in starts]
    best = min(fits, key=lambda r: r.cost)
    assert res.energy <= 2 * best.cost + 1e-10
    assert res.energy == pytest.approx(2 * best.cost, rel=1e-6)


def test_direction_and_rotation_targets():
    rig = kl.demo_rig("robot-arm")
    skel = rig.skeleton
    pose = random_poses(skel, 1, seed=5)[0]
    T = kl.forward_kinematics(skel, pose)
    frame = T[5] @ skel.rest_T[5]  # the hand's posed frame (canonical -> posed)
    tip = kl.tips(skel, [5], T=T)
    res = kl.solve_ik(skel, tip, [5], orientations=[frame[:3, 0]])
    assert res.residual.max() <= 1e-6 and res.orientation_error.max() <= 1e-4
    res = kl.solve_ik(skel, tip, [5], orientations=frame[None, :3, :3])
    assert res.residual.max() <= 1e-6 and res.orientation_error.max() <= 1e-4
    posed = kl.forward_kinematics(skel, res.angles)[5] @ skel.rest_T[5]
    np.testing.assert_allclose(posed[:3, :3], frame[:3, :3], atol=1e-5)
    # Orientation only: the tip may go anywhere (weight 0), the hand must point along -z.
    res = kl.solve_ik(skel, [0, 0, 0], [5], weights=[0.0], orientations=[[0, 0, -2.0]], a0=np.full(18, 10.0))
    assert res.reason == "reached" and res.orientation_error[0] <= 1e-4


def test_weights_pull_a_shared_tip_to_the_weighted_mean():
    skel = chain(n=3, bend=180.0)
    t1, t2 = np.array([0.5, 0.3, 0.0]), np.array([0.3, 0.5, 0.2])
    res = kl.solve_ik(skel, [t1, t2], [2, 2], weights=[3.0, 1.0], a0=np.full(9, 5.0))
    np.testing.assert_allclose(res.tips[0], (3 * t1 + t2) / 4, atol=1e-6)
    assert res.reason == "out of reach: closest point"  # neither target is met exactly: the optimum is in between


def test_regulariser_matches_scipy_on_the_augmented_residual():
    skel = chain(n=6, bend=120.0)
    a0 = random_poses(skel, 1, seed=6)[0].ravel() / 4
    target = np.array([0.3, 0.6, 0.2])
    lam = 1e-2
    plain = kl.solve_ik(skel, target, [5], a0=a0)
    res = kl.solve_ik(skel, target, [5], a0=a0, regularization=lam, tol=0.0)
    assert res.converged
    moved = np.linalg.norm(res.angles.ravel() - a0)
    assert moved < np.linalg.norm(plain.angles.ravel() - a0)

    def residual(a):
        return np.concatenate([kl.transformed_tips(skel.at(a), [5]) - target, np.sqrt(lam) * np.radians(a - a0)])

    ref = least_squares(residual, a0, bounds=(skel.xzx_min.ravel(), skel.xzx_max.ravel()), xtol=1e-15, ftol=1e-15)
    assert res.energy == pytest.approx(2 * ref.cost, rel=1e-6)
    np.testing.assert_allclose(res.angles.ravel(), ref.x, atol=1e-3)


def test_batched_equals_one_by_one():
    rig = kl.demo_rig("character")
    skel = rig.skeleton
    targets = kl.tips(skel, rig.ik_bones, T=kl.forward_kinematics(skel, random_poses(skel, 5, seed=7)))
    targets[1] += 5.0  # one out of reach: exercises the restarts
    # Every row takes the same arithmetic alone and in a batch (fewer than Chain.BATCH_LEVELS rows
    # per round), so the answers are equal to the bit: a difference of one ulp could grow to
    # 0.1° along problem 1's search, which crawls along a flat valley until max_iters.
    for kwargs in ({"regularization": 1e-4}, {"a0": np.full((skel.n_bones, 3), 1.0)}):  # cold, warm
        batch = kl.solve_ik_batch(rig, targets, **kwargs)
        for i in range(len(targets)):
            one = kl.solve_ik(rig, targets[i], **kwargs)
            np.testing.assert_array_equal(batch.angles[i], one.angles)
            assert batch.reason[i] == one.reason and batch.iterations[i] == one.iterations
            assert batch.energy[i] == one.energy


def test_callbacks_report_every_iteration_with_falling_energy():
    skel = chain()
    target = kl.tips(skel.at(random_poses(skel, 1, seed=8)[0]), [9])
    seen = []
    res = kl.solve_ik(skel, target, [9], callback=lambda it, a, e: seen.append((it, a.copy(), e)))
    assert [s[0] for s in seen] == list(range(1, res.iterations + 1))
    energies = np.array([s[2] for s in seen])
    assert (np.diff(energies) <= 0).all() and energies[-1] == pytest.approx(res.energy)
    assert all(s[1].shape == (10, 3) and within_limits(skel, s[1]) for s in seen)
    batch_seen = []
    targets = np.stack([target, target + [0, 0, 0.1]])
    kl.solve_ik_batch(skel, targets, [9], callback=lambda it, a, e: batch_seen.append((a.shape, e.copy())))
    assert batch_seen and all(shape == (2, 10, 3) for shape, _ in batch_seen)
    assert (np.diff(np.array([e for _, e in batch_seen]), axis=0) <= 0).all()


def test_pinned_joints_and_a_target_already_met():
    rig = kl.demo_rig("finger")
    skel = rig.skeleton
    res = kl.solve_ik(rig, kl.tips(skel, [3]))  # the rest pose meets it
    assert res.iterations == 0 and res.reason == "reached" and not res.angles.any()
    fixed = kl.Skeleton(skel.parent, skel.rest_T, skel.length, xzx_min=np.zeros((4, 3)), xzx_max=np.zeros((4, 3)))
    res = kl.solve_ik(fixed, [0.0, 1.0, 0.0], [3])  # nothing can move
    assert res.reason == "at the joint limits" and not res.angles.any()


def test_default_bones_are_the_leaves_of_a_bare_skeleton():
    skel = kl.demo_rig("character").skeleton
    leaves = [i for i, kids in enumerate(skel.children) if not kids]
    res = kl.solve_ik(skel, kl.tips(skel, leaves))
    assert res.tips.shape == (len(leaves), 3) and res.reason == "reached"


def test_bad_inputs_name_the_field():
    rig = kl.demo_rig("finger")
    skel = rig.skeleton
    ok = [0.5, 0.5, 0.0]
    cases = [
        (dict(targets=[0.5, np.nan, 0.0]), kl.KinlabValueError, r"targets.*NaN"),
        (dict(targets=[[1, 2]]), kl.ShapeError, r"targets: expected shape \(1, 3\)"),
        (dict(bones=[7]), kl.KinlabValueError, r"bones\[0\] = 7"),
        (dict(bones=[]), kl.KinlabValueError, r"bones"),
        (dict(weights=[-1.0]), kl.KinlabValueError, r"weights\[0\] = -1"),
        (dict(weights=[1.0, 2.0]), kl.ShapeError, r"weights"),
        (dict(orientations=[[0, 0, 0]]), kl.KinlabValueError, r"orientations\[0\] is a zero vector"),
        (dict(orientations=[np.diag([1.0, 1.0, -1.0])]), kl.KinlabValueError, r"orientations\[0\] is not a rotation"),
        (dict(orientations=[[1.0, 0.0]]), kl.ShapeError, r"orientations"),
        (dict(orientations=[[1.0, 0, 0]], orientation_weights=[1.0, 1.0]), kl.ShapeError, r"orientation_weights"),
        (dict(regularization=-1.0), kl.KinlabValueError, r"regularization = -1"),
        (dict(tol=np.nan), kl.KinlabValueError, r"tol"),
        (dict(max_iters=2.5), kl.KinlabTypeError, r"max_iters"),
        (dict(max_iters=True), kl.KinlabTypeError, r"max_iters"),
        (dict(restarts=-1), kl.KinlabValueError, r"restarts"),
        (dict(a0=np.zeros(5)), kl.ShapeError, r"a0: expected shape \(4, 3\)"),
        (dict(a0=np.full(12, np.inf)), kl.KinlabValueError, r"a0.*NaN or inf"),
    ]
    for kwargs, error, match in cases:
        args = {"targets": ok, "bones": [3], **kwargs}
        with pytest.raises(error, match=match):
            kl.solve_ik(skel, **args)
    with pytest.raises(kl.KinlabTypeError, match="skeleton: expected a kinlab Skeleton or Rig"):
        kl.solve_ik("finger", ok)
    with pytest.raises(kl.KinlabValueError, match="the rig has no ik_bones"):
        kl.solve_ik(kl.Rig(skel), ok)
    with pytest.raises(kl.ShapeError, match=r"targets: expected shape \(\*, 1, 3\)"):
        kl.solve_ik_batch(skel, [ok], [3])
    with pytest.raises(kl.ShapeError, match=r"a0"):
        kl.solve_ik_batch(skel, [[ok]] * 2, [3], a0=np.zeros((3, 4, 3)))


def test_batched_orientations_per_problem_equal_one_by_one():
    rig = kl.demo_rig("robot-arm")
    skel = rig.skeleton
    poses = random_poses(skel, 3, seed=9)
    T = kl.forward_kinematics(skel, poses)
    tips = kl.tips(skel, [5], T=T)  # (3, 1, 3)
    frames = (T[:, 5] @ skel.rest_T[5])[:, None, :3, :3]  # (3, 1, 3, 3)
    for o in (frames[..., 0], frames):  # directions (3, 1, 3), rotations (3, 1, 3, 3)
        batch = kl.solve_ik_batch(rig, tips, orientations=o)
        assert batch.residual.max() <= 1e-6 and batch.orientation_error.max() <= 1e-4
        for i in range(3):
            one = kl.solve_ik(rig, tips[i], orientations=o[i])
            np.testing.assert_allclose(batch.angles[i], one.angles, atol=1e-6)


def test_a_warm_start_runs_one_attempt_and_a_cold_start_restarts():
    rig = kl.demo_rig("character")
    skel = rig.skeleton
    a0 = random_poses(skel, 1, seed=10)[0]
    far = 5 * kl.tips(skel, rig.ik_bones)  # out of reach: a cold solve tries its restarts
    warm = kl.solve_ik(rig, far, a0=a0)
    np.testing.assert_array_equal(warm.angles, kl.solve_ik(rig, far, a0=a0, restarts=0).angles)
    cold = kl.solve_ik(skel.at(a0), far, rig.ik_bones)
    assert cold.iterations != kl.solve_ik(skel.at(a0), far, rig.ik_bones, restarts=0).iterations
    assert within_limits(skel, cold.angles) and within_limits(skel, warm.angles)


def test_a_warm_start_with_restarts_asked_for_says_why_it_stopped():
    # A goal just past the straight-up arm's reach, from the rest pose with restarts asked for (as
    # the IK widget's last solve of a move does): searches that gave up are told apart as well.
    arm = kl.demo_rig("robot-arm")
    skel = arm.skeleton
    goal = kl.tips(skel, arm.ik_bones) + [[0.01, 0.0, 0.0]]
    res = kl.solve_ik(skel, goal, arm.ik_bones, a0=skel.xzx.copy(), restarts=32)
    assert res.reason == "out of reach: closest point"
    reach = np.linalg.norm(goal[0] - kl.tails(skel, [1])[0])
    assert res.residual[0] < 2 * (reach - skel.length[1:].sum()) + 1e-4
