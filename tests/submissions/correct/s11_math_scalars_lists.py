import math

import numpy as np


def euler_angles_to_transform(xzx):
    c1, c2, c3 = (math.cos(math.radians(a)) for a in xzx)
    s1, s2, s3 = (math.sin(math.radians(a)) for a in xzx)
    # multiplied out by hand: Rx(3) * Rz(2) * Rx(1)
    return np.array(
        [
            [c2, -c1 * s2, s1 * s2, 0.0],
            [c3 * s2, c1 * c2 * c3 - s1 * s3, -c1 * s3 - c2 * c3 * s1, 0.0],
            [s2 * s3, c3 * s1 + c1 * c2 * s3, c1 * c3 - c2 * s1 * s3, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def forward_kinematics(skeleton):
    parents = [int(p) for p in skeleton.parent]
    world = {}
    order = []
    todo = list(range(len(parents)))
    while todo:  # topological order by hand
        rest = []
        for i in todo:
            if parents[i] == -1 or parents[i] in order:
                order.append(i)
            else:
                rest.append(i)
        todo = rest
    for i in order:
        R = skeleton.rest_T[i]
        local = R @ euler_angles_to_transform(skeleton.xzx[i]) @ np.linalg.inv(R)
        world[i] = local if parents[i] == -1 else world[parents[i]] @ local
    return np.array([world[i] for i in range(len(parents))])


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    coords = []
    for i in b:
        x, y, z, _ = T[i] @ skeleton.rest_T[i] @ [float(skeleton.length[i]), 0.0, 0.0, 1.0]
        coords += [x, y, z]
    return np.array(coords)


def catmull_rom_interpolation(keyframes, t):
    times = [float(k[0]) for k in keyframes]
    values = [list(map(float, k[1])) for k in keyframes]
    n = len(times)
    if t <= times[0]:
        return np.array(values[0])
    if t >= times[-1]:
        return np.array(values[-1])
    k = 0
    for i in range(n - 1):
        if times[i] <= t:
            k = i

    def tangent(j, c):
        a, b = max(j - 1, 0), min(j + 1, n - 1)
        return (values[b][c] - values[a][c]) / (times[b] - times[a])

    h = times[k + 1] - times[k]
    s = (t - times[k]) / h
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    return np.array(
        [h00 * values[k][c] + h10 * h * tangent(k, c) + h01 * values[k + 1][c] + h11 * h * tangent(k + 1, c) for c in range(3)]
    )


def linear_blend_skinning(V, skeleton, T, W):
    V_h = np.hstack((V, np.ones((len(V), 1))))
    out = np.zeros((len(V), 4))
    for i in range(len(skeleton.weight_index)):
        j = int(skeleton.weight_index[i])
        if j != -1:
            out = out + W[:, j][:, None] * V_h.dot(T[i].T)
    return out[:, :3]


def copy_skeleton_at(skeleton, A):
    c = skeleton.copy()
    c.xzx = np.asarray(A, dtype=np.float64).reshape(len(skeleton.parent), 3)
    return c


def kinematics_jacobian(skeleton, b):
    n = 3 * len(skeleton.parent)
    a = skeleton.xzx.reshape(n)
    x = transformed_tips(skeleton, b)
    J = np.zeros((len(x), n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1e-7
        J[:, j] = (transformed_tips(copy_skeleton_at(skeleton, a + e), b) - x) / 1e-7
    return J


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    lo = skeleton.xzx_min.reshape(-1)
    hi = skeleton.xzx_max.reshape(-1)

    def f(a):
        d = transformed_tips(copy_skeleton_at(skeleton, a), b) - xb0
        return math.fsum(float(v) ** 2 for v in d)

    def grad_f(a):
        s = copy_skeleton_at(skeleton, a)
        return kinematics_jacobian(s, b).T @ (2 * (transformed_tips(s, b) - xb0))

    def proj_z(a):
        return np.array([min(max(v, l), h) for v, l, h in zip(a, lo, hi)])

    return f, grad_f, proj_z


def line_search(f, proj_z, z, dz, max_step):
    f0 = f(z)
    k = 0
    while k <= 40:
        sigma = max_step * math.pow(2.0, -k)
        if f(proj_z(z + sigma * dz)) < f0:
            return sigma
        k += 1
    return 0.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.array(z, dtype=float)
    for _ in range(max_iters):
        d = -grad_f(z)
        s = line_search(f, proj_z, z, d, 10000.0)
        if s == 0.0:
            break
        z = proj_z(z + s * d)
    return z
