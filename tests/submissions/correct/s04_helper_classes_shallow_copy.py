# CS-animation, assignment 2.  Helper classes keep the code organised.
import copy

import numpy as np


class Rotations:
    @staticmethod
    def x(theta):
        c, s = np.cos(theta), np.sin(theta)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]], dtype=float)

    @staticmethod
    def z(theta):
        c, s = np.cos(theta), np.sin(theta)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def euler_angles_to_transform(xzx):
    t1, t2, t3 = np.deg2rad(xzx)
    return Rotations.x(t3) @ Rotations.z(t2) @ Rotations.x(t1)


class Chain:
    """Walks a skeleton parents-first and accumulates transforms."""

    def __init__(self, skeleton):
        self.skeleton = skeleton
        self.n = len(skeleton.parent)

    def children(self):
        kids = {i: [] for i in range(-1, self.n)}
        for i, p in enumerate(self.skeleton.parent):
            kids[int(p)].append(i)
        return kids

    def transforms(self):
        kids = self.children()
        out = np.zeros((self.n, 4, 4))
        stack = [(i, np.eye(4)) for i in kids[-1]]
        while stack:
            i, above = stack.pop()
            rest = self.skeleton.rest_T[i]
            out[i] = above @ rest @ euler_angles_to_transform(self.skeleton.xzx[i]) @ np.linalg.inv(rest)
            stack.extend((c, out[i]) for c in kids[i])
        return out


def forward_kinematics(skeleton):
    return Chain(skeleton).transforms()


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    tips = []
    for i in b:
        p = T[i] @ skeleton.rest_T[i] @ np.array([skeleton.length[i], 0, 0, 1.0])
        tips.extend(p[:3])
    return np.array(tips, dtype=float)


class Track:
    def __init__(self, keyframes):
        self.t = np.array([k[0] for k in keyframes], dtype=float)
        self.v = np.array([k[1] for k in keyframes], dtype=float)

    def slope(self, k):
        last = len(self.t) - 1
        a, b = (0, 1) if k == 0 else (last - 1, last) if k == last else (k - 1, k + 1)
        return (self.v[b] - self.v[a]) / (self.t[b] - self.t[a])

    def __call__(self, t):
        if t <= self.t[0]:
            return self.v[0].copy()
        if t >= self.t[-1]:
            return self.v[-1].copy()
        k = int(np.nonzero(self.t <= t)[0][-1])
        h = self.t[k + 1] - self.t[k]
        s = (t - self.t[k]) / h
        return (
            (2 * s**3 - 3 * s**2 + 1) * self.v[k]
            + (s**3 - 2 * s**2 + s) * h * self.slope(k)
            + (-2 * s**3 + 3 * s**2) * self.v[k + 1]
            + (s**3 - s**2) * h * self.slope(k + 1)
        )


def catmull_rom_interpolation(keyframes, t):
    return Track(keyframes)(t)


def linear_blend_skinning(V, skeleton, T, W):
    result = np.zeros_like(V, dtype=float)
    Vh = np.c_[V, np.ones(len(V))]
    for i, col in enumerate(skeleton.weight_index):
        if col == -1:
            continue
        result += W[:, [col]] * (T[i] @ Vh.T).T[:, :3]
    return result


def copy_skeleton_at(skeleton, A):
    posed = copy.copy(skeleton)  # the structure is read-only, sharing it is fine
    posed.xzx = np.reshape(np.array(A, dtype=float), (-1, 3))
    return posed


def kinematics_jacobian(skeleton, b):
    pose = skeleton.xzx.ravel().copy()
    x = transformed_tips(skeleton, b)
    J = np.empty((x.size, pose.size))
    for j in range(pose.size):
        bumped = pose.copy()
        bumped[j] += 1e-7
        J[:, j] = (transformed_tips(copy_skeleton_at(skeleton, bumped), b) - x) * 1e7
    return J


class Objective:
    def __init__(self, skeleton, b, xb0):
        self.skeleton, self.b, self.goal = skeleton, b, np.asarray(xb0, float)
        self.lo, self.hi = skeleton.xzx_min.ravel(), skeleton.xzx_max.ravel()

    def energy(self, a):
        d = transformed_tips(copy_skeleton_at(self.skeleton, a), self.b) - self.goal
        return float(np.sum(d * d))

    def gradient(self, a):
        s = copy_skeleton_at(self.skeleton, a)
        return kinematics_jacobian(s, self.b).T.dot(2 * (transformed_tips(s, self.b) - self.goal))

    def project(self, a):
        return np.where(a < self.lo, self.lo, np.where(a > self.hi, self.hi, a))


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    o = Objective(skeleton, b, xb0)
    return o.energy, o.gradient, o.project


def line_search(f, proj_z, z, dz, max_step):
    f0 = f(z)
    sigma = max_step
    halvings = 0
    while f(proj_z(z + sigma * dz)) >= f0:
        halvings += 1
        if halvings > 40:
            return 0.0
        sigma /= 2
    return sigma


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.array(z, dtype=np.float64)
    for _ in range(max_iters):
        dz = -grad_f(z)
        sigma = line_search(f, proj_z, z, dz, 10000)
        if sigma <= 0:
            break
        z = proj_z(z + sigma * dz)
    return z
