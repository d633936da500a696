"""solve_ik on character-like trees with five effectors and joint limits: reach, warm starts,
the time budget, the closest feasible pose when the targets are out of reach, and the compiled
iteration against numpy's."""

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import Bounds, least_squares, minimize
from strategies import limbed_tree, limbed_trees, posed_tree

import kinlab as kl


def size(skel):
    """The diagonal of the rest pose's bounding box."""
    points = np.concatenate([kl.tails(skel), kl.tips(skel)])
    return float(np.linalg.norm(np.ptp(points, axis=0)))


def reachable(skel, bones, count, seed):
    """Tips of random poses inside the limits and within ±90°: (count, k, 3), and the poses."""
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(skel.xzx_min, -90), np.minimum(skel.xzx_max, 90)
    poses = rng.uniform(lo, hi, (count, *lo.shape))
    return kl.tips(skel, bones, T=kl.forward_kinematics(skel, poses)), poses


def misses(skel, bones, targets, angles):
    """Distance of each effector to its target, by FK of the returned angles: (..., k)."""
    return np.linalg.norm(kl.tips(skel, bones, T=kl.forward_kinematics(skel, angles)) - targets, axis=-1)


def inside(skel, angles):
    return bool(((skel.xzx_min <= angles) & (angles <= skel.xzx_max)).all())


@settings(max_examples=4, deadline=None)
@given(limbed_trees())
def test_reaches_reachable_targets_on_random_limbed_trees(tree):
    skel, bones = tree
    targets, _ = reachable(skel, bones, 12, seed=0)
    res = kl.solve_ik_batch(skel, targets, bones)
    assert inside(skel, res.angles)
    miss = misses(skel, bones, targets, res.angles)
    np.testing.assert_allclose(miss, res.residual, atol=1e-9)
    reached = res.reason == "reached"
    assert (miss[reached] <= 1e-6).all()
    assert reached.mean() >= 11 / 12  # the solver reaches >= 99% over many rigs (benchmarks/bench_ik.py)


def test_reaches_every_target_on_fixed_rigs_and_the_demo_character():
    cases = [limbed_tree(np.random.default_rng(seed), n) for seed, n in [(1, 15), (2, 20), (3, 25)]]
    cases.append((kl.demo_rig("character").skeleton, np.array([2, 5, 8, 11, 14])))  # head, hands, feet
    for skel, bones in cases:
        targets, _ = reachable(skel, bones, 10, seed=1)
        res = kl.solve_ik_batch(skel, targets, bones)
        assert (res.reason == "reached").all() and inside(skel, res.angles)
        assert misses(skel, bones, targets, res.angles).max() <= 1e-6 * size(skel)


def test_warm_starts_follow_a_drag_in_a_few_iterations():
    skel, bones = limbed_tree(np.random.default_rng(4), 20)
    _, (pose,) = reachable(skel, bones, 1, seed=2)
    posed = skel.at(pose)
    first = kl.solve_ik(posed, kl.tips(posed, bones), bones)
    assert first.iterations == 0 and first.reason == "reached"  # the skeleton's pose is the first start
    lo, hi = np.maximum(skel.xzx_min, -90), np.minimum(skel.xzx_max, 90)
    step = np.random.default_rng(5).normal(size=pose.shape) * (lo < hi)
    iterations = []
    for _ in range(10):  # the targets move about 1% of the rig's size per frame, along a feasible path
        moved = np.clip(pose + step, lo, hi)
        step *= 0.01 * size(skel) / np.abs(kl.tips(skel.at(moved), bones) - kl.tips(skel.at(pose), bones)).max()
        pose = np.clip(pose + step, lo, hi)
        targets = kl.tips(skel.at(pose), bones)
        res = kl.solve_ik(skel, targets, bones, a0=posed.xzx)  # a warm start from the last answer
        assert res.reason == "reached" and inside(skel, res.angles)
        # The energy leaves out the default posture term: the tips' squared misses alone.
        assert np.isclose(res.energy, np.sum(misses(skel, bones, targets, res.angles) ** 2), rtol=1e-6, atol=1e-20)
        iterations.append(res.iterations)
        posed = posed.at(res.angles)
    assert np.median(iterations) <= 4


