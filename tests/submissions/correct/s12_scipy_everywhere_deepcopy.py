from copy import deepcopy

import numpy as np
from scipy.spatial.transform import Rotation as R


def euler_angles_to_transform(xzx):
    # intrinsic XZX with the angles in reverse order is the same as extrinsic xzx
    rot = R.from_euler("XZX", [xzx[2], xzx[1], xzx[0]], degrees=True)
    T = np.eye(4)
    T[:3, :3] = rot.as_matrix()
    return T


def forward_kinematics(skeleton):
    n = len(skeleton.parent)
    out = np.zeros((n, 4, 4))
    for i in skeleton.order:
        rest = skeleton.rest_T[i]
        rel = rest @ euler_angles_to_transform(skeleton.xzx[i]) @ np.linalg.solve(rest, np.eye(4))
        p = skeleton.parent[i]
        out[i] = rel if p < 0 else out[p] @ rel
    return out


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    P = [T[i] @ skeleton.rest_T[i] @ np.r_[skeleton.length[i], 0.0, 0.0, 1.0] for i in b]
    return np.asarray(P)[:, :3].flatten()


def catmull_rom_interpolation(keyframes, t):
    times = np.asarray([k[0] for k in keyframes], float)
    vals = np.asarray([k[1] for k in keyframes], float)
    if t <= times[0]:
        return vals[0].copy()
    if t >= times[-1]:
        return vals[-1].copy()
    n = len(times)
    tang = np.zeros_like(vals)
    for k in range(n):
        p, q = (k, k + 1) if k == 0 else ((k - 1, k) if k == n - 1 else (k - 1, k + 1))
        tang[k] = (vals[q] - vals[p]) / (times[q] - times[p])
    k = int(np.searchsorted(times, t, side="right")) - 1
    t0, t1 = times[k], times[k + 1]
    s = (t - t0) / (t1 - t0)
    a = np.array([[2, -2, 1, 1], [-3, 3, -2, -1], [0, 0, 1, 0], [1, 0, 0, 0]], dtype=float)  # Hermite matrix
    G = np.stack([vals[k], vals[k + 1], (t1 - t0) * tang[k], (t1 - t0) * tang[k + 1]])
    return np.array([s**3, s**2, s, 1.0]) @ a @ G


def linear_blend_skinning(V, skeleton, T, W):
    X = np.zeros((V.shape[0], 3))
    for i, col in enumerate(skeleton.weight_index):
        if col < 0:
            continue
        rot = R.from_matrix(T[i][:3, :3])
        X += W[:, col : col + 1] * (rot.apply(V) + T[i][:3, 3])
    return X


def copy_skeleton_at(skeleton, A):
    s = deepcopy(skeleton)
    s.xzx = np.asarray(A, dtype=float).reshape(-1, 3)
    return s


def kinematics_jacobian(skeleton, b):
    a0 = skeleton.xzx.flatten()
    base = transformed_tips(skeleton, b)
    J = np.zeros((base.size, a0.size))
    for j in range(a0.size):
        a = a0.copy()
        a[j] += 1e-7
        J[:, j] = (transformed_tips(copy_skeleton_at(skeleton, a), b) - base) / 1e-7
    return J


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    zmin, zmax = skeleton.xzx_min.flatten(), skeleton.xzx_max.flatten()

    def f(a):
        return float(((transformed_tips(copy_skeleton_at(skeleton, a), b) - xb0) ** 2).sum())

    def grad_f(a):
        s = copy_skeleton_at(skeleton, a)
        return (2 * (transformed_tips(s, b) - xb0)) @ kinematics_jacobian(s, b)

    def proj_z(a):
        return np.clip(a, zmin, zmax)

    return f, grad_f, proj_z


def line_search(f, proj_z, z, dz, max_step):
    reference = f(z)
    sigma = max_step
    while sigma > max_step / 2**40.5:
        if f(proj_z(z + sigma * dz)) < reference:
            return sigma
        sigma /= 2.0
    return 0.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.asarray(z, dtype=float)
    for k in range(max_iters):
        g = grad_f(z)
        sigma = line_search(f, proj_z, z, -g, 10000.0)
        if sigma == 0.0:
            break
        z = proj_z(z - sigma * g)
    return z
