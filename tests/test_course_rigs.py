"""Conformance on the published course rigs (../shared/data/course-rigs; skipped when absent)."""

import warnings

import numpy as np
from scipy.interpolate import CubicHermiteSpline

import kinlab as kl


def read(path):
    """The rig; published rigs whose weights come from bounded biharmonic weights carry tiny
    negatives, which kinlab reads as given with a warning: that one warning is allowed."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rig = kl.read_rig(path)
    for w in caught:
        assert issubclass(w.category, kl.KinlabWarning) and "is the most negative of" in str(w.message), w.message
    return rig


def random_poses(skel, rng, count):
    lo = np.clip(skel.xzx_min, -180, 180)
    hi = np.clip(skel.xzx_max, -180, 180)
    return rng.uniform(lo, hi, (count, skel.n_bones, 3))


def test_files_parse(course_rig_path):
    rig = read(course_rig_path)
    assert rig.vertices.shape[1] == 3 and rig.faces.shape[1] == 3
    assert rig.weights.shape == (len(rig.vertices), rig.skeleton.n_weights)
    np.testing.assert_allclose(rig.weights.sum(axis=1), 1.0, atol=1e-6)
    assert rig.weights.min() > -1e-3  # non-negative, but for bounded biharmonic weights' tiny negatives


def test_rest_pose_is_identity_and_rest_skin_is_the_mesh(course_rig_path):
    rig = read(course_rig_path)
    T = kl.forward_kinematics(rig.skeleton)
    np.testing.assert_allclose(T, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    np.testing.assert_allclose(rig.deform(), rig.vertices, atol=1e-12)


def test_child_tails_meet_parent_tips_in_every_pose(course_rig_path):
    rig = read(course_rig_path)
    skel = rig.skeleton
    rng = np.random.default_rng(0)
    poses = random_poses(skel, rng, 20)
    if rig.animation.n_keys:
        poses = np.concatenate([poses, rig.animation.sample(np.linspace(rig.animation.start, rig.animation.end, 20))])
    T = kl.forward_kinematics(skel, poses)
    has = skel.parent >= 0
    tips, tails = kl.tips(skel, T=T), kl.tails(skel, T=T)
    np.testing.assert_allclose(tails[:, has], tips[:, skel.parent[has]], atol=1e-9)


def test_catmull_rom_hits_keys_and_matches_hermite(course_rig_path):
    rig = read(course_rig_path)
    for bone in rig.animation.bones:
        keys = rig.animation.keys(bone)
        for t, v in keys:
            np.testing.assert_allclose(kl.catmull_rom_interpolation(keys, t), v, atol=1e-9)
        times = np.array([t for t, _ in keys])
        values = np.array([v for _, v in keys])
        m = np.empty_like(values)
        m[0] = (values[1] - values[0]) / (times[1] - times[0])
        m[-1] = (values[-1] - values[-2]) / (times[-1] - times[-2])
        m[1:-1] = (values[2:] - values[:-2]) / (times[2:] - times[:-2])[:, None]
        t = np.linspace(times[0], times[-1], 101)
        ref = CubicHermiteSpline(times, values, m, axis=0)(t)
        np.testing.assert_allclose(rig.animation.sample(t)[:, bone], ref, atol=1e-9)


def test_lbs_matches_per_bone_loop_on_course_mesh(course_rig_path):
    from reference import lbs_loop

    rig = read(course_rig_path)
    skel = rig.skeleton
    pose = random_poses(skel, np.random.default_rng(1), 1)[0]
    T = kl.forward_kinematics(skel, pose)
    ref = lbs_loop(rig.vertices, skel.weight_index, T, rig.weights)
    np.testing.assert_allclose(rig.deform(pose), ref, atol=1e-12)


def test_round_trip(course_rig_path, tmp_path):
    rig = read(course_rig_path)
    kl.write_rig(rig, tmp_path / "copy.json")
    back = read(tmp_path / "copy.json")
    np.testing.assert_array_equal(back.vertices, rig.vertices)
    np.testing.assert_array_equal(back.weights, rig.weights)
    np.testing.assert_array_equal(back.skeleton.rest_T, rig.skeleton.rest_T)
    assert back.ik_bones == rig.ik_bones
