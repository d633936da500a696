"""Skeletons, rigs and animations behave as values: copy, deep copy, pickle, a spawn process pool."""

import copy
import multiprocessing
import pickle

import numpy as np
import pytest

import kinlab as kl


def skeleton() -> kl.Skeleton:
    joints = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [3, 0, 0]]
    return kl.Skeleton.from_joints(
        joints, [[0, 1], [1, 2], [2, 3], [2, 4]], names=["hip", "knee", "toe", "heel"], xzx_min=np.full((4, 3), -90)
    )


def rig() -> kl.Rig:
    skel = skeleton()
    vertices = np.array([[0.5, 0, 0], [1.5, 0.1, 0], [2.2, 0.6, 0], [2.6, 0, 0.1]])
    anim = kl.Animation(4, {1: [(0.0, [0, 0, 0]), (1.0, [0, 45, 0])]})
    return kl.Rig(skel, vertices, [[0, 1, 2], [1, 2, 3]], np.eye(4), anim, ik_bones=[2, 3], name="leg")


def used(s: kl.Skeleton) -> kl.Skeleton:
    """``s`` after FK, the Jacobian and IK have built and cached what they keep with it."""
    kl.forward_kinematics(s)
    kl.forward_kinematics(s, np.zeros((3, s.n_bones, 3)))
    kl.kinematics_jacobian(s, [2, 3])
    kl.solve_ik(s, kl.tips(s, [2, 3]) + 0.01, [2, 3])
    return s


def pickled(x):
    return pickle.loads(pickle.dumps(x))


COPIES = {"copy.copy": copy.copy, "copy.deepcopy": copy.deepcopy, "pickle": pickled, "method": lambda x: x.copy()}


def arrays(s: kl.Skeleton) -> dict[str, np.ndarray]:
    names = ["parent", "rest_T", "length", "weight_index", "xzx_min", "xzx_max", "order", "xzx"]
    return {name: getattr(s, name) for name in names}


@pytest.mark.parametrize("fresh", [True, False], ids=["fresh", "after-fk"])
@pytest.mark.parametrize("how", COPIES)
def test_skeleton_copies_are_equal_and_independent(how, fresh):
    s = skeleton().at(np.arange(12.0).reshape(4, 3))
    if not fresh:
        used(s)
    c = COPIES[how](s)
    assert type(c) is kl.Skeleton and c is not s
    for name, value in arrays(s).items():
        np.testing.assert_array_equal(getattr(c, name), value, err_msg=name)
    assert c.names == s.names
    # Same answers from the copy (its cached analysis rebuilt or shared), and a pose of its own.
    np.testing.assert_allclose(kl.forward_kinematics(c), kl.forward_kinematics(s), atol=1e-12)
    np.testing.assert_allclose(kl.kinematics_jacobian(c, [3]), kl.kinematics_jacobian(s, [3]), atol=1e-12)
    before = s.xzx.copy()
    c.xzx = np.full((4, 3), 30.0)
    c.xzx[0, 0] = 5.0
    np.testing.assert_array_equal(s.xzx, before)
    s.xzx = np.zeros((4, 3))
    assert c.xzx[0, 0] == 5.0
    np.testing.assert_allclose(kl.forward_kinematics(c), kl.forward_kinematics(skeleton().at(c.xzx)), atol=1e-12)
    # Nothing writable is shared; deep copies and pickles share nothing at all.
    for name, value in arrays(c).items():
        if np.shares_memory(value, arrays(s)[name]):
            assert how in ("copy.copy", "method") and not value.flags.writeable, name
    with pytest.raises(AttributeError, match="read-only"):
        c.parent = np.zeros(4, int)


def test_skeleton_caches_are_not_pickled():
    """A skeleton that has been through FK, the Jacobian and IK pickles to the same bytes as a fresh one."""
    assert pickle.dumps(used(skeleton())) == pickle.dumps(skeleton())


def test_unpickled_structure_is_read_only_and_validated():
    c = pickled(skeleton())
    assert not c.rest_T.flags.writeable and not c.parent.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        c.length[0] = 3.0


