import numpy as np


def euler_angles_to_transform(xzx):
    t1, t2, t3 = np.radians(xzx[0]), np.radians(xzx[1]), np.radians(xzx[2])

    def Rx(t):
        return np.array([[1.0, 0.0, 0.0, 0.0], [0.0, np.cos(t), -np.sin(t), 0.0], [0.0, np.sin(t), np.cos(t), 0.0], [0.0, 0.0, 0.0, 1.0]])

    Rz = np.array([[np.cos(t2), -np.sin(t2), 0.0, 0.0], [np.sin(t2), np.cos(t2), 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    return Rx(t3) @ Rz @ Rx(t1)


def forward_kinematics(skeleton):
    def chain(i):
        path = []
        while i != -1:
            path.append(i)
            i = skeleton.parent[i]
        return path[::-1]  # root first

    T = []
    for i in range(len(skeleton.parent)):
        M = np.eye(4)
        for j in chain(i):
            rest = skeleton.rest_T[j]
            M = M @ rest @ euler_angles_to_transform(skeleton.xzx[j]) @ np.linalg.inv(rest)
        T.append(M)
    return np.array(T)


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    tips = np.zeros(3 * len(b))
    for n, i in enumerate(b):
        tips[3 * n : 3 * n + 3] = (T[i] @ skeleton.rest_T[i] @ np.array([skeleton.length[i], 0, 0, 1]))[:3]
    return tips


def catmull_rom_interpolation(keyframes, t):
    if t <= keyframes[0][0]:
        return np.array(keyframes[0][1], float)
    if t >= keyframes[-1][0]:
        return np.array(keyframes[-1][1], float)
    n = len(keyframes)
    for k in range(n - 1):
        if keyframes[k][0] <= t < keyframes[k + 1][0]:
            break
    t = float(t)
    tk, tk1 = float(keyframes[k][0]), float(keyframes[k + 1][0])
    pk, pk1 = np.array(keyframes[k][1], float), np.array(keyframes[k + 1][1], float)

    def m(j):
        lo, hi = (j, j + 1) if j == 0 else (j - 1, j) if j == n - 1 else (j - 1, j + 1)
        return (np.array(keyframes[hi][1], float) - np.array(keyframes[lo][1], float)) / (keyframes[hi][0] - keyframes[lo][0])

    dt = tk1 - tk
    s = (t - tk) / dt
    return (2 * s**3 - 3 * s**2 + 1) * pk + (s**3 - 2 * s**2 + s) * dt * m(k) + (-2 * s**3 + 3 * s**2) * pk1 + (s**3 - s**2) * dt * m(k + 1)


def linear_blend_skinning(V, skeleton, T, W):
    result = np.zeros((len(V), 3))
    bones = [(i, w) for i, w in enumerate(skeleton.weight_index) if w >= 0]
    for v in range(len(V)):  # one vertex at a time, like the formula on the slide
        p = np.append(V[v], 1.0)
        acc = np.zeros(4)
        for i, w in bones:
            acc += W[v, w] * (T[i] @ p)
        result[v] = acc[:3]
    return result


def copy_skeleton_at(skeleton, A):
    s = skeleton.copy()
    s.xzx = np.array(A, dtype=float).reshape(skeleton.n_bones, 3)
    return s


def kinematics_jacobian(skeleton, b):
    a = skeleton.xzx.ravel()
    h = 1e-4  # central differences: error O(h^2)
    J = np.zeros((3 * len(b), a.size))
    for j in range(a.size):
        up, down = a.copy(), a.copy()
        up[j] += h
        down[j] -= h
        J[:, j] = (transformed_tips(copy_skeleton_at(skeleton, up), b) - transformed_tips(copy_skeleton_at(skeleton, down), b)) / (2 * h)
    return J


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    def f(a):
        r = transformed_tips(copy_skeleton_at(skeleton, a), b) - xb0
        return float(np.sum(r**2))

    def grad_f(a):
        s = copy_skeleton_at(skeleton, a)
        return kinematics_jacobian(s, b).T @ (2 * (transformed_tips(s, b) - xb0))

    def proj_z(a):
        out = np.array(a, dtype=float)
        lo, hi = skeleton.xzx_min.ravel(), skeleton.xzx_max.ravel()
        out[out < lo] = lo[out < lo]
        out[out > hi] = hi[out > hi]
        return out

    return f, grad_f, proj_z


def line_search(f, proj_z, z, dz, max_step):
    f_z = f(z)
    for k in range(0, 41):
        sigma = max_step / (2**k)
        if f(proj_z(z + sigma * dz)) < f_z:
            return sigma
    return 0.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.array(z, dtype=float)
    for _ in range(max_iters):
        dz = -grad_f(z)
        sigma = line_search(f, proj_z, z, dz, 10000.0)
        if sigma == 0.0:
            break
        z = proj_z(z + sigma * dz)
    return z
