"""Hypothesis strategies for random skeletons and poses."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

import kinlab as kl


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return kl.rotations.quaternion_to_rotation(q)


@st.composite
def random_tree(draw, max_bones: int = 12, shuffle: bool = True) -> kl.Skeleton:
    """A random tree whose child tails sit on their parent tips, in a random bone order."""
    n = draw(st.integers(1, max_bones))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    parent = np.array([-1] + [int(rng.integers(0, i)) for i in range(1, n)])
    length = rng.uniform(0.1, 2.0, n)
    rest = np.zeros((n, 4, 4))
    for i in range(n):
        R = random_rotation(rng)
        tail = (
            rng.normal(size=3)
            if parent[i] < 0
            else rest[parent[i], :3, :3] @ [length[parent[i]], 0, 0] + rest[parent[i], :3, 3]
        )
        rest[i, :3, :3] = R
        rest[i, :3, 3] = tail
        rest[i, 3, 3] = 1
    if shuffle:  # parents need not precede children
        perm = rng.permutation(n)
        inv = np.argsort(perm)
        parent = np.where(parent[perm] >= 0, inv[np.maximum(parent[perm], 0)], -1)
        rest, length = rest[perm], length[perm]
    lo = rng.uniform(-180, 0, (n, 3))
    hi = lo + rng.uniform(0, 270, (n, 3))
    return kl.Skeleton(parent, rest, length, xzx_min=lo, xzx_max=hi)


@st.composite
def posed_tree(draw, max_bones: int = 12) -> kl.Skeleton:
    skel = draw(random_tree(max_bones))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    return skel.at(rng.uniform(-180, 180, (skel.n_bones, 3)))


# Joint kinds of the course rigs, per bone (xzx columns: twist θ1, bend θ2, twist θ3), as
# (probability, kind): hinges that only bend, turntables that only twist, ball joints, pinned bones.
_JOINT_KINDS = ((0.5, "hinge"), (0.15, "twist"), (0.25, "ball"), (0.1, "pinned"))


def limbed_tree(rng: np.random.Generator, n_bones: int = 20, n_limbs: int = 5) -> tuple[kl.Skeleton, np.ndarray]:
    """A character-like tree with joint limits like the course rigs, and its ``n_limbs`` effectors.

    A spine (its last bone is one effector) carries ``n_limbs - 1`` limbs, chains that hang off
    random spine bones; every limb ends in an effector.  Bones turn gently (up to 60°) from their
    parent's direction and are 0.3-1 long.  Limits per bone: a hinge bends (θ2) in a random range
    within [-230°, 150°] (often lopsided, like the lamp's), a turntable twists (θ1) within ±45-180°,
    a ball joint does both and twists θ3 as well; the pinned bones (root included, usually) don't move;
    the last bone of some limbs twists freely (infinite θ3 limits, like the robot arm's hand).
    returns  the skeleton (bones parents first), the effectors (n_limbs,) leaf bones
    """
    spine = int(rng.integers(2, max(3, n_bones - 2 * (n_limbs - 1)) // 2 + 1))
    rest_of = n_bones - spine
    cuts = np.sort(rng.choice(np.arange(1, rest_of), n_limbs - 2, replace=False))
    limb_sizes = np.diff(np.concatenate([[0], cuts, [rest_of]]))
    parent = list(range(-1, spine - 1))
    effectors = [spine - 1]
    for size in limb_sizes:
        first = len(parent)
        parent += [int(rng.integers(0, spine - 1))] + list(range(first, first + size - 1))
        effectors.append(len(parent) - 1)
    parent = np.array(parent)
    length = rng.uniform(0.3, 1.0, n_bones)
    rest = np.tile(np.eye(4), (n_bones, 1, 1))
    rest[0, :3, :3] = random_rotation(rng)
    for i in range(1, n_bones):
        turn = kl.rotations.euler_angles_to_rotation(rng.uniform([-180, -60, -180], [180, 60, 180]))
        up = rest[parent[i]]
        rest[i, :3, :3] = up[:3, :3] @ turn  # the x-axis turns by the middle angle
        rest[i, :3, 3] = up[:3, :3] @ [length[parent[i]], 0, 0] + up[:3, 3]
    lo, hi = np.zeros((n_bones, 3)), np.zeros((n_bones, 3))
    kinds = rng.choice([k for _, k in _JOINT_KINDS], n_bones, p=[p for p, _ in _JOINT_KINDS])
    kinds[0] = "pinned" if rng.random() < 0.7 else kinds[0]
    for i, kind in enumerate(kinds):
        if kind in ("hinge", "ball"):
            lo[i, 1] = rng.uniform(-230, -20)
            hi[i, 1] = rng.uniform(max(lo[i, 1] + 60, 20), 150)
        if kind in ("twist", "ball"):
            hi[i, 0] = rng.uniform(45, 180)
        if kind == "ball":
            hi[i, 2] = rng.uniform(20, 90)
    lo[:, [0, 2]] = -hi[:, [0, 2]]  # twists are symmetric
    for e in effectors[1:]:
        if rng.random() < 0.3:
            lo[e, 2], hi[e, 2] = -np.inf, np.inf
    return kl.Skeleton(parent, rest, length, xzx_min=lo, xzx_max=hi), np.array(effectors)


@st.composite
def limbed_trees(draw, min_bones: int = 15, max_bones: int = 25) -> tuple[kl.Skeleton, np.ndarray]:
    """:func:`limbed_tree` with five effectors: (skeleton, effectors (5,))."""
    n = draw(st.integers(min_bones, max_bones))
    return limbed_tree(np.random.default_rng(draw(st.integers(0, 2**32 - 1))), n)
