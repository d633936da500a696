# Student: tests at the top level and a main block; kinlab's demo rigs to try things.
import numpy as np
import kinlab as kl

rig = kl.demo_rig("robot-arm")
print("bones:", rig.skeleton.n_bones, rig.skeleton.names)


def euler_angles_to_transform(xzx):
    t = np.deg2rad(np.asarray(xzx, dtype=float))

    def rot(c, s, axis):
        m = np.eye(3)
        if axis == 0:
            m[1:, 1:] = [[c, -s], [s, c]]
        else:
            m[:2, :2] = [[c, -s], [s, c]]
        return m

    M = np.eye(4)
    M[:3, :3] = rot(np.cos(t[2]), np.sin(t[2]), 0) @ rot(np.cos(t[1]), np.sin(t[1]), 2) @ rot(np.cos(t[0]), np.sin(t[0]), 0)
    return M


assert np.allclose(euler_angles_to_transform([0, 0, 0]), np.eye(4))
assert np.allclose(euler_angles_to_transform([0, 90, 0])[:3, 0], [0, 1, 0])


def forward_kinematics(skeleton):
    T = np.zeros((skeleton.n_bones, 4, 4))
    for i in skeleton.order:
        local = skeleton.rest_T[i] @ euler_angles_to_transform(skeleton.xzx[i]) @ np.linalg.inv(skeleton.rest_T[i])
        T[i] = local if skeleton.parent[i] < 0 else T[skeleton.parent[i]] @ local
    return T


print("FK at rest is the identity:", np.allclose(forward_kinematics(rig.skeleton), np.eye(4)))


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    return np.concatenate([T[i][:3] @ skeleton.rest_T[i] @ [skeleton.length[i], 0, 0, 1] for i in b])


def catmull_rom_interpolation(keyframes, t):
    tk = np.array([float(k[0]) for k in keyframes])
    vk = np.array([np.asarray(k[1], float) for k in keyframes])
    if t <= tk[0]:
        return vk[0]
    if t >= tk[-1]:
        return vk[-1]
    i = np.flatnonzero(tk <= t).max()
    prev_i, next_i = max(i - 1, 0), min(i + 2, len(tk) - 1)
    m0 = (vk[i + 1] - vk[prev_i]) / (tk[i + 1] - tk[prev_i])
    m1 = (vk[next_i] - vk[i]) / (tk[next_i] - tk[i])
    dt = tk[i + 1] - tk[i]
    u = (t - tk[i]) / dt
    return (2 * u**3 - 3 * u**2 + 1) * vk[i] + (u**3 - 2 * u**2 + u) * dt * m0 + (-2 * u**3 + 3 * u**2) * vk[i + 1] + (u**3 - u**2) * dt * m1


print(catmull_rom_interpolation([(0, np.zeros(3)), (1, np.ones(3))], 0.5))


def linear_blend_skinning(V, skeleton, T, W):
    Vh = np.hstack([V, np.ones((len(V), 1))])
    res = np.zeros((len(V), 3))
    for b_i, w_i in enumerate(skeleton.weight_index):
        if w_i >= 0:
            res += (W[:, w_i] * (T[b_i] @ Vh.T)[:3]).T
    return res


def copy_skeleton_at(skeleton, A):
    n = skeleton.copy()
    n.xzx = np.reshape(np.asarray(A, float), (skeleton.n_bones, 3))
    return n


def kinematics_jacobian(skeleton, b):
    a = skeleton.xzx.ravel()
    x = transformed_tips(skeleton, b)
    J = []
    for j in range(len(a)):
        a1 = a.copy()
        a1[j] += 1e-7
        J.append((transformed_tips(copy_skeleton_at(skeleton, a1), b) - x) / 1e-7)
    return np.array(J).T


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    def f(a):
        return float(np.sum((transformed_tips(copy_skeleton_at(skeleton, a), b) - xb0) ** 2))

    def grad_f(a):
        posed = copy_skeleton_at(skeleton, a)
        return kinematics_jacobian(posed, b).T @ (2 * (transformed_tips(posed, b) - xb0))

    def proj_z(a):
        return np.clip(a, skeleton.xzx_min.ravel(), skeleton.xzx_max.ravel())

    return f, grad_f, proj_z


def line_search(f, proj_z, z, dz, max_step):
    f0 = f(z)
    sigma = max_step
    for _ in range(41):
        if f(proj_z(z + sigma * dz)) < f0:
            return sigma
        sigma /= 2
    return 0.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.array(z, float)
    for _ in range(max_iters):
        dz = -grad_f(z)
        sigma = line_search(f, proj_z, z, dz, 10000)
        if sigma == 0:
            break
        z = proj_z(z + sigma * dz)
    return z


if __name__ == "__main__":
    f, g, p = end_effectors_objective_and_gradient(rig.skeleton, rig.ik_bones, np.ones(3))
    z = projected_gradient_descent(f, g, p, 500, np.zeros(3 * rig.skeleton.n_bones))
    print("final energy", f(z))
    kl.viz.Scene(rig).show()
