"""A rig whose root also moves: per-frame root translation on top of the keyframed angles.

The course's skeletons only rotate (every bone about its rest tail), so motion capture's root
translation travels beside the animation: ``root_translation[f]`` is applied above every root at
``frame_times[f]`` (linearly interpolated between frames, held outside them), i.e.
``T(t) = Trans(root_translation(t)) · forward_kinematics(skeleton, animation.sample(t))``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_array
from ..errors import KinlabValueError
from ..kinematics import forward_kinematics
from ..rig import Rig

__all__ = ["MocapRig", "posed_transforms", "root_transforms"]


@dataclass(repr=False)
class MocapRig(Rig):
    """A :class:`~kinlab.Rig` with root motion, as read from a motion-capture file.

    frame_times       (F,) seconds of the frames (the animation has a key at each)
    root_translation  (F, 3) translation applied above every root bone at each frame
    joints            {joint name: (bone, along)}: the joint sits at ``along`` (0 tail, 1 tip) of
                      ``bone``; motion-capture files name joints, the course's rigs name bones
    """

    frame_times: np.ndarray = field(default_factory=lambda: np.zeros(1))
    root_translation: np.ndarray = field(default_factory=lambda: np.zeros((1, 3)))
    joints: dict[str, tuple[int, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        super().__post_init__()
        self.frame_times = as_array(self.frame_times, "frame_times", (None,))
        f = len(self.frame_times)
        if f == 0 or (np.diff(self.frame_times) <= 0).any():
            raise KinlabValueError("frame_times: expected at least one time, strictly increasing")
        self.root_translation = as_array(self.root_translation, "root_translation", (f, 3))
        n = self.skeleton.n_bones
        for name, (bone, _) in self.joints.items():
            if not 0 <= bone < n:
                raise KinlabValueError(f"joints[{name!r}]: bone {bone} is out of range; expected an index in [0, {n})")

    @property
    def frame_time(self) -> float:
        """Seconds between frames (the first interval; 0 for a single frame)."""
        return float(np.diff(self.frame_times[:2])[0]) if len(self.frame_times) > 1 else 0.0

    def joint_positions(self, t: ArrayLike | None = None) -> np.ndarray:
        """Posed joint positions ``(m, J, 3)`` at times ``t`` (default every frame), ``joints`` order."""
        t = self.frame_times if t is None else np.atleast_1d(as_array(t, "t", ("...",)))
        T = posed_transforms(self, t)
        bones = np.array([b for b, _ in self.joints.values()], dtype=np.int64)
        along = np.array([a for _, a in self.joints.values()])
        M = T[:, bones] @ self.skeleton.rest_T[bones]
        return M[..., :3, 0] * (along * self.skeleton.length[bones])[:, None] + M[..., :3, 3]

    def __repr__(self) -> str:
        return (
            f"MocapRig({self.name!r}: {self.skeleton.n_bones} bones, {len(self.joints)} joints, "
            f"{len(self.frame_times)} frames at {1 / self.frame_time if self.frame_time else 0:g} fps)"
        )


def root_transforms(rig: Rig, t: ArrayLike) -> np.ndarray:
    """World transforms ``(m, 4, 4)`` above the roots at times ``t`` (m,): the root motion of a
    :class:`MocapRig` (linear between frames, held outside), the identity for other rigs."""
    t = np.atleast_1d(as_array(t, "t", ("...",)))
    out = np.broadcast_to(np.eye(4), (len(t), 4, 4)).copy()
    if isinstance(rig, MocapRig):
        for c in range(3):
            out[:, c, 3] = np.interp(t, rig.frame_times, rig.root_translation[:, c])
    return out


def posed_transforms(rig: Rig, t: ArrayLike) -> np.ndarray:
    """Posed bone transforms ``(m, n, 4, 4)`` of ``rig``'s animation at times ``t`` (m,) seconds,
    root motion included."""
    t = np.atleast_1d(as_array(t, "t", ("...",)))
    T = forward_kinematics(rig.skeleton, rig.animation.sample(t))
    return root_transforms(rig, t)[:, None] @ T
