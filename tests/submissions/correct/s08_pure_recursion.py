import numpy as np
import kinlab as kl


def euler_angles_to_transform(xzx):
    def R(axis, deg):
        r = np.deg2rad(deg)
        c, s = np.cos(r), np.sin(r)
        if axis == "x":
            m = [[1, 0, 0], [0, c, -s], [0, s, c]]
        else:
            m = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        return np.array(m, dtype=float)

    T = np.eye(4)
    T[:3, :3] = R("x", xzx[2]) @ R("z", xzx[1]) @ R("x", xzx[0])
    return T


def bone_transform(skeleton, i):
    """World transform of bone i, straight from the definition (recursion, no memo)."""
    if i < 0:
        return np.eye(4)
    rest = skeleton.rest_T[i]
    return bone_transform(skeleton, skeleton.parent[i]) @ rest @ euler_angles_to_transform(skeleton.xzx[i]) @ np.linalg.inv(rest)


def forward_kinematics(skeleton):
    return np.array([bone_transform(skeleton, i) for i in range(skeleton.n_bones)])


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    return np.concatenate([(T[i] @ skeleton.rest_T[i] @ np.array([skeleton.length[i], 0, 0, 1]))[:3] for i in b])


def catmull_rom_interpolation(keyframes, t):
    def find(lo, hi):  # binary search, recursive
        if hi - lo <= 1:
            return lo
        mid = (lo + hi) // 2
        return find(mid, hi) if keyframes[mid][0] <= t else find(lo, mid)

    first, last = keyframes[0], keyframes[-1]
    if t <= first[0]:
        return np.array(first[1], dtype=float)
    if t >= last[0]:
        return np.array(last[1], dtype=float)
    k = find(0, len(keyframes) - 1)
    n = len(keyframes)
    ta = [kf[0] for kf in keyframes]
    va = [np.asarray(kf[1], float) for kf in keyframes]

    def tangent(j):
        i0, i1 = (j, j + 1) if j == 0 else (j - 1, j) if j == n - 1 else (j - 1, j + 1)
        return (va[i1] - va[i0]) / (ta[i1] - ta[i0])

    dt = ta[k + 1] - ta[k]
    s = (t - ta[k]) / dt
    s2, s3 = s * s, s * s * s
    return (2 * s3 - 3 * s2 + 1) * va[k] + (s3 - 2 * s2 + s) * dt * tangent(k) + (3 * s2 - 2 * s3) * va[k + 1] + (s3 - s2) * dt * tangent(k + 1)


def linear_blend_skinning(V, skeleton, T, W):
    V4 = np.append(V, np.ones((V.shape[0], 1)), axis=1)
    total = 0
    for i, col in enumerate(skeleton.weight_index):
        if col >= 0:
            total = total + W[:, col : col + 1] * np.einsum("ij,vj->vi", T[i], V4)
    return np.asarray(total)[:, :3] if not np.isscalar(total) else np.zeros((len(V), 3))


def copy_skeleton_at(skeleton, A):
    s = skeleton.copy()
    s.xzx = np.array(A, dtype=float).reshape((skeleton.n_bones, 3))
    return s


def kinematics_jacobian(skeleton, b):
    a = skeleton.xzx.reshape(-1)
    x = transformed_tips(skeleton, b)

    def column(j):
        a2 = np.array(a)
        a2[j] += 1e-7
        return (transformed_tips(copy_skeleton_at(skeleton, a2), b) - x) / 1e-7

    return np.stack([column(j) for j in range(len(a))], axis=1)


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    lo, hi = skeleton.xzx_min.reshape(-1), skeleton.xzx_max.reshape(-1)

    def residual(a):
        return transformed_tips(copy_skeleton_at(skeleton, a), b) - xb0

    def f(a):
        r = residual(a)
        return float(r.dot(r))

    def grad_f(a):
        return kinematics_jacobian(copy_skeleton_at(skeleton, a), b).T.dot(2 * residual(a))

    def proj_z(a):
        return np.maximum(np.minimum(a, hi), lo)

    return f, grad_f, proj_z


def line_search(f, proj_z, z, dz, max_step):
    f0 = f(z)

    def attempt(sigma, left):
        if left < 0:
            return 0.0
        if f(proj_z(z + sigma * dz)) < f0:
            return sigma
        return attempt(sigma / 2, left - 1)

    return attempt(max_step, 40)


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    def descend(z, left):
        if left == 0:
            return z
        dz = -grad_f(z)
        s = line_search(f, proj_z, z, dz, 10000.0)
        return z if s == 0 else descend(proj_z(z + s * dz), left - 1)

    return descend(np.asarray(z, dtype=float), max_iters)
