"""Animation principles: volume kept by squash & stretch, the ball's physics, exact springs."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import kinlab as kl
from kinlab.principles import bouncing_ball, follow_through, spring_follow, squash_stretch

vectors = st.lists(st.floats(-3, 3), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.05, 20), vectors, vectors)
def test_squash_stretch_keeps_volume_and_the_center(s, direction, center):
    T = squash_stretch(s, direction, center)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0, rel=1e-9)
    np.testing.assert_allclose(T @ np.r_[center, 1.0], np.r_[center, 1.0], atol=1e-9)
    d = np.array(direction) / np.linalg.norm(direction)
    np.testing.assert_allclose(T[:3, :3] @ d, s * d, atol=1e-9)  # stretched along d ...
    across = np.cross(d, [1.0, 0, 0] if abs(d[0]) < 0.9 else [0, 1.0, 0])
    np.testing.assert_allclose(T[:3, :3] @ across, across / np.sqrt(s), atol=1e-9)  # ... shrunk across


def test_squash_stretch_keeps_a_closed_mesh_volume():
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    for s in (0.3, 0.8, 1.7):
        m = ball.copy()
        m.apply_transform(squash_stretch(s, (1.0, 2.0, -0.5), (0.1, 0, 0)))
        assert m.volume == pytest.approx(ball.volume, rel=1e-9)


def test_bouncing_ball_arcs_timing_and_floor():
    g, h, e, r = 9.81, 1.0, 0.6, 0.1
    t = np.linspace(0, 2.5, 5001)
    T = bouncing_ball(t, height=h, gravity=g, restitution=e, radius=r, speed=0.5)
    assert np.allclose(np.linalg.det(T[:, :3, :3]), 1.0)  # volume kept every frame
    # the ball's lowest point: centre minus its half-height along y; never below the floor
    low = T[:, 1, 3] - r * np.linalg.norm(T[:, 1, :3], axis=1)
    assert low.min() > -1e-12
    # impacts where physics puts them: t0 = sqrt(2h/g), then flights of 2·e^k·v0/g
    v0 = np.sqrt(2 * g * h)
    impacts = v0 / g + np.cumsum([0] + [2 * v0 * e**k / g for k in range(1, 4)])
    for k, ti in enumerate(impacts):
        i = np.argmin(np.abs(t - ti))
        assert low[i] < 1e-3
        if k:  # apex half way through the flight, at e^(2k) of the drop height
            apex = np.argmin(np.abs(t - (impacts[k - 1] + ti) / 2))
            assert low[apex] == pytest.approx(h * e ** (2 * k), rel=1e-3)
    # arcs: during the drop the path is a parabola y = h - g x² / (2 speed²)
    drop = t < impacts[0] - 0.05
    x = T[drop, 0, 3]
    np.testing.assert_allclose(low[drop], h - g * x**2 / (2 * 0.5**2), atol=1e-9)
    # squash at an impact (flat) and stretch when falling fast (tall)
    i0 = np.argmin(np.abs(t - impacts[0]))
    height_of_ball = 2 * r * np.linalg.norm(T[:, 1, :3], axis=1)
    assert height_of_ball[i0] < 1.2 * r and height_of_ball[np.argmin(np.abs(t - (impacts[0] - 0.08)))] > 2 * r


def test_spring_step_response_is_exact():
    f, zeta = 1.5, 0.3
    w = 2 * np.pi * f
    wd = w * np.sqrt(1 - zeta**2)
    t = np.sort(np.concatenate([[0.0], np.random.default_rng(0).uniform(0, 3, 60)]))  # uneven steps
    x = spring_follow(np.ones_like(t), t, f, zeta, x0=0.0, v0=0.0)
    exact = 1 - np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))
    np.testing.assert_allclose(x, exact, atol=1e-12)
    # a target moving at constant speed c is followed with the steady lag 2ζc/ω
    c = 2.0
    lagging = spring_follow(c * t, t, f, zeta, x0=-2 * zeta * c / w, v0=c)
    np.testing.assert_allclose(c * t - lagging, 2 * zeta * c / w, atol=1e-12)


def test_spring_is_frame_rate_independent_and_stable():
    curve = lambda t: np.sin(3 * t) + 0.5 * (t > 1.0) * (t - 1.0)
    t30, t120 = np.arange(0, 3, 1 / 30), np.arange(0, 3, 1 / 120)
    a = spring_follow(curve(t30), t30, 2.0, 0.2)
    b = spring_follow(curve(t120), t120, 2.0, 0.2)[::4]
    assert np.abs(a - b).max() < 0.01 * np.ptp(a)  # the same curve, to the sampling of the target
    # a stiff spring (100 Hz at 30 fps: ω·h = 21, where explicit Euler would blow up) stays
    # bounded and sticks to the target, lagging by 2ζ·speed/ω (speed ≤ 3.5 here)
    stiff = spring_follow(curve(t30), t30, 100.0, 0.5)
    assert np.isfinite(stiff).all() and np.abs(stiff - curve(t30)).max() < 2 * 0.5 * 3.5 / (2 * np.pi * 100)


def test_follow_through_is_the_same_at_30_and_120_fps():
    rig = kl.demo_rig("robot-arm")
    skel = rig.skeleton
    paths = []
    for fps in (30, 120):
        t = np.arange(0, 4 + 1e-9, 1 / fps)
        poses = follow_through(skel, rig.animation.sample(t), t, bones=[4, 5], frequency=2.5, damping_ratio=0.3)
        paths.append(kl.tips(skel, [5], T=kl.forward_kinematics(skel, poses))[:, 0])
    size = skel.length.sum()
    assert np.abs(paths[0] - paths[1][::4]).max() < 0.01 * size
    keyed = kl.tips(skel, [5], T=kl.forward_kinematics(skel, rig.animation.sample(np.arange(0, 4 + 1e-9, 1 / 30))))
    assert np.abs(paths[0] - keyed[:, 0]).max() > 0.02 * size  # the hand really trails


def test_follow_through_without_motion_changes_nothing():
    rig = kl.demo_rig("finger")
    t = np.linspace(0, 1, 31)
    poses = np.broadcast_to(rig.animation.sample(0.5), (31, 4, 3))
    out = follow_through(rig.skeleton, poses, t, bones=[1, 2, 3])
    T0, T1 = kl.forward_kinematics(rig.skeleton, poses), kl.forward_kinematics(rig.skeleton, out)
    np.testing.assert_allclose(T1, T0, atol=1e-9)


def test_bad_arguments():
    with pytest.raises(kl.KinlabValueError, match="stretch: expected factors > 0"):
        squash_stretch(0.0)
    with pytest.raises(kl.KinlabValueError, match="direction: expected a non-zero vector"):
        squash_stretch(2.0, (0, 0, 0))
    with pytest.raises(kl.KinlabValueError, match="restitution"):
        bouncing_ball([0.0], restitution=1.0)
    with pytest.raises(kl.KinlabValueError, match="strictly increasing"):
        spring_follow([0.0, 1.0], [0.0, 0.0], 1.0, 0.5)
