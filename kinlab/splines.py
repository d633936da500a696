"""Keyframe interpolation: linear, Catmull-Rom and Kochanek-Bartels (TCB) cubic Hermite splines,
and easing curves.

A track is a sequence of ``(t_k, value_k)`` pairs sorted by time; values are 3-vectors of Euler
angles or any arrays of one shape.  For ``t`` in ``[t_k, t_k+1]``, ``s = (t - t_k) / Δ`` and

    c(s) = (2s³-3s²+1) θ_k + (s³-2s²+s) Δ m_k + (-2s³+3s²) θ_k+1 + (s³-s²) Δ m_k+1

with tangents ``m`` per unit time.  Outside the key range the first/last value is held.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_array
from .errors import KeyframeError

__all__ = [
    "Keyframes",
    "as_keyframes",
    "catmull_rom_interpolation",
    "catmull_rom_tangents",
    "ease_in",
    "ease_in_out",
    "ease_out",
    "hermite_interpolation",
    "linear_interpolation",
    "smoothstep",
    "tcb_interpolation",
    "tcb_tangents",
]

Keyframes = Sequence[tuple[float, ArrayLike]]


def as_keyframes(keyframes: Keyframes, name: str = "keyframes") -> tuple[np.ndarray, np.ndarray]:
    """Validated key times ``(K,)`` and values ``(K, ...)`` of a track.

    Accepts a sequence of ``(t_k, value_k)`` pairs, or a ``(times, values)`` tuple of numpy arrays.
    """
    if isinstance(keyframes, tuple) and len(keyframes) == 2 and isinstance(keyframes[0], np.ndarray):
        times, values = keyframes
    else:
        try:
            pairs = list(keyframes)
        except TypeError:
            raise KeyframeError(
                f"{name}: expected a sequence of (t, value) pairs, got {type(keyframes).__name__}"
            ) from None
        for k, pair in enumerate(pairs):
            if not isinstance(pair, Sequence) or len(pair) != 2:
                raise KeyframeError(f"{name}[{k}]: expected a (t, value) pair, got {pair!r}")
        times = [p[0] for p in pairs]
        try:
            values = np.array([np.asarray(p[1], dtype=float) for p in pairs])
        except (ValueError, TypeError):
            shapes = sorted({np.shape(p[1]) for p in pairs})
            raise KeyframeError(f"{name}: every value must have one shape; found shapes {shapes}") from None
    times = as_array(times, f"{name} times", (None,))
    if times.shape[0] == 0:
        raise KeyframeError(f"{name}: the track is empty; expected at least one (t, value) key")
    values = as_array(values, f"{name} values", (times.shape[0], "..."))
    if values.shape[0] != times.shape[0]:
        raise KeyframeError(f"{name}: {times.shape[0]} times but {values.shape[0]} values")
    dt = np.diff(times)
    if (dt <= 0).any():
        k = int(np.argmax(dt <= 0))
        what = "duplicate" if dt[k] == 0 else "unsorted"
        raise KeyframeError(
            f"{name}: {what} key times t[{k}] = {times[k]:g}, t[{k + 1}] = {times[k + 1]:g}; "
            "expected strictly increasing times"
        )
    return times, values


def _segments(times: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segment index ``k`` and local parameter ``s`` in [0, 1] for each t (clamped to the keys)."""
    tc = np.clip(t, times[0], times[-1])
    k = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, max(len(times) - 2, 0))
    if len(times) == 1:
        return k, np.zeros_like(tc)
    s = (tc - times[k]) / (times[k + 1] - times[k])
    return k, s


def _query(t: ArrayLike) -> np.ndarray:
    return as_array(t, "t", ("...",))