def out_of_reach(seed, n_bones, factor):
    """Five targets out of reach: reachable ones moved ``factor`` times as far from the root."""
    skel, bones = limbed_tree(np.random.default_rng(seed), n_bones)
    root = kl.tails(skel)[0]
    return skel, bones, root + factor * (reachable(skel, bones, 1, seed=3)[0][0] - root)


def hard_problem():
    """Far out of reach, on a 25-bone tree: every restart runs, then a long polish (a crawl along a
    flat valley: scipy's least_squares takes thousands of evaluations too)."""
    return out_of_reach(6, 25, 3.0)


def test_a_time_budget_returns_the_best_pose_so_far():
    skel, bones, targets = hard_problem()
    # loaded (numba) before the clock starts, whichever test runs first; the whole solve takes
    # ~70 ms on the CI machine, so a 10 ms budget runs out with iterations done
    kl.solve_ik(skel, targets, bones, max_iters=2)
    seen = []
    t0 = time.perf_counter()
    res = kl.solve_ik(skel, targets, bones, max_iters=10**6, max_time=0.01, callback=lambda it, a, e: seen.append(e))
    assert time.perf_counter() - t0 < 1.0
    assert res.reason == "max_time" and not res.converged and inside(skel, res.angles)
    energy = np.sum(misses(skel, bones, targets, res.angles) ** 2)
    assert res.energy == min(seen) and np.isclose(energy, res.energy, rtol=1e-9)
    none = kl.solve_ik(skel, targets, bones, max_time=0.0)  # no time at all: the start pose
    assert none.reason == "max_time" and none.iterations == 0 and not none.angles.any()


def test_unreachable_targets_end_at_scipys_best_bounded_optimum():
    skel, bones, targets = out_of_reach(7, 15, 1.5)
    res = kl.solve_ik(skel, targets, bones)
    assert res.reason in ("out of reach: closest point", "at the joint limits") and inside(skel, res.angles)
    lo, hi = skel.xzx_min.ravel(), skel.xzx_max.ravel()
    free = lo < hi

    def residual(x):
        a = lo.copy()
        a[free] = x
        return (kl.tips(skel.at(a), bones) - targets).ravel()

    def jacobian(x):
        a = lo.copy()
        a[free] = x
        return kl.kinematics_jacobian(skel.at(a), bones)[:, free]

    starts = reachable(skel, bones, 6, seed=4)[1].reshape(6, -1)[:, free]
    fits = [least_squares(residual, x0, jac=jacobian, bounds=(lo[free], hi[free]), x_scale="jac") for x0 in starts]
    best = 2 * min(fit.cost for fit in fits)
    assert res.energy <= best * (1 + 1e-6)


def test_hand_goals_of_the_demo_character_change_no_other_bone():
    """The bones on no hand's chain (legs, head) keep their angles, cold (restarts) or warm, reached
    or out of reach; only the hands' chains move."""
    rig = kl.demo_rig("character")
    skel = rig.skeleton
    hands = np.array(rig.ik_bones)  # the forearms
    on_chain = np.zeros(skel.n_bones, dtype=bool)
    for b in hands:  # the hands and their ancestors, by walking up the parents
        while b >= 0:
            on_chain[b] = True
            b = skel.parent[b]
    assert not on_chain[[2, 9, 10, 11, 12, 13, 14]].any()  # head and legs
    targets, poses = reachable(skel, hands, 4, seed=8)
    far = kl.tails(skel)[0] + 3 * (targets[0] - kl.tails(skel)[0])  # both hands out of reach
    start = poses[1]
    for goal in (targets[0], targets[2], far):
        for kwargs in ({}, {"a0": start}):  # cold from the posed skeleton (restarts), warm
            res = kl.solve_ik(skel.at(start), goal, hands, **kwargs)
            np.testing.assert_array_equal(res.angles[~on_chain], start[~on_chain])
            assert inside(skel, res.angles)


