"""Everything vectorised, as the lecture recommended."""

import numpy as np


def euler_angles_to_transform(xzx):
    c = np.cos(np.deg2rad(xzx))
    s = np.sin(np.deg2rad(xzx))
    # closed form of Rx(t3) Rz(t2) Rx(t1)
    R = np.array(
        [
            [c[1], -s[1] * c[0], s[1] * s[0]],
            [c[2] * s[1], c[2] * c[1] * c[0] - s[2] * s[0], -c[2] * c[1] * s[0] - s[2] * c[0]],
            [s[2] * s[1], s[2] * c[1] * c[0] + c[2] * s[0], -s[2] * c[1] * s[0] + c[2] * c[0]],
        ]
    )
    T = np.eye(4)
    T[:3, :3] = R
    return T


def _local_transforms(skeleton):
    E = np.stack([euler_angles_to_transform(a) for a in skeleton.xzx])
    inv = np.linalg.inv(skeleton.rest_T)
    return skeleton.rest_T @ E @ inv


def forward_kinematics(skeleton):
    L = _local_transforms(skeleton)
    T = np.empty_like(L)
    for i in skeleton.order:
        p = skeleton.parent[i]
        T[i] = L[i] if p < 0 else T[p] @ L[i]
    return T


def transformed_tips(skeleton, b):
    b = np.asarray(b, dtype=np.intp)
    T = forward_kinematics(skeleton)[b] @ skeleton.rest_T[b]
    return (T[:, :3, 0] * skeleton.length[b][:, None] + T[:, :3, 3]).ravel()


def catmull_rom_interpolation(keyframes, t):
    t_k = np.fromiter((k[0] for k in keyframes), float)
    v_k = np.vstack([k[1] for k in keyframes]).astype(float)
    if t <= t_k[0]:
        return v_k[0].copy()
    if t >= t_k[-1]:
        return v_k[-1].copy()
    idx_prev = np.r_[0, np.arange(len(t_k) - 2), len(t_k) - 2]
    idx_next = np.r_[1, np.arange(2, len(t_k)), len(t_k) - 1]
    m = (v_k[idx_next] - v_k[idx_prev]) / (t_k[idx_next] - t_k[idx_prev])[:, None]
    k = np.clip(np.searchsorted(t_k, t, side="right") - 1, 0, len(t_k) - 2)
    h = np.diff(t_k)[k]
    s = (t - t_k[k]) / h
    H = np.array([[2, -3, 0, 1], [1, -2, 1, 0], [-2, 3, 0, 0], [1, -1, 0, 0]]) @ np.array([s**3, s**2, s, 1])
    return H[0] * v_k[k] + H[1] * h * m[k] + H[2] * v_k[k + 1] + H[3] * h * m[k + 1]


def linear_blend_skinning(V, skeleton, T, W):
    has = skeleton.weight_index >= 0
    Wb = np.zeros((len(V), skeleton.n_bones))
    Wb[:, has] = W[:, skeleton.weight_index[has]]
    M = np.einsum("vb,bij->vij", Wb, T[:, :3, :])
    return np.einsum("vij,vj->vi", M[:, :, :3], V) + M[:, :, 3]


def copy_skeleton_at(skeleton, A):
    out = skeleton.copy()
    out.xzx = np.asarray(A, float).reshape(out.xzx.shape)
    return out


def kinematics_jacobian(skeleton, b):
    a = skeleton.xzx.ravel()
    h = 1e-7
    x = transformed_tips(skeleton, b)
    cols = [transformed_tips(copy_skeleton_at(skeleton, a + h * e), b) for e in np.eye(a.size)]
    return (np.array(cols) - x).T / h


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    bounds = (skeleton.xzx_min.ravel(), skeleton.xzx_max.ravel())

    def f(a):
        return float(np.linalg.norm(transformed_tips(copy_skeleton_at(skeleton, a), b) - xb0) ** 2)

    def grad_f(a):
        s = copy_skeleton_at(skeleton, a)
        return 2 * kinematics_jacobian(s, b).T @ (transformed_tips(s, b) - xb0)

    return f, grad_f, lambda a: np.clip(a, *bounds)


def line_search(f, proj_z, z, dz, max_step):
    f0 = f(z)
    steps = max_step * 0.5 ** np.arange(41)
    for sigma in steps:
        if f(proj_z(z + sigma * dz)) < f0:
            return float(sigma)
    return 0.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.array(z, dtype=float)
    for _ in range(max_iters):
        dz = -grad_f(z)
        sigma = line_search(f, proj_z, z, dz, 1e4)
        if sigma == 0.0:
            break
        z = proj_z(z + sigma * dz)
    return z