def _shaped(out: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    return out.reshape(t.shape + values.shape[1:])


def linear_interpolation(keyframes: Keyframes, t: ArrayLike) -> np.ndarray:
    """Piecewise-linear interpolation of a track.

    keyframes  sequence of (t_k, value_k), sorted by time
    t          scalar or (m,) query times
    returns    value shape, or (m, *value shape)
    """
    times, values = as_keyframes(keyframes)
    t = _query(t)
    k, s = _segments(times, t.ravel())
    flat = values.reshape(len(times), -1)
    if len(times) == 1:
        return _shaped(flat[k], t, values)
    out = (1 - s)[:, None] * flat[k] + s[:, None] * flat[k + 1]
    return _shaped(out, t, values)


def catmull_rom_tangents(times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Catmull-Rom tangents per unit time: ``(θ_k+1 - θ_k-1) / (t_k+1 - t_k-1)``, one-sided at the ends.

    times (K,), values (K, d); returns (K, d)
    """
    m = np.zeros_like(values)
    if len(times) < 2:
        return m
    m[1:-1] = (values[2:] - values[:-2]) / (times[2:] - times[:-2])[:, None]
    m[0] = (values[1] - values[0]) / (times[1] - times[0])
    m[-1] = (values[-1] - values[-2]) / (times[-1] - times[-2])
    return m


def tcb_tangents(
    times: np.ndarray, values: np.ndarray, tension: ArrayLike = 0.0, continuity: ArrayLike = 0.0, bias: ArrayLike = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Kochanek-Bartels incoming and outgoing tangents per unit time, ``(K, d)`` each.

    tension, continuity, bias: scalars or (K,) per key.  With velocities ``v- = (θ_k - θ_k-1)/Δ-``
    and ``v+ = (θ_k+1 - θ_k)/Δ+``, the outgoing tangent is
    ``[(1-T)(1+C)(1+B) Δ- v- + (1-T)(1-C)(1-B) Δ+ v+] / (Δ- + Δ+)`` and the incoming one swaps
    ``(1+C)`` and ``(1-C)``; the time weights make T = C = B = 0 exactly Catmull-Rom on uneven keys.
    At the first and last key both are ``(1-T)`` times the one-sided velocity.
    """
    K = len(times)
    T, C, B = (
        np.broadcast_to(as_array(x, name, ("...",)), (K,))
        for x, name in [(tension, "tension"), (continuity, "continuity"), (bias, "bias")]
    )
    if K < 2:
        z = np.zeros_like(values)
        return z, z
    vel = np.diff(values, axis=0) / np.diff(times)[:, None]  # (K-1, d)
    m_in = np.empty_like(values)
    m_out = np.empty_like(values)
    m_in[0] = m_out[0] = (1 - T[0]) * vel[0]
    m_in[-1] = m_out[-1] = (1 - T[-1]) * vel[-1]
    if K > 2:
        dm = (times[1:-1] - times[:-2])[:, None]
        dp = (times[2:] - times[1:-1])[:, None]
        vm, vp = vel[:-1], vel[1:]
        t, c, b = T[1:-1, None], C[1:-1, None], B[1:-1, None]
        den = dm + dp
        m_out[1:-1] = ((1 - t) * (1 + c) * (1 + b) * dm * vm + (1 - t) * (1 - c) * (1 - b) * dp * vp) / den
        m_in[1:-1] = ((1 - t) * (1 - c) * (1 + b) * dm * vm + (1 - t) * (1 + c) * (1 - b) * dp * vp) / den
    return m_in, m_out


def hermite_interpolation(
    times: np.ndarray, values: np.ndarray, m_out: np.ndarray, m_in: np.ndarray, t: ArrayLike
) -> np.ndarray:
    """Cubic Hermite spline through ``values`` with per-unit-time tangents.

    times (K,), values (K, ...), m_out/m_in (K, d) tangents leaving/entering each key, t scalar or (m,)
    returns value shape, or (m, *value shape)
    """
    t = _query(t)
    flat = values.reshape(len(times), -1)
    k, s = _segments(times, t.ravel())
    if len(times) == 1:
        return _shaped(flat[k], t, values)
    delta = (times[k + 1] - times[k])[:, None]
    s = s[:, None]
    s2, s3 = s * s, s * s * s
    out = (
        (2 * s3 - 3 * s2 + 1) * flat[k]
        + (s3 - 2 * s2 + s) * delta * m_out[k]
        + (-2 * s3 + 3 * s2) * flat[k + 1]
        + (s3 - s2) * delta * m_in[k + 1]
    )
    return _shaped(out, t, values)


def catmull_rom_interpolation(keyframes: Keyframes, t: ArrayLike) -> np.ndarray:
    """Catmull-Rom interpolation of a track (tangents ``(θ_k+1 − θ_k−1) / (t_k+1 − t_k−1)``, held outside).

    keyframes  sequence of (t_k, value_k), sorted by time
    t          scalar or (m,) query times
    returns    value shape (e.g. (3,)), or (m, *value shape)
    """
    times, values = as_keyframes(keyframes)
    flat = values.reshape(len(times), -1)
    m = catmull_rom_tangents(times, flat)
    return hermite_interpolation(times, values, m, m, t)


def tcb_interpolation(
    keyframes: Keyframes, t: ArrayLike, tension: ArrayLike = 0.0, continuity: ArrayLike = 0.0, bias: ArrayLike = 0.0
) -> np.ndarray:
    """Kochanek-Bartels (TCB) interpolation; ``tension = continuity = bias = 0`` is Catmull-Rom.

    tension     > 0 tightens (slower through keys), < 0 loosens
    continuity  != 0 makes a corner at the keys
    bias        > 0 overshoots after the key, < 0 anticipates before it
    Each is a scalar or (K,) per key.  Other arguments and the result as
    :func:`catmull_rom_interpolation`.
    """
    times, values = as_keyframes(keyframes)
    flat = values.reshape(len(times), -1)
    m_in, m_out = tcb_tangents(times, flat, tension, continuity, bias)
    return hermite_interpolation(times, values, m_out, m_in, t)


def smoothstep(s: ArrayLike) -> np.ndarray:
    """Cubic ease-in-out ``3s² - 2s³`` on [0, 1] (clamped outside): zero slope at both ends."""
    s = np.clip(as_array(s, "s", ("...",)), 0.0, 1.0)
    return s * s * (3 - 2 * s)


def ease_in(s: ArrayLike, power: float = 2.0) -> np.ndarray:
    """Slow start ``s**power`` on [0, 1] (clamped outside)."""
    return np.clip(as_array(s, "s", ("...",)), 0.0, 1.0) ** power


def ease_out(s: ArrayLike, power: float = 2.0) -> np.ndarray:
    """Slow finish ``1 - (1 - s)**power`` on [0, 1] (clamped outside)."""
    return 1.0 - (1.0 - np.clip(as_array(s, "s", ("...",)), 0.0, 1.0)) ** power


def ease_in_out(s: ArrayLike, power: float = 2.0) -> np.ndarray:
    """Slow start and finish: ``ease_in`` on the first half, ``ease_out`` on the second."""
    s = np.clip(as_array(s, "s", ("...",)), 0.0, 1.0)
    return np.where(s < 0.5, 0.5 * (2 * s) ** power, 1.0 - 0.5 * (2 - 2 * s) ** power)
