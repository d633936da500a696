# Homework 3 - kinematics
# I used math for the angles and plain loops everywhere.
import copy
import math

import numpy as np


def rot_x(deg):
    r = math.radians(deg)
    return [[1.0, 0.0, 0.0], [0.0, math.cos(r), -math.sin(r)], [0.0, math.sin(r), math.cos(r)]]


def rot_z(deg):
    r = math.radians(deg)
    return [[math.cos(r), -math.sin(r), 0.0], [math.sin(r), math.cos(r), 0.0], [0.0, 0.0, 1.0]]


def matmul3(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def euler_angles_to_transform(xzx):
    t1, t2, t3 = float(xzx[0]), float(xzx[1]), float(xzx[2])
    R = matmul3(rot_x(t3), matmul3(rot_z(t2), rot_x(t1)))
    T = np.identity(4)
    for i in range(3):
        for j in range(3):
            T[i, j] = R[i][j]
    return T


def forward_kinematics(skeleton):
    n = len(skeleton.parent)
    T = [None] * n
    done = 0
    while done < n:  # keep sweeping until every bone whose parent is known is done
        for i in range(n):
            if T[i] is not None:
                continue
            p = skeleton.parent[i]
            if p == -1:
                parent_T = np.identity(4)
            elif T[p] is not None:
                parent_T = T[p]
            else:
                continue
            rest = skeleton.rest_T[i]
            T[i] = parent_T @ rest @ euler_angles_to_transform(skeleton.xzx[i]) @ np.linalg.inv(rest)
            done += 1
    return np.array(T)


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    result = np.zeros(3 * len(b))
    for k in range(len(b)):
        i = b[k]
        tip = T[i] @ skeleton.rest_T[i] @ np.array([skeleton.length[i], 0, 0, 1])
        result[3 * k] = tip[0]
        result[3 * k + 1] = tip[1]
        result[3 * k + 2] = tip[2]
    return result


def catmull_rom_interpolation(keyframes, t):
    n = len(keyframes)
    if t <= keyframes[0][0]:
        return np.array(keyframes[0][1], dtype=float)
    if t >= keyframes[n - 1][0]:
        return np.array(keyframes[n - 1][1], dtype=float)

    def tangent(k):
        if k == 0:
            a, b = 0, 1
        elif k == n - 1:
            a, b = n - 2, n - 1
        else:
            a, b = k - 1, k + 1
        return (np.array(keyframes[b][1], float) - np.array(keyframes[a][1], float)) / (keyframes[b][0] - keyframes[a][0])

    k = 0
    while keyframes[k + 1][0] <= t:
        k += 1
    t0, t1 = keyframes[k][0], keyframes[k + 1][0]
    p0, p1 = np.array(keyframes[k][1], float), np.array(keyframes[k + 1][1], float)
    h = t1 - t0
    s = (t - t0) / h
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    return h00 * p0 + h10 * h * tangent(k) + h01 * p1 + h11 * h * tangent(k + 1)


def linear_blend_skinning(V, skeleton, T, W):
    out = np.zeros((V.shape[0], 3))
    for i in range(len(skeleton.parent)):
        col = skeleton.weight_index[i]
        if col < 0:
            continue
        moved = V @ T[i][:3, :3].T + T[i][:3, 3]
        out += W[:, col][:, np.newaxis] * moved
    return out


def copy_skeleton_at(skeleton, A):
    c = copy.deepcopy(skeleton)
    c.xzx = np.array(A, dtype=float).reshape(len(skeleton.parent), 3)
    return c


def kinematics_jacobian(skeleton, b):
    a0 = np.array(skeleton.xzx, dtype=float).flatten()
    x0 = transformed_tips(skeleton, b)
    cols = []
    h = 1e-7
    for j in range(len(a0)):
        a = a0.copy()
        a[j] = a[j] + h
        cols.append((transformed_tips(copy_skeleton_at(skeleton, a), b) - x0) / h)
    return np.array(cols).T


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    lower = skeleton.xzx_min.flatten()
    upper = skeleton.xzx_max.flatten()

    def f(a):
        d = transformed_tips(copy_skeleton_at(skeleton, a), b) - xb0
        return float(d @ d)

    def grad_f(a):
        s = copy_skeleton_at(skeleton, a)
        d = transformed_tips(s, b) - xb0
        return 2 * kinematics_jacobian(s, b).T @ d

    def proj_z(a):
        return np.clip(a, lower, upper)

    return f, grad_f, proj_z


def line_search(f, proj_z, z, dz, max_step):
    fz = f(z)
    sigma = max_step
    tries = 0
    while tries <= 40:
        if f(proj_z(z + sigma * dz)) < fz:
            return sigma
        sigma = sigma / 2
        tries += 1
    return 0.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.array(z, dtype=float)
    for it in range(max_iters):
        direction = -grad_f(z)
        step = line_search(f, proj_z, z, direction, 10000)
        if step == 0:
            break
        z = proj_z(z + step * direction)
    return z
