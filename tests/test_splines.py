import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicHermiteSpline

import kinlab as kl


@st.composite
def tracks(draw, min_keys=2, max_keys=8):
    k = draw(st.integers(min_keys, max_keys))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    times = np.cumsum(rng.uniform(0.1, 2.0, k)) - 1.0
    values = rng.uniform(-180, 180, (k, 3))
    return list(zip(times, values, strict=True))


def spec_tangents(times, values):
    m = np.empty_like(values)
    m[1:-1] = (values[2:] - values[:-2]) / (times[2:] - times[:-2])[:, None]
    m[0] = (values[1] - values[0]) / (times[1] - times[0])
    m[-1] = (values[-1] - values[-2]) / (times[-1] - times[-2])
    return m


@given(tracks())
def test_catmull_rom_hits_every_key(keys):
    for t, v in keys:
        np.testing.assert_allclose(kl.catmull_rom_interpolation(keys, t), v, atol=1e-9)


@given(tracks())
def test_catmull_rom_matches_scipy_hermite_with_spec_tangents(keys):
    times = np.array([t for t, _ in keys])
    values = np.array([v for _, v in keys])
    ref = CubicHermiteSpline(times, values, spec_tangents(times, values), axis=0)
    t = np.linspace(times[0], times[-1], 57)
    np.testing.assert_allclose(kl.catmull_rom_interpolation(keys, t), ref(t), atol=1e-9)


@given(tracks())
def test_tcb_zero_equals_catmull_rom(keys):
    t = np.linspace(keys[0][0] - 1, keys[-1][0] + 1, 41)
    np.testing.assert_allclose(kl.tcb_interpolation(keys, t), kl.catmull_rom_interpolation(keys, t), atol=1e-9)


