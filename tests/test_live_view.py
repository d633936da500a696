"""The live view in the kernel: what it sends the browser (angles, matrices, the skeleton its FK
needs) and sliders linked on the client.  The browser side is tests/test_browser.py."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kinlab as kl

pytest.importorskip("anywidget", reason="the live view needs the jupyter extra: pip install '.[jupyter]'")
import ipywidgets as W

from kinlab.notebook.live import LiveView


def _angles(data: bytes) -> np.ndarray:
    return np.frombuffer(data, np.float64).reshape(-1, 3)


def _column_major(data: bytes, dtype=np.float64) -> np.ndarray:
    return np.frombuffer(data, dtype).reshape(-1, 4, 4).transpose(0, 2, 1)


@pytest.mark.parametrize("name", ["robot-arm", "character"])
def test_live_view_sends_angles_and_the_skeleton_its_fk_needs(name):
    rig = kl.demo_rig(name)
    view = LiveView(rig, paths=rig.ik_bones)
    skel, n = rig.skeleton, rig.skeleton.n_bones
    state = view.skeleton
    np.testing.assert_array_equal(np.frombuffer(state["parents"], np.int32), skel.parent)
    np.testing.assert_array_equal(_column_major(state["rest"]), skel.rest_T)
    eye = _column_major(state["rest_inverse"]) @ skel.rest_T
    np.testing.assert_allclose(eye, np.broadcast_to(np.eye(4), eye.shape), atol=1e-12)
    np.testing.assert_array_equal(np.frombuffer(state["lengths"], np.float64), skel.length)
    rng = np.random.default_rng(1)
    pose = rng.uniform(np.maximum(skel.xzx_min, -120), np.minimum(skel.xzx_max, 120))
    first = view.pose_id
    view.update(pose)
    assert view.pose_id == first + 1 and view.source == "pose" and view.matrices == b""
    np.testing.assert_array_equal(_angles(view.pose), pose)
    np.testing.assert_array_equal(view.xzx, pose)
    view.update(pose)  # the browser shows it already: nothing is sent
    assert view.pose_id == first + 1
    T = kl.forward_kinematics(skel, pose)
    view.update(T=T)  # transforms are sent as they are
    assert view.pose_id == first + 2
    np.testing.assert_allclose(_column_major(view.matrices, np.float32), T, atol=1e-6)
    view.update(pose)  # back to angles: the browser is told, though the angles did not change
    assert view.pose_id == first + 3 and view.matrices == b""
    assert rig.skeleton.xzx.any() == skel.xzx.any()  # the view poses its own copy
    with pytest.raises(kl.KinlabValueError, match="method"):
        view.update(method="magic")
    with pytest.raises(kl.ShapeError):
        view.update(np.zeros((n + 1, 3)))
    with pytest.raises(kl.KinlabTypeError, match="rig"):
        LiveView(skel)


def test_view_state_comes_from_one_fk_per_pose(monkeypatch):
    """__init__ poses the skeleton once (framing, paths' samples and keys: one batch each)."""
    from kinlab.notebook import live

    rig = kl.demo_rig("robot-arm")
    calls = []
    fk = live.forward_kinematics
    monkeypatch.setattr(live, "forward_kinematics", lambda skel, *a: calls.append(a) or fk(skel, *a))
    view = LiveView(rig, paths=rig.ik_bones)
    n, anim = rig.skeleton.n_bones, rig.animation
    keys = len({t for b in anim.bones for t, _ in anim.keys(b)})
    assert [np.shape(a[0]) if a else None for a in calls] == [None, (live.PATH_SAMPLES, n, 3), (keys, n, 3)]
    # the framing holds every bone end of the pose and of the animation's samples
    T = fk(rig.skeleton, rig.animation.sample(np.linspace(rig.animation.start, rig.animation.end, 50)))
    ends = np.concatenate([kl.tips(rig.skeleton, T=T).reshape(-1, 3), kl.tails(rig.skeleton, T=T).reshape(-1, 3)])
    center, radius = np.array(view.camera["center"]), view.camera["radius"]
    assert np.linalg.norm(ends - center, axis=1).max() <= radius + 1e-9


def test_linked_sliders_pose_the_view_without_a_round_trip():
    rig = kl.demo_rig("robot-arm")
    view = LiveView(rig)
    sliders = [W.FloatSlider(min=-180, max=180) for _ in range(2)]
    view.link_pose_sliders(sliders, [(1, 1), (2, 0)])
    assert view.pose_links == [[sliders[0], 1, 1], [sliders[1], 2, 0]]
    first = view.pose_id
    sliders[0].value = 30.0  # as the browser reports a slider it moved
    assert view.xzx[1, 1] == 30.0 and view.pose_id == first  # the kernel knows; nothing is sent
    pose = view.xzx
    view.update(pose)  # what a widget observing the slider asks: the browser shows it already
    assert view.pose_id == first
    pose[3, 2] = 10.0  # an angle no slider drives: sent
    view.update(pose)
    assert view.pose_id == first + 1 and _angles(view.pose)[3, 2] == 10.0
    browser = pose.copy()
    browser[2, 0] = -45.0  # the browser reports its pose after a linked slider moved
    view.set_state({"pose": memoryview(browser.tobytes())})
    np.testing.assert_array_equal(view.xzx, browser)
    view.link_pose_sliders(sliders[1:], [(4, 1)])  # relinked: the first slider drives nothing
    sliders[0].value = 60.0
    sliders[1].value = 20.0
    assert view.xzx[1, 1] == 30.0 and view.xzx[4, 1] == 20.0
    view.link_pose_sliders([], [])
    assert view.pose_links == []
    for sliders, slots, error, match in [
        ([W.FloatSlider()], [], kl.KinlabValueError, "one"),
        ([W.Button()], [(0, 0)], kl.KinlabTypeError, "float value"),
        ([W.FloatSlider()], [(0, 3)], kl.KinlabValueError, "axis"),
        ([W.FloatSlider()], [(rig.skeleton.n_bones, 0)], kl.KinlabValueError, "bone"),
        ([W.FloatSlider()], [(0.5, 0)], kl.KinlabTypeError, "ints"),
    ]:
        with pytest.raises(error, match=match):
            view.link_pose_sliders(sliders, slots)


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 40), st.floats(1.0, 120.0), st.floats(-5.0, 5.0), st.integers(0, 2**32 - 1))
def test_bake_sends_poses_as_their_fk_and_transforms_as_given(n_frames, fps, start, seed):
    rig = kl.demo_rig("robot-arm")
    skel, n = rig.skeleton, rig.skeleton.n_bones
    view = LiveView(rig)
    rng = np.random.default_rng(seed)
    poses = rng.uniform(np.maximum(skel.xzx_min, -150), np.minimum(skel.xzx_max, 150), (n_frames, n, 3))
    view.bake(poses, fps, start, captions=[f"frame {i}" for i in range(n_frames)])
    clip = view.clip
    assert (clip["n_frames"], clip["fps"], clip["start"], view.source) == (n_frames, fps, start, "clip")
    T = np.array([kl.forward_kinematics(skel.at(p)) for p in poses])  # one pose at a time: independent of the batch
    np.testing.assert_allclose(_column_major(clip["matrices"], np.float32), T.reshape(-1, 4, 4), atol=1e-5)
    assert clip["captions"] == [f"frame {i}" for i in range(n_frames)]
    np.testing.assert_array_equal(view.baked.poses, poses)
    # squash and stretch, a root that travels: transforms that no angles give, sent as they are
    S = T.copy()
    S[..., :3, :3] *= rng.uniform(0.3, 3.0, (n_frames, n, 1, 3))
    S[..., :3, 3] += rng.normal(size=(n_frames, 1, 3))
    view.bake(T=S, fps=fps, start=start)
    np.testing.assert_allclose(_column_major(view.clip["matrices"], np.float32), S.reshape(-1, 4, 4), atol=1e-4)
    assert view.baked.poses is None and "captions" not in view.clip
    # the frame shown at a time: the nearest frame time (brute force), held at the ends
    times = start + np.arange(n_frames) / fps
    for when in rng.uniform(start - 1, times[-1] + 1, 20):
        nearest = int(np.argmin(np.abs(times - when)))
        assert abs(times[view.baked.frame_at(when)] - when) <= abs(times[nearest] - when) + 1e-9