def least_reaching_change(skel, bones, goal, a0):
    """Degrees from ``a0`` (n, 3) to the nearest pose inside the limits whose tips reach ``goal``
    (k, 3), the nearest on a0's branch: SLSQP from a0 (an independent solver)."""
    n, start = skel.n_bones, a0.ravel()

    def miss(a):
        return (kl.tips(skel.at(a.reshape(n, 3)), bones) - goal).ravel()

    def jac(a):
        return kl.kinematics_jacobian(skel.at(a.reshape(n, 3)), bones)

    bounds = Bounds(skel.xzx_min.ravel(), skel.xzx_max.ravel())
    out = minimize(
        lambda a: 0.5 * np.sum((a - start) ** 2), start, jac=lambda a: a - start, method="SLSQP",
        bounds=bounds, constraints=[{"type": "eq", "fun": miss, "jac": jac}], options={"ftol": 1e-10},
    )  # fmt: skip
    assert out.success and np.abs(miss(out.x)).max() < 1e-9
    return float(np.linalg.norm(out.x - start))


def test_a_dragged_hand_moves_the_pose_smoothly():
    """Warm starts along a drag that ends out of reach: each step changes the pose by no more than
    a few times ‖J⁺ Δgoal‖, the least joint change that moves the hands so to first order with the
    joints that are not at a limit (a restart would jump much further); while the goals are
    reached, by no more than 1.25 times the least change that reaches them exactly (an independent
    SLSQP from the previous pose: near the stretched arm the first order undercounts the need, one
    step needs 11.4° where ‖J⁺ Δgoal‖ over all free joints is 2.7°); the other hand's goal stays put."""
    rig = kl.demo_rig("character")
    skel = rig.skeleton
    hands = np.array(rig.ik_bones)
    lo, hi = skel.xzx_min.ravel(), skel.xzx_max.ravel()
    _, (pose,) = reachable(skel, hands, 1, seed=9)
    goal = kl.tips(skel.at(pose), hands)
    away = goal[1] - kl.tails(skel.at(pose))[skel.parent[hands[1]]]  # from the right shoulder out
    step = np.array([[0.0, 0.0, 0.0], 0.01 * away / np.linalg.norm(away)])
    reached = 0
    for _ in range(80):
        goal = goal + step
        a = pose.ravel()
        movable = (lo < a) & (a < hi)
        J = kl.kinematics_jacobian(skel.at(pose), hands)[:, movable]  # (6, movable angles) per degree
        need = np.linalg.norm(np.linalg.pinv(J) @ step.ravel())  # degrees
        res = kl.solve_ik(skel, goal, hands, a0=pose)
        assert inside(skel, res.angles)
        moved = np.linalg.norm(res.angles - pose)
        assert moved <= 3 * need
        if res.reason == "reached":
            reached += 1
            assert moved <= 1.25 * least_reaching_change(skel, hands, goal, pose)
        pose = res.angles
    assert reached >= 10  # the drag did start within reach
    assert res.residual[1] > 0.1  # the drag did end out of reach


