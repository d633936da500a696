import bisect
import functools

import numpy as np


def _Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0], [0, 0, 1]])


def euler_angles_to_transform(xzx):
    a = np.radians(np.asarray(xzx, dtype=float))
    M = np.zeros((4, 4))
    M[:3, :3] = _Rx(a[2]) @ _Rz(a[1]) @ _Rx(a[0])
    M[3, 3] = 1.0
    return M


def forward_kinematics(skeleton):
    @functools.lru_cache(maxsize=None)
    def T(i):
        p = int(skeleton.parent[i])
        local = skeleton.rest_T[i] @ euler_angles_to_transform(skeleton.xzx[i]) @ np.linalg.inv(skeleton.rest_T[i])
        return local if p == -1 else T(p) @ local

    return np.array([T(i) for i in range(skeleton.parent.shape[0])])


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    pts = [(T[i] @ skeleton.rest_T[i])[:3, :] @ np.array([skeleton.length[i], 0.0, 0.0, 1.0]) for i in b]
    return np.array(pts).ravel() if len(pts) else np.zeros(0)


def catmull_rom_interpolation(keyframes, t):
    times = [float(k[0]) for k in keyframes]
    vals = [np.asarray(k[1], dtype=float) for k in keyframes]
    if t <= times[0] or len(times) == 1:
        return vals[0].copy()
    if t >= times[-1]:
        return vals[-1].copy()
    i = bisect.bisect_right(times, t) - 1

    def m(k):
        lo, hi = max(k - 1, 0), min(k + 1, len(times) - 1)
        return (vals[hi] - vals[lo]) / (times[hi] - times[lo])

    h = times[i + 1] - times[i]
    u = (t - times[i]) / h
    return (
        (1 + 2 * u) * (1 - u) ** 2 * vals[i]
        + u * (1 - u) ** 2 * h * m(i)
        + u**2 * (3 - 2 * u) * vals[i + 1]
        + u**2 * (u - 1) * h * m(i + 1)
    )


def linear_blend_skinning(V, skeleton, T, W):
    n_w = W.shape[1]
    # transforms per weight column (bones without weights contribute nothing)
    M = np.zeros((n_w, 4, 4))
    for bone, col in enumerate(skeleton.weight_index):
        if col >= 0:
            M[col] += T[bone]
    blended = np.einsum("vc,cij->vij", W, M)
    Vh = np.concatenate([V, np.ones((V.shape[0], 1))], axis=1)
    return np.einsum("vij,vj->vi", blended, Vh)[:, :3]


def copy_skeleton_at(skeleton, A):
    new = skeleton.copy()
    new.xzx = np.asarray(A, dtype=float).reshape(skeleton.n_bones, 3)
    return new


def kinematics_jacobian(skeleton, b):
    flat = skeleton.xzx.flatten()
    f0 = transformed_tips(skeleton, b)
    delta = 1e-7
    return np.column_stack(
        [(transformed_tips(copy_skeleton_at(skeleton, flat + delta * e), b) - f0) / delta for e in np.eye(flat.size)]
    )


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    lo = skeleton.xzx_min.flatten()
    hi = skeleton.xzx_max.flatten()
    f = lambda a: float(np.sum((transformed_tips(copy_skeleton_at(skeleton, a), b) - xb0) ** 2))

    def grad_f(a):
        posed = copy_skeleton_at(skeleton, a)
        return 2 * (transformed_tips(posed, b) - xb0) @ kinematics_jacobian(posed, b)

    proj_z = lambda a: np.clip(a, lo, hi)
    return f, grad_f, proj_z


def line_search(f, proj_z, z, dz, max_step):
    target = f(z)
    sigma = float(max_step)
    for _ in range(41):
        if f(proj_z(z + sigma * dz)) < target:
            return sigma
        sigma *= 0.5
    return 0.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    current = np.array(z, float)
    it = 0
    while it < max_iters:
        dz = -grad_f(current)
        s = line_search(f, proj_z, current, dz, 10000)
        if not s:
            break
        current = proj_z(current + s * dz)
        it += 1
    return current