def test_bake_refuses_what_it_cannot_play_naming_the_field():
    rig = kl.demo_rig("robot-arm")
    n = rig.skeleton.n_bones
    view = LiveView(rig)
    T = np.broadcast_to(np.eye(4), (3, n, 4, 4)).copy()
    projective = T.copy()
    projective[1, 2, 3, 0] = 0.5
    for kwargs, error, match in [
        ({}, kl.KinlabValueError, "exactly one of poses .* got neither"),
        ({"poses": np.zeros((3, n, 3)), "T": T}, kl.KinlabValueError, "got both"),
        ({"poses": np.zeros((3, n + 1, 3))}, kl.ShapeError, "poses"),
        ({"T": T[:, :, :3]}, kl.ShapeError, "T"),
        ({"T": projective}, kl.KinlabValueError, r"T\[1, 2\]: expected an affine transform"),
        ({"T": T[:0]}, kl.KinlabValueError, "at least one frame"),
        ({"T": T, "fps": 0}, kl.KinlabValueError, "fps"),
        ({"T": T, "fps": float("nan")}, kl.KinlabValueError, "fps"),
        ({"T": T, "fps": True}, kl.KinlabValueError, "fps"),
        ({"T": T, "start": float("inf")}, kl.KinlabValueError, "start"),
        ({"T": T, "captions": ["a", "b"]}, kl.KinlabValueError, r"captions: expected one line per frame \(3\), got 2"),
    ]:
        with pytest.raises(error, match=match):
            view.bake(**kwargs)
    assert view.baked is None and view.source == "pose"  # nothing was sent