@pytest.mark.parametrize("how", COPIES)
def test_rig_copies_are_equal_and_independent(how):
    r = rig()
    used(r.skeleton)
    c = COPIES[how](r)
    assert type(c) is kl.Rig and c.name == "leg" and c.ik_bones == [2, 3]
    for name in ("vertices", "faces", "weights"):
        np.testing.assert_array_equal(getattr(c, name), getattr(r, name))
        assert not np.shares_memory(getattr(c, name), getattr(r, name)), name
    np.testing.assert_allclose(c.animation.sample([0.25, 0.5]), r.animation.sample([0.25, 0.5]))
    np.testing.assert_allclose(c.deform(np.full((4, 3), 20.0)), r.deform(np.full((4, 3), 20.0)), atol=1e-12)
    c.skeleton.xzx = np.full((4, 3), 10.0)
    c.vertices[0] = 99.0
    c.animation.set_key(1, 0.5, [1, 2, 3])
    c.ik_bones.append(0)
    np.testing.assert_array_equal(r.skeleton.xzx, 0.0)
    assert r.vertices[0, 0] == 0.5 and r.ik_bones == [2, 3]
    assert r.animation.n_keys == 2 and c.animation.n_keys == 3


@pytest.mark.parametrize("how", COPIES)
def test_animation_copies_are_independent(how):
    times, values = np.array([0.0, 1.0, 2.0]), np.array([[0.0, 0, 0], [0, 45, 0], [10, 0, 0]])
    t = [0.25, 0.5, 1.5]
    want = kl.Animation(2, {0: (times.copy(), values.copy())}, loop=True).sample(t)
    a = kl.Animation(2, {0: (times, values)}, loop=True)
    values[1, 1] = 90.0  # the caller's arrays are not kept
    c = COPIES[how](a)
    c.set_key(0, 0.5, [1, 2, 3])
    c.remove_key(0, 0.0)
    assert a.n_keys == 3 and c.n_keys == 3 and c.loop
    np.testing.assert_allclose(a.sample(t), want)
    assert [k for k, _ in c.keys(0)] == [0.5, 1.0, 2.0]


def test_rigs_cross_a_spawn_process_pool():
    """Rigs (with their caches filled) go to spawned workers and back; a hang fails, it does not hang."""
    rigs = [rig() for _ in range(3)]
    for i, r in enumerate(rigs):
        r.skeleton.xzx = np.full((4, 3), 10.0 * i)
        used(r.skeleton)
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        deformed = pool.map_async(kl.Rig.deform, rigs).get(timeout=120)
        back = pool.map_async(copy.copy, rigs).get(timeout=60)
    for r, v, b in zip(rigs, deformed, back, strict=True):
        np.testing.assert_allclose(v, r.deform(), atol=1e-12)
        np.testing.assert_array_equal(b.skeleton.xzx, r.skeleton.xzx)
        np.testing.assert_allclose(b.deform(), r.deform(), atol=1e-12)


def test_reprs_say_what_they_are():
    s = skeleton()
    assert repr(s) == "Skeleton(4 bones: hip, knee, toe, heel; 1 root, 4 weight columns, at rest)"
    assert repr(s.at(np.ones(12))).endswith("posed)")
    many = kl.Skeleton.from_joints(np.arange(30.0).reshape(10, 3))
    assert repr(many).startswith("Skeleton(9 bones: bone0, bone1, bone2, bone3, bone4, bone5, … (+3 more); 1 root,")
    r = rig()
    assert repr(r) == (
        "Rig('leg': Skeleton(4 bones: hip, knee, toe, heel; 1 root, 4 weight columns, at rest); "
        "4 vertices, 2 faces, weights; animation of 1 tracks, 2 keys; ik_bones [2, 3])"
    )
    assert "no mesh" in repr(kl.Rig(s))


@pytest.mark.parametrize("how", ["copy.copy", "copy.deepcopy", "pickle", "method"])
def test_a_motion_capture_rig_copies_as_itself_with_its_root_motion(how):
    clip = kl.read_bvh(kl.DEMO_CLIP)
    make = {
        "copy.copy": copy.copy,
        "copy.deepcopy": copy.deepcopy,
        "pickle": lambda r: pickle.loads(pickle.dumps(r)),
        "method": lambda r: r.copy(),
    }[how]
    dup = make(clip)
    assert type(dup) is kl.MocapRig and dup.joints == clip.joints
    np.testing.assert_array_equal(dup.root_translation, clip.root_translation)
    np.testing.assert_array_equal(dup.frame_times, clip.frame_times)
    dup.root_translation[0] += 1.0  # independent: the original keeps its root motion
    assert not np.array_equal(dup.root_translation, clip.root_translation)
    t = clip.frame_times[[0, 5]]
    np.testing.assert_allclose(kl.posed_transforms(make(clip), t), kl.posed_transforms(clip, t))
