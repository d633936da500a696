from dataclasses import dataclass

import numpy as np


def _rigid_inverse(M):
    """Inverse of a rigid transform: R^T and -R^T p (cheaper than np.linalg.inv)."""
    inv = np.eye(4)
    inv[:3, :3] = M[:3, :3].T
    inv[:3, 3] = -M[:3, :3].T @ M[:3, 3]
    return inv


def euler_angles_to_transform(xzx):
    a1, a2, a3 = np.deg2rad(np.asarray(xzx, dtype=float))
    X1 = np.array([[1, 0, 0], [0, np.cos(a1), -np.sin(a1)], [0, np.sin(a1), np.cos(a1)]])
    Z2 = np.array([[np.cos(a2), -np.sin(a2), 0], [np.sin(a2), np.cos(a2), 0], [0, 0, 1]])
    X3 = np.array([[1, 0, 0], [0, np.cos(a3), -np.sin(a3)], [0, np.sin(a3), np.cos(a3)]])
    T = np.identity(4)
    T[:3, :3] = np.linalg.multi_dot([X3, Z2, X1])
    return T


def forward_kinematics(skeleton):
    n = skeleton.n_bones
    T = np.tile(np.eye(4), (n, 1, 1))
    computed = np.zeros(n, dtype=bool)
    while not computed.all():
        for i in np.flatnonzero(~computed):
            p = skeleton.parent[i]
            if p >= 0 and not computed[p]:
                continue
            rest = skeleton.rest_T[i]
            local = rest @ euler_angles_to_transform(skeleton.xzx[i]) @ _rigid_inverse(rest)
            T[i] = local if p < 0 else T[p] @ local
            computed[i] = True
    return T


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    answer = np.zeros((len(b), 3))
    for n, i in enumerate(b):
        M = T[i] @ skeleton.rest_T[i]
        answer[n] = M[:3, 3] + skeleton.length[i] * M[:3, 0]  # (L, 0, 0, 1) picks column 0 and the translation
    return answer.flatten()


@dataclass
class Key:
    time: float
    value: np.ndarray


def catmull_rom_interpolation(keyframes, t):
    keys = [Key(float(tk), np.asarray(vk, dtype=float)) for tk, vk in keyframes]
    if t <= keys[0].time:
        return keys[0].value.copy()
    if t >= keys[-1].time:
        return keys[-1].value.copy()
    tangents = []
    for k in range(len(keys)):
        before = keys[max(k - 1, 0)]
        after = keys[min(k + 1, len(keys) - 1)]
        tangents.append((after.value - before.value) / (after.time - before.time))
    for k in range(len(keys) - 1):
        if keys[k].time <= t < keys[k + 1].time:
            break
    a, b = keys[k], keys[k + 1]
    dt = b.time - a.time
    s = (t - a.time) / dt
    return (
        (2 * s**3 - 3 * s**2 + 1) * a.value
        + (s**3 - 2 * s**2 + s) * dt * tangents[k]
        + (-2 * s**3 + 3 * s**2) * b.value
        + (s**3 - s**2) * dt * tangents[k + 1]
    )


def linear_blend_skinning(V, skeleton, T, W):
    out = np.zeros((V.shape[0], 3))
    for bone in range(skeleton.n_bones):
        col = skeleton.weight_index[bone]
        if col >= 0:
            R, p = T[bone][:3, :3], T[bone][:3, 3]
            out += W[:, col].reshape(-1, 1) * (np.dot(V, R.T) + p)
    return out


def copy_skeleton_at(skeleton, A):
    twin = skeleton.copy()
    twin.xzx = np.array(A, dtype=float).reshape(-1, 3)
    return twin


def kinematics_jacobian(skeleton, b):
    a = skeleton.xzx.ravel()
    x0 = transformed_tips(skeleton, b)
    step = 1e-7
    J = np.zeros((x0.shape[0], a.shape[0]))
    for j in range(a.shape[0]):
        probe = a.copy()
        probe[j] = probe[j] + step
        J[:, j] = (transformed_tips(copy_skeleton_at(skeleton, probe), b) - x0) / step
    return J


@dataclass
class IKProblem:
    skeleton: object
    b: np.ndarray
    goal: np.ndarray

    def f(self, a):
        r = transformed_tips(copy_skeleton_at(self.skeleton, a), self.b) - self.goal
        return float(r @ r)

    def grad_f(self, a):
        s = copy_skeleton_at(self.skeleton, a)
        return 2 * kinematics_jacobian(s, self.b).T @ (transformed_tips(s, self.b) - self.goal)

    def proj_z(self, a):
        return np.clip(a, self.skeleton.xzx_min.ravel(), self.skeleton.xzx_max.ravel())


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    problem = IKProblem(skeleton, np.asarray(b), np.asarray(xb0, float))
    return problem.f, problem.grad_f, problem.proj_z


def line_search(f, proj_z, z, dz, max_step):
    f_start = f(z)
    sigma = max_step
    for attempt in range(41):
        if f(proj_z(z + sigma * dz)) < f_start:
            return sigma
        sigma = sigma * 0.5
    return 0.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.array(z, dtype=float)
    i = 0
    while i < max_iters:
        dz = -1.0 * grad_f(z)
        sigma = line_search(f, proj_z, z, dz, 10000.0)
        if sigma == 0.0:
            break
        z = proj_z(z + sigma * dz)
        i += 1
    return z
