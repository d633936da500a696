from functools import partial, reduce

import numpy as np


def _axis_rotation(axis, degrees):
    r = np.radians(degrees)
    c, s = np.cos(r), np.sin(r)
    M = np.eye(4)
    i, j = {"x": (1, 2), "z": (0, 1)}[axis]
    M[i, i], M[i, j], M[j, i], M[j, j] = c, -s, s, c
    return M


rx = partial(_axis_rotation, "x")
rz = partial(_axis_rotation, "z")


def euler_angles_to_transform(xzx):
    return reduce(np.matmul, [rx(xzx[2]), rz(xzx[1]), rx(xzx[0])])


def make_fk(skeleton):
    cache = {}

    def T(i):
        if i not in cache:
            p = skeleton.parent[i]
            R = skeleton.rest_T[i]
            local = R @ euler_angles_to_transform(skeleton.xzx[i]) @ np.linalg.inv(R)
            cache[i] = local if p == -1 else T(p) @ local
        return cache[i]

    return T


def forward_kinematics(skeleton):
    T = make_fk(skeleton)
    return np.array(list(map(T, range(len(skeleton.parent)))))


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    tip = lambda i: (T[i] @ skeleton.rest_T[i] @ np.array([skeleton.length[i], 0.0, 0.0, 1.0]))[:3]
    return np.array([c for i in b for c in tip(i)])


def catmull_rom_interpolation(keyframes, t):
    ts = [k[0] for k in keyframes]
    ps = [np.asarray(k[1], dtype=float) for k in keyframes]
    n = len(ts)
    if t <= ts[0]:
        return ps[0]
    if t >= ts[-1]:
        return ps[-1]
    slope = lambda a, b: (ps[b] - ps[a]) / (ts[b] - ts[a])
    tangent = lambda k: slope(max(k - 1, 0), min(k + 1, n - 1))
    k = max(i for i in range(n - 1) if ts[i] <= t)
    h = ts[k + 1] - ts[k]
    s = (t - ts[k]) / h
    hermite = [2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2]
    terms = [ps[k], h * tangent(k), ps[k + 1], h * tangent(k + 1)]
    return sum(w * v for w, v in zip(hermite, terms))


def linear_blend_skinning(V, skeleton, T, W):
    Vh = np.column_stack([V, np.ones(len(V))])
    contrib = lambda i: W[:, skeleton.weight_index[i], None] * (Vh @ T[i].T)[:, :3]
    bones = [i for i in range(skeleton.n_bones) if skeleton.weight_index[i] >= 0]
    return reduce(np.add, map(contrib, bones), np.zeros((len(V), 3)))


def copy_skeleton_at(skeleton, A):
    result = skeleton.copy()
    result.xzx = np.reshape(A, (-1, 3)).astype(float)
    return result


def kinematics_jacobian(skeleton, b):
    a = skeleton.xzx.ravel()
    x = transformed_tips(skeleton, b)
    h = 1e-7

    def d(j):
        bumped = a.copy()
        bumped[j] += h
        return (transformed_tips(copy_skeleton_at(skeleton, bumped), b) - x) / h

    return np.transpose([d(j) for j in range(a.size)])


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    tips_at = lambda a: transformed_tips(copy_skeleton_at(skeleton, a), b)
    f = lambda a: float(np.sum(np.square(tips_at(a) - xb0)))
    grad_f = lambda a: kinematics_jacobian(copy_skeleton_at(skeleton, a), b).T @ (2 * (tips_at(a) - xb0))
    proj_z = partial(np.clip, a_min=skeleton.xzx_min.ravel(), a_max=skeleton.xzx_max.ravel())
    return f, grad_f, proj_z


def line_search(f, proj_z, z, dz, max_step):
    f0 = f(z)
    return next((s for s in (max_step / 2**k for k in range(41)) if f(proj_z(z + s * dz)) < f0), 0.0)


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.array(z, dtype=float)
    for _ in range(max_iters):
        step = -grad_f(z)
        sigma = line_search(f, proj_z, z, step, 10000.0)
        if sigma == 0:
            break
        z = proj_z(z + sigma * step)
    return z
