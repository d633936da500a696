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
