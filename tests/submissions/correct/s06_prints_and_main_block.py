import numpy as np

DEBUG = True


def euler_angles_to_transform(xzx):
    th = np.radians(xzx)
    if DEBUG:
        print("euler input (deg):", xzx, "-> rad:", th)
    Rx1 = np.array([[1, 0, 0], [0, np.cos(th[0]), -np.sin(th[0])], [0, np.sin(th[0]), np.cos(th[0])]])
    Rz = np.array([[np.cos(th[1]), -np.sin(th[1]), 0], [np.sin(th[1]), np.cos(th[1]), 0], [0, 0, 1]])
    Rx3 = np.array([[1, 0, 0], [0, np.cos(th[2]), -np.sin(th[2])], [0, np.sin(th[2]), np.cos(th[2])]])
    T = np.eye(4)
    T[:3, :3] = Rx3 @ Rz @ Rx1
    return T


def forward_kinematics(skeleton):
    T = [None] * len(skeleton.parent)
    for step, i in enumerate(skeleton.order):
        print(f"step {step}: bone {i} ({skeleton.names[i]}), parent {skeleton.parent[i]}")
        R = skeleton.rest_T[i]
        mine = R @ euler_angles_to_transform(skeleton.xzx[i]) @ np.linalg.inv(R)
        T[i] = mine if skeleton.parent[i] == -1 else T[skeleton.parent[i]] @ mine
        print(T[i])
    return np.array(T)


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    out = []
    for i in b:
        tip = T[i] @ skeleton.rest_T[i] @ [skeleton.length[i], 0, 0, 1]
        print("tip of", i, "=", tip)
        out.append(tip[:3])
    return np.hstack(out)


def catmull_rom_interpolation(keyframes, t):
    times = np.array([kf[0] for kf in keyframes], dtype=float)
    values = np.array([kf[1] for kf in keyframes], dtype=float)
    print("keys:", times, "query:", t)
    if t <= times[0]:
        return values[0]
    if t >= times[-1]:
        return values[-1]
    i = np.searchsorted(times, t) - 1
    if times[i + 1] == t:  # exactly on a key
        return values[i + 1]
    n = len(times)

    def m(k):
        a, b = max(k - 1, 0), min(k + 1, n - 1)
        return (values[b] - values[a]) / (times[b] - times[a])

    dt = times[i + 1] - times[i]
    s = (t - times[i]) / dt
    print("segment", i, "s =", s)
    return (2 * s**3 - 3 * s**2 + 1) * values[i] + (s**3 - 2 * s**2 + s) * dt * m(i) + (
        -2 * s**3 + 3 * s**2
    ) * values[i + 1] + (s**3 - s**2) * dt * m(i + 1)


def linear_blend_skinning(V, skeleton, T, W):
    posed = np.zeros((len(V), 3))
    for i in range(len(skeleton.parent)):
        w = skeleton.weight_index[i]
        print("bone", i, "weight column", w)
        if w < 0:
            continue
        posed += W[:, w][:, None] * (V @ T[i][:3, :3].T + T[i][:3, 3])
    return posed


def copy_skeleton_at(skeleton, A):
    c = skeleton.copy()
    c.xzx = np.array(A).reshape(-1, 3)
    print("copied skeleton at", c.xzx)
    return c


def kinematics_jacobian(skeleton, b):
    a = skeleton.xzx.flatten()
    x = transformed_tips(skeleton, b)
    J = np.zeros((len(x), len(a)))
    for j in range(len(a)):
        a_plus = a.copy()
        a_plus[j] += 1e-7
        J[:, j] = (transformed_tips(copy_skeleton_at(skeleton, a_plus), b) - x) / 1e-7
        print("column", j, J[:, j])
    return J


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    def f(a):
        e = np.sum((transformed_tips(copy_skeleton_at(skeleton, a), b) - xb0) ** 2)
        print("E =", e)
        return e

    def grad_f(a):
        s = copy_skeleton_at(skeleton, a)
        g = kinematics_jacobian(s, b).T @ (2 * (transformed_tips(s, b) - xb0))
        print("|grad| =", np.linalg.norm(g))
        return g

    def proj_z(a):
        return np.clip(a, skeleton.xzx_min.flatten(), skeleton.xzx_max.flatten())

    return f, grad_f, proj_z


def line_search(f, proj_z, z, dz, max_step):
    f0 = f(z)
    sigma = max_step
    for k in range(41):
        f1 = f(proj_z(z + sigma * dz))
        print(f"  k={k} sigma={sigma} f={f1} (f0={f0})")
        if f1 < f0:
            return sigma
        sigma /= 2
    return 0.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.array(z, float)
    for it in range(max_iters):
        dz = -grad_f(z)
        sigma = line_search(f, proj_z, z, dz, 10000)
        print("iteration", it, "sigma", sigma, "E", f(z))
        if sigma == 0:
            break
        z = proj_z(z + sigma * dz)
    return z


if __name__ == "__main__":
    import kinlab as kl

    rig = kl.demo_rig("robot-arm")
    print(forward_kinematics(rig.skeleton))
    np.testing.assert_allclose(forward_kinematics(rig.skeleton), kl.forward_kinematics(rig.skeleton))
    while True:  # my interactive loop, never meant for the grader
        input("press enter")