def test_the_compiled_and_the_numpy_iteration_agree(monkeypatch):
    # The same search in two arithmetics (sums in another order): the same stops, the same poses to
    # rounding, on reachable targets (cold, with restarts) and along a drag (warm), for the chain,
    # the demo rigs and the course-like limbed trees.
    pytest.importorskip("numba", reason="numba (the `fast` extra) is not installed")
    problems = []
    for name in ("character", "robot-arm", "finger"):
        rig = kl.demo_rig(name)
        problems.append((rig.skeleton, np.array(rig.ik_bones)))
    joints = np.column_stack([np.linspace(0, 1, 11), np.zeros((11, 2))])  # a 10-bone chain, bends ±60°
    hi = np.tile([180.0, 60.0, 180.0], (10, 1))
    problems.append((kl.Skeleton.from_joints(joints, xzx_min=-hi, xzx_max=hi), np.array([9])))
    problems += [limbed_tree(np.random.default_rng(seed), 18) for seed in (3, 4)]
    rng = np.random.default_rng(12)
    for skel, bones in problems:
        lo, hi = np.maximum(skel.xzx_min, -90), np.minimum(skel.xzx_max, 90)
        poses = rng.uniform(lo, hi, (6, *lo.shape))
        targets = kl.tips(skel, bones, T=kl.forward_kinematics(skel, poses))
        nearby = kl.tips(skel, bones, T=kl.forward_kinematics(skel, 0.95 * poses[:-1] + 0.05 * poses[1:]))
        answers = {}
        for flag in ("0", "1"):
            monkeypatch.setenv("KINLAB_NO_NUMBA", flag)
            cold = [kl.solve_ik(skel, x, bones) for x in targets]
            warm = [kl.solve_ik(skel, x, bones, a0=a0) for x, a0 in zip(nearby, poses, strict=False)]
            answers[flag] = cold + warm
        for compiled, plain in zip(answers["0"], answers["1"], strict=True):
            assert compiled.reason == plain.reason == "reached"
            assert compiled.residual.max() <= 1e-6 and plain.residual.max() <= 1e-6
            np.testing.assert_allclose(compiled.angles, plain.angles, atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(posed_tree(max_bones=8), st.integers(0, 2**16), st.booleans())
def test_the_compiled_frames_and_jacobian_match_fk_and_finite_differences(skel, seed, directions):
    # The kernels' own pieces, checked independently: the items by kinlab's FK of the pose, the
    # Jacobian of the weighted residuals by central differences of the kernels' evaluation.
    pytest.importorskip("numba", reason="numba (the `fast` extra) is not installed")
    from kinlab.ik import _compiled, solver

    rng = np.random.default_rng(seed)
    bones = rng.choice(skel.n_bones, size=rng.integers(1, min(3, skel.n_bones) + 1), replace=False)
    targets = kl.tips(skel, bones) + rng.normal(size=(bones.size, 3))
    orientations = rng.normal(size=(bones.size, 3)) if directions else None
    prob = solver._Problem.build(
        skel, targets, bones, weights=rng.uniform(0.5, 2.0, bones.size), orientations=orientations,
        orientation_weights=1.0, a0=None, batched=False,
    )  # fmt: skip
    chain, (nf, m) = solver._kernel_chain(prob), (prob.lo.size, prob.chain.item_q.size)

    def evaluate(x):
        A = len(x)
        F, p, r, E, gap = np.empty((A, nf, 4, 4)), np.empty((A, m, 3)), np.empty((A, 3 * m)), np.empty(A), np.empty(A)
        _compiled.evaluate(*chain, prob.target[[0] * len(x)], prob.x0[[0] * len(x)], x, F, p, r, E, gap, 0.0)
        return F, p, r, E

    x = np.clip(prob.x0 + rng.normal(scale=0.3, size=prob.x0.shape), prob.lo, prob.hi)
    F, p, r, E = evaluate(x)
    pose = skel.at(prob.pose(x)[0])
    np.testing.assert_allclose(p[0, : bones.size], kl.tips(pose, bones), atol=1e-10)
    np.testing.assert_allclose(E, [np.sum(r**2)], rtol=1e-12)
    if directions:  # the posed x-axes of the effectors' frames
        axes = (kl.forward_kinematics(pose)[bones] @ skel.rest_T[bones])[:, :3, 0]
        np.testing.assert_allclose(p[0, bones.size :], axes, atol=1e-10)
    Jt = np.empty((nf, 3 * m))
    _compiled._jacobian(F[0], p[0], chain[1], chain[6], chain[7], Jt)
    h = 1e-6
    fd = (evaluate(x + h * np.eye(nf))[2] - evaluate(x - h * np.eye(nf))[2]) / (2 * h)
    np.testing.assert_allclose(Jt, fd, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_compiled_batches_of_any_size_equal_one_by_one(monkeypatch):
    # Eight out-of-reach problems run their restarts in rounds of 64 rows, past the numpy frames'
    # switch to level-by-level products (Chain.BATCH_LEVELS): the compiled rows still agree to the bit.
    pytest.importorskip("numba", reason="numba (the `fast` extra) is not installed")
    monkeypatch.delenv("KINLAB_NO_NUMBA", raising=False)
    rig = kl.demo_rig("character")
    targets, _ = reachable(rig.skeleton, rig.ik_bones, 8, seed=13)
    targets += 3.0
    batch = kl.solve_ik_batch(rig, targets)
    for i, x in enumerate(targets):
        one = kl.solve_ik(rig, x)
        np.testing.assert_array_equal(batch.angles[i], one.angles)
        assert batch.reason[i] == one.reason and batch.iterations[i] == one.iterations