@given(tracks(), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
def test_tcb_hits_keys_and_is_continuous(keys, tension, continuity, bias):
    for t, v in keys:
        np.testing.assert_allclose(kl.tcb_interpolation(keys, t, tension, continuity, bias), v, atol=1e-9)


def test_tcb_tension_one_stops_at_keys():
    keys = [(0, [0.0]), (1, [1.0]), (2, [3.0])]
    eps = 1e-6
    v = kl.tcb_interpolation(keys, [1 - eps, 1 + eps], tension=1.0)
    assert abs(v[1, 0] - v[0, 0]) / (2 * eps) < 1e-4  # zero velocity through the middle key


def test_continuity_makes_a_corner():
    keys = [(0, [0.0]), (1, [1.0]), (2, [0.0])]
    eps = 1e-6
    smooth = kl.tcb_interpolation(keys, [1 - eps, 1, 1 + eps])
    left, right = (smooth[1] - smooth[0]) / eps, (smooth[2] - smooth[1]) / eps
    np.testing.assert_allclose(left, right, atol=1e-4)
    corner = kl.tcb_interpolation(keys, [1 - eps, 1, 1 + eps], continuity=-1.0)
    assert np.allclose((corner[1] - corner[0]) / eps, 1.0, atol=1e-3)  # arrives on the chord
    assert np.allclose((corner[2] - corner[1]) / eps, -1.0, atol=1e-3)  # leaves on the chord


@given(tracks())
def test_linear_interpolation_is_piecewise_linear(keys):
    times = np.array([t for t, _ in keys])
    values = np.array([v for _, v in keys])
    t = np.linspace(times[0] - 1, times[-1] + 1, 33)
    ref = np.column_stack([np.interp(t, times, values[:, c]) for c in range(3)])
    np.testing.assert_allclose(kl.linear_interpolation(keys, t), ref, atol=1e-9)


def test_values_are_held_outside_the_keys_and_one_key_is_constant():
    keys = [(1.0, [1, 2, 3]), (2.0, [4, 5, 6])]
    np.testing.assert_allclose(kl.catmull_rom_interpolation(keys, -5.0), [1, 2, 3])
    np.testing.assert_allclose(kl.catmull_rom_interpolation(keys, 9.0), [4, 5, 6])
    one = [(3.0, [7, 8, 9])]
    for f in (kl.catmull_rom_interpolation, kl.linear_interpolation, kl.tcb_interpolation):
        np.testing.assert_allclose(f(one, [0.0, 3.0, 10.0]), [[7, 8, 9]] * 3)


def test_shapes_scalar_and_array_and_scalar_values():
    keys = [(0, [0, 0, 0]), (1, [1, 1, 1]), (2, [0, 2, 0])]
    assert kl.catmull_rom_interpolation(keys, 0.5).shape == (3,)
    assert kl.catmull_rom_interpolation(keys, np.linspace(0, 2, 7)).shape == (7, 3)
    scalar_keys = [(0, 0.0), (1, 1.0)]
    assert kl.catmull_rom_interpolation(scalar_keys, 0.5).shape == ()
    assert kl.linear_interpolation(scalar_keys, [0.25, 0.5]).tolist() == [0.25, 0.5]


@pytest.mark.parametrize(
    ("keys", "match"),
    [
        ([], "the track is empty"),
        ([(0, [0, 0, 0]), (0, [1, 1, 1])], r"duplicate key times t\[0\] = 0, t\[1\] = 0"),
        ([(1, [0, 0, 0]), (0, [1, 1, 1])], "unsorted key times"),
        ([(0, [0, 0, 0]), (1, [1, 1])], "every value must have one shape"),
        ([(0, [0, np.nan, 0])], "NaN"),
        ([(np.nan, [0, 0, 0])], "times: NaN"),
        ([(0, [0, 0, 0], 5)], r"keyframes\[0\]: expected a \(t, value\) pair"),
        (42, "expected a sequence of"),
    ],
)
def test_bad_tracks(keys, match):
    with pytest.raises(kl.KinlabError, match=match) as info:
        kl.catmull_rom_interpolation(keys, 0.5)
    assert isinstance(info.value, ValueError | TypeError)


def test_easing_curves():
    s = np.linspace(0, 1, 101)
    for f in (kl.ease_in, kl.ease_out, kl.ease_in_out, kl.smoothstep):
        y = f(s)
        assert y[0] == 0 and y[-1] == 1 and np.all(np.diff(y) >= 0)
    assert kl.ease_in(0.5) < 0.5 < kl.ease_out(0.5)
    np.testing.assert_allclose(kl.ease_in_out(0.5), 0.5)
    np.testing.assert_allclose(kl.smoothstep([-1, 2]), [0, 1])


@settings(max_examples=20)
@given(tracks(min_keys=1))
def test_animation_samples_full_poses(keys):
    anim = kl.Animation(4, {2: keys}, base=np.ones((4, 3)))
    t = np.linspace(anim.start, anim.end, 9)
    poses = anim.sample(t)
    assert poses.shape == (9, 4, 3)
    np.testing.assert_allclose(poses[:, 2], kl.catmull_rom_interpolation(keys, t))
    np.testing.assert_array_equal(poses[:, [0, 1, 3]], 1.0)
    assert anim.sample(t[3]).shape == (4, 3)


def test_animation_loop_and_settings():
    keys = [(0, [0, 0, 0]), (1, [10, 0, 0]), (2, [0, 0, 0])]
    anim = kl.Animation(1, {0: keys}, loop=True)
    np.testing.assert_allclose(anim.sample(2.5), anim.sample(0.5))
    np.testing.assert_allclose(anim.sample(-0.5), anim.sample(1.5))
    held = anim.copy(loop=False)
    np.testing.assert_allclose(held.sample(2.5), [[0, 0, 0]])
    lin = anim.copy(interpolation="linear", loop=False)
    np.testing.assert_allclose(lin.sample(0.5), [[5, 0, 0]])
    tcb = anim.copy(interpolation="tcb", tension=0.5)
    assert tcb.sample(0.5)[0, 0] != anim.sample(0.5)[0, 0]
    assert "1 tracks, 3 keys" in repr(anim)
    with pytest.raises(kl.KeyframeError, match="interpolation: expected one of"):
        kl.Animation(1, {0: keys}, interpolation="bezier")


def test_animation_key_editing():
    anim = kl.Animation(2)
    anim.set_key(1, 1.0, [0, 10, 0])
    anim.set_key(1, 0.0, [0, 0, 0])
    anim.set_key(1, 1.0, [0, 20, 0])  # replaces
    assert [t for t, _ in anim.keys(1)] == [0.0, 1.0]
    np.testing.assert_allclose(anim.sample(1.0)[1], [0, 20, 0])
    anim.remove_key(1, 0.0)
    anim.remove_key(1, 1.0)
    assert anim.bones == [] and anim.n_keys == 0
    with pytest.raises(kl.KeyframeError, match="has no key at t = 3"):
        anim.remove_key(1, 3.0)
    with pytest.raises(kl.KeyframeError, match=r"bone 5: expected a bone index in \[0, 2\)"):
        anim.set_key(5, 0.0, [0, 0, 0])
    with pytest.raises(kl.KeyframeError, match=r"expected \(3,\) Euler angles per key"):
        kl.Animation(2, {0: [(0, [1, 2])]})
