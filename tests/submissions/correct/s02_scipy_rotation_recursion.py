"""Kinematics assignment.  Rotations with scipy, FK by recursion with a dict as memo."""

import numpy as np
from scipy.spatial.transform import Rotation

import kinlab as kl


def euler_angles_to_transform(xzx):
    # extrinsic x, then z, then x  ==  Rx(t3) Rz(t2) Rx(t1)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xzx", xzx, degrees=True).as_matrix()
    return T


def forward_kinematics(skeleton):
    memo = {}

    def world(i):
        if i in memo:
            return memo[i]
        p = skeleton.parent[i]
        above = np.eye(4) if p < 0 else world(p)
        R = skeleton.rest_T[i]
        memo[i] = above @ R @ euler_angles_to_transform(skeleton.xzx[i]) @ np.linalg.inv(R)
        return memo[i]

    return np.stack([world(i) for i in range(len(skeleton.parent))])


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    b = np.asarray(b, dtype=int)
    local = np.zeros((len(b), 4))
    local[:, 0] = skeleton.length[b]
    local[:, 3] = 1
    world = np.einsum("kij,kjl,kl->ki", T[b], skeleton.rest_T[b], local)
    return world[:, :3].reshape(-1)


def catmull_rom_interpolation(keyframes, t):
    ts = np.array([k[0] for k in keyframes], dtype=float)
    vs = np.array([np.asarray(k[1], dtype=float) for k in keyframes])
    if t <= ts[0]:
        return vs[0]
    if t >= ts[-1]:
        return vs[-1]
    tangents = np.empty_like(vs)
    tangents[0] = (vs[1] - vs[0]) / (ts[1] - ts[0])
    tangents[-1] = (vs[-1] - vs[-2]) / (ts[-1] - ts[-2])
    for k in range(1, len(ts) - 1):
        tangents[k] = (vs[k + 1] - vs[k - 1]) / (ts[k + 1] - ts[k - 1])
    k = np.searchsorted(ts, t, side="right") - 1
    dt = ts[k + 1] - ts[k]
    s = (t - ts[k]) / dt
    basis = np.array([2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2])
    return basis @ np.array([vs[k], dt * tangents[k], vs[k + 1], dt * tangents[k + 1]])


def linear_blend_skinning(V, skeleton, T, W):
    bones = np.flatnonzero(skeleton.weight_index >= 0)
    Vh = np.hstack([V, np.ones((len(V), 1))])
    per_bone = np.einsum("bij,vj->bvi", T[bones], Vh)[..., :3]  # (bones, nv, 3)
    weights = W[:, skeleton.weight_index[bones]].T  # (bones, nv)
    return np.sum(weights[..., None] * per_bone, axis=0)


def copy_skeleton_at(skeleton, A):
    return kl.Skeleton(
        parent=skeleton.parent,
        rest_T=skeleton.rest_T,
        length=skeleton.length,
        weight_index=skeleton.weight_index,
        xzx=np.reshape(A, (-1, 3)),
        xzx_min=skeleton.xzx_min,
        xzx_max=skeleton.xzx_max,
        names=list(skeleton.names),
    )


def kinematics_jacobian(skeleton, b):
    a = skeleton.xzx.reshape(-1)
    base = transformed_tips(skeleton, b)
    J = np.zeros((base.size, a.size))
    eps = 1e-7
    for j in range(a.size):
        a2 = a.copy()
        a2[j] += eps
        J[:, j] = (transformed_tips(copy_skeleton_at(skeleton, a2), b) - base) / eps
    return J


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    def f(a):
        r = transformed_tips(copy_skeleton_at(skeleton, a), b) - xb0
        return float(np.dot(r, r))

    def grad_f(a):
        s = copy_skeleton_at(skeleton, a)
        return kinematics_jacobian(s, b).T @ (2.0 * (transformed_tips(s, b) - xb0))

    def proj_z(a):
        return np.minimum(np.maximum(a, skeleton.xzx_min.reshape(-1)), skeleton.xzx_max.reshape(-1))

    return f, grad_f, proj_z


def line_search(f, proj_z, z, dz, max_step):
    start = f(z)
    for k in range(41):
        sigma = max_step / 2**k
        if f(proj_z(z + sigma * dz)) < start:
            return sigma
    return 0.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.asarray(z, dtype=float).copy()
    for _ in range(max_iters):
        g = grad_f(z)
        sigma = line_search(f, proj_z, z, -g, 10000.0)
        if sigma == 0.0:
            return z
        z = proj_z(z - sigma * g)
    return z