def test_frame_holds_the_whole_clip_seen_from_the_direction_asked():
    clip = kl.read_bvh(kl.DEMO_CLIP)  # a root that travels: the first pose's framing misses most of the walk
    t = clip.frame_times[::4]
    T = kl.posed_transforms(clip, t)
    view = LiveView(clip)
    view.orbit = {"position": [5.0, 0, 0], "target": [0.0, 0, 0], "up": [0.0, 1, 0]}  # the user turned it
    view.bake(T=T, fps=1 / (t[1] - t[0]))
    view.frame()
    ends = np.concatenate([kl.tips(clip.skeleton, T=T).reshape(-1, 3), kl.tails(clip.skeleton, T=T).reshape(-1, 3)])
    center, radius = np.array(view.camera["center"]), view.camera["radius"]
    assert np.linalg.norm(ends - center, axis=1).max() <= radius + 1e-9
    assert radius <= 0.5 * np.ptp(ends, axis=0).max() * np.sqrt(3) + 1e-9  # a bounding sphere, not a huge one
    assert view.orbit == {} and view.look["radius"] == radius  # the new framing is shown, markers sized to it
    corners = [[-0.3, 0, 0], [1.9, 0, 0], [-0.3, 1.5, 0], [1.9, 1.5, 0]]
    view.frame(corners, direction=(0.2, 0.25, 1.0))
    np.testing.assert_allclose(view.camera["center"], [0.8, 0.75, 0])
    np.testing.assert_allclose(view.camera["direction"], np.array([0.2, 0.25, 1.0]) / np.linalg.norm([0.2, 0.25, 1]))
    with pytest.raises(kl.KinlabValueError, match="direction: expected a nonzero"):
        view.frame(corners, direction=(0, 0, 0))
    with pytest.raises(kl.ShapeError, match="points"):
        view.frame([[0.0, 1.0]])
