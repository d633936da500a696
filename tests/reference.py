"""Plain, loop-based reference implementations, written independently of kinlab's vectorised code."""

from __future__ import annotations

import numpy as np


def rx(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rz(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def euler(xzx) -> np.ndarray:
    return rx(xzx[2]) @ rz(xzx[1]) @ rx(xzx[0])


def recursive_fk(parent, rest_T, xzx) -> np.ndarray:
    """T[i] = T[parent] · rest · R · rest^-1, by recursion with memoisation."""
    n = len(parent)
    T = [None] * n

    def get(i):
        if T[i] is None:
            up = np.eye(4) if parent[i] < 0 else get(parent[i])
            T[i] = up @ rest_T[i] @ euler(xzx[i]) @ np.linalg.inv(rest_T[i])
        return T[i]

    return np.array([get(i) for i in range(n)])


def lbs_loop(V, weight_index, T, W) -> np.ndarray:
    """Linear blend skinning with a Python loop over bones."""
    out = np.zeros_like(V)
    Vh = np.column_stack([V, np.ones(len(V))])
    for i, col in enumerate(weight_index):
        if col >= 0:
            out += W[:, col : col + 1] * (Vh @ T[i].T)[:, :3]
    return out
