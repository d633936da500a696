from functools import lru_cache

import numpy as np


@lru_cache(maxsize=4096)
def _rotation(angles):
    """angles: a hashable tuple (t1, t2, t3) in degrees."""
    c1, c2, c3 = np.cos(np.deg2rad(angles))
    s1, s2, s3 = np.sin(np.deg2rad(angles))
    x1 = np.array([[1, 0, 0], [0, c1, -s1], [0, s1, c1]])
    z2 = np.array([[c2, -s2, 0], [s2, c2, 0], [0, 0, 1]])
    x3 = np.array([[1, 0, 0], [0, c3, -s3], [0, s3, c3]])
    R = x3 @ z2 @ x1
    R.setflags(write=False)  # cached: nobody may change it
    return R


def euler_angles_to_transform(xzx):
    T = np.eye(4)
    T[:3, :3] = _rotation(tuple(float(a) for a in xzx))
    return T


def forward_kinematics(skeleton):
    n = skeleton.n_bones
    parent = tuple(int(p) for p in skeleton.parent)
    locals_ = [skeleton.rest_T[i] @ euler_angles_to_transform(skeleton.xzx[i]) @ np.linalg.inv(skeleton.rest_T[i]) for i in range(n)]

    @lru_cache(maxsize=None)
    def world(i):
        return locals_[i] if parent[i] < 0 else world(parent[i]) @ locals_[i]

    return np.stack([world(i) for i in range(n)])


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    h = np.array([[skeleton.length[i], 0, 0, 1] for i in b], dtype=float).reshape(-1, 4)
    M = T[list(b)] @ skeleton.rest_T[list(b)]
    return np.einsum("kij,kj->ki", M, h)[:, :3].ravel()


def catmull_rom_interpolation(keyframes, t):
    times = tuple(float(k[0]) for k in keyframes)
    V = np.array([k[1] for k in keyframes], float)
    if t <= times[0]:
        return V[0].copy()
    if t >= times[-1]:
        return V[-1].copy()

    @lru_cache(maxsize=None)
    def tangent(k):
        a, b = max(k - 1, 0), min(k + 1, len(times) - 1)
        return (V[b] - V[a]) / (times[b] - times[a])

    k = int(np.digitize(t, times)) - 1
    dt = times[k + 1] - times[k]
    s = (t - times[k]) / dt
    return (2 * s**3 - 3 * s**2 + 1) * V[k] + (s**3 - 2 * s**2 + s) * dt * tangent(k) + (-2 * s**3 + 3 * s**2) * V[k + 1] + (s**3 - s**2) * dt * tangent(k + 1)


def linear_blend_skinning(V, skeleton, T, W):
    mask = skeleton.weight_index >= 0
    weights = W[:, skeleton.weight_index[mask]]  # (nv, bones with weights)
    Vh = np.concatenate([V, np.ones((len(V), 1))], axis=1)
    moved = np.einsum("bij,vj->vbi", T[mask][:, :3, :], Vh)  # (nv, b, 3)
    return np.einsum("vb,vbi->vi", weights, moved)


def copy_skeleton_at(skeleton, A):
    copy = skeleton.copy()
    copy.xzx = np.array(A, dtype=float).reshape(-1, 3)
    return copy


def kinematics_jacobian(skeleton, b):
    a = skeleton.xzx.ravel()
    x = transformed_tips(skeleton, b)
    H = 1e-7
    return np.array([(transformed_tips(copy_skeleton_at(skeleton, a + H * np.eye(a.size)[j]), b) - x) / H for j in range(a.size)]).T


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    lo, hi = skeleton.xzx_min.ravel(), skeleton.xzx_max.ravel()

    def f(a):
        return float(np.sum((transformed_tips(copy_skeleton_at(skeleton, a), b) - xb0) ** 2))

    def grad_f(a):
        s = copy_skeleton_at(skeleton, a)
        return np.dot(kinematics_jacobian(s, b).T, 2 * (transformed_tips(s, b) - xb0))

    return f, grad_f, lambda a: np.fmin(np.fmax(a, lo), hi)


def line_search(f, proj_z, z, dz, max_step):
    base = f(z)
    sigma = max_step
    for _ in range(41):
        if f(proj_z(z + sigma * dz)) < base:
            return sigma
        sigma /= 2
    return 0.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.array(z, dtype=float)
    for _ in range(max_iters):
        dz = -grad_f(z)
        sigma = line_search(f, proj_z, z, dz, 10000.0)
        if sigma == 0:
            break
        z = proj_z(z + sigma * dz)
    return z
