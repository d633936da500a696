# %% [markdown]
# # Animation and kinematics: the graded assignment
#
# Write the ten functions below.  Angles are in **degrees** everywhere.  A `skeleton` is a
# `kinlab.Skeleton` with `parent` (n,), `rest_T` (n, 4, 4), `length` (n,), `xzx` (n, 3),
# `xzx_min` / `xzx_max` (n, 3) and `weight_index` (n,); you may use it, `kinlab.read_rig`,
# `kinlab.demo_rig(...)` and `kinlab.viz` to try things, but not kinlab's own versions of these
# ten functions (the grader gives 0 to a function that calls one).
#
# Test your work before submitting with `kinlab check kinematics.py` (the public cases).

# %%
import numpy as np

import kinlab as kl  # Skeleton, read_rig, demo_rig, viz

# %% [markdown]
# ## Forward kinematics


# %%
def euler_angles_to_transform(xzx):
    """Twist-bend-twist rotation ``Rx(θ3) · Rz(θ2) · Rx(θ1)`` as a homogeneous transform.

    xzx      (3,) angles (θ1, θ2, θ3) in degrees
    returns  (4, 4) numpy array with zero translation
    """
    # HINT: np.deg2rad converts degrees; build Rx(θ) and Rz(θ) as 3x3 matrices first.
    # BEGIN SOLUTION
    c1, c2, c3 = np.cos(np.deg2rad(xzx))
    s1, s2, s3 = np.sin(np.deg2rad(xzx))
    rx1 = np.array([[1, 0, 0], [0, c1, -s1], [0, s1, c1]])
    rz2 = np.array([[c2, -s2, 0], [s2, c2, 0], [0, 0, 1]])
    rx3 = np.array([[1, 0, 0], [0, c3, -s3], [0, s3, c3]])
    T = np.eye(4)
    T[:3, :3] = rx3 @ rz2 @ rx1
    return T
    # END SOLUTION


# %%
def forward_kinematics(skeleton):
    """Posed transforms of every bone, from ``skeleton.xzx``.

    T[i] = T[parent[i]] · rest_T[i] · R(xzx[i]) · rest_T[i]⁻¹, with T = identity above a root.

    skeleton  a kinlab.Skeleton, posed by skeleton.xzx ((n, 3) degrees)
    returns   (n, 4, 4) numpy array of rest-to-posed transforms
    """
    # HINT: a parent may come after its child in the list: compute T[parent] first (recursion
    # with memoisation, or skeleton.order, which lists parents before children).
    # BEGIN SOLUTION
    n = len(skeleton.parent)
    T = np.zeros((n, 4, 4))
    for i in skeleton.order:
        p = skeleton.parent[i]
        above = np.eye(4) if p < 0 else T[p]
        rest = skeleton.rest_T[i]
        T[i] = above @ rest @ euler_angles_to_transform(skeleton.xzx[i]) @ np.linalg.inv(rest)
    return T
    # END SOLUTION


# %%
def transformed_tips(skeleton, b):
    """Posed tip positions of the bones ``b``.

    skeleton  a kinlab.Skeleton, posed by skeleton.xzx (degrees)
    b         (k,) bone indices
    returns   (3k,) numpy array [x0 y0 z0 x1 y1 z1 ...]
    """
    # HINT: the tip of bone i is T[i] · rest_T[i] · (length[i], 0, 0, 1).
    # BEGIN SOLUTION
    T = forward_kinematics(skeleton)
    out = []
    for i in b:
        tip = T[i] @ skeleton.rest_T[i] @ np.array([skeleton.length[i], 0.0, 0.0, 1.0])
        out.append(tip[:3])
    return np.concatenate(out) if out else np.zeros(0)
    # END SOLUTION


# %% [markdown]
# ## Keyframes


# %%
def catmull_rom_interpolation(keyframes, t):
    """Catmull-Rom interpolation of a keyframe track at time ``t``.

    keyframes  list of (t_k, value_k) pairs sorted by time; each value_k is (3,) angles in degrees
    t          scalar query time; outside the keys the first / last value is held
    returns    (3,) numpy array
    """
    # HINT: tangents m_k = (θ_k+1 - θ_k-1) / (t_k+1 - t_k-1), one-sided at the first and last
    # key; the Hermite basis uses s = (t - t_k) / (t_k+1 - t_k) and tangents scaled by the interval.
    # BEGIN SOLUTION
    times = np.array([k[0] for k in keyframes], dtype=float)
    values = np.array([k[1] for k in keyframes], dtype=float)
    if len(times) == 1 or t <= times[0]:
        return values[0].copy()
    if t >= times[-1]:
        return values[-1].copy()
    m = np.zeros_like(values)
    m[1:-1] = (values[2:] - values[:-2]) / (times[2:] - times[:-2])[:, None]
    m[0] = (values[1] - values[0]) / (times[1] - times[0])
    m[-1] = (values[-1] - values[-2]) / (times[-1] - times[-2])
    k = int(np.searchsorted(times, t, side="right")) - 1
    dt = times[k + 1] - times[k]
    s = (t - times[k]) / dt
    return (
        (2 * s**3 - 3 * s**2 + 1) * values[k]
        + (s**3 - 2 * s**2 + s) * dt * m[k]
        + (-2 * s**3 + 3 * s**2) * values[k + 1]
        + (s**3 - s**2) * dt * m[k + 1]
    )
    # END SOLUTION


# %% [markdown]
# ## Skinning


# %%
def linear_blend_skinning(V, skeleton, T, W):
    """Linear blend skinning ``v_j = Σ_i W[j, weight_index[i]] · T[i] · v̂_j``.

    V         (nv, 3) rest vertex positions
    skeleton  a kinlab.Skeleton (bones with weight_index[i] == -1 have no weights)
    T         (n, 4, 4) posed transforms (from forward_kinematics)
    W         (nv, n_weights) skinning weights
    returns   (nv, 3) numpy array of posed vertex positions
    """
    # HINT: work on homogeneous coordinates (nv, 4); avoid a Python loop over vertices.
    # BEGIN SOLUTION
    Vh = np.column_stack([V, np.ones(len(V))])
    U = np.zeros((len(V), 3))
    for i, w in enumerate(skeleton.weight_index):
        if w >= 0:
            U += W[:, w : w + 1] * (Vh @ T[i].T)[:, :3]
    return U
    # END SOLUTION


# %% [markdown]
# ## Inverse kinematics


# %%
def copy_skeleton_at(skeleton, A):
    """A copy of ``skeleton`` posed at ``A``; the input skeleton is not modified.

    skeleton  a kinlab.Skeleton
    A         (3n,) stacked pose [θ11 θ12 θ13 θ21 ...] in degrees
    returns   a new kinlab.Skeleton with xzx = A reshaped to (n, 3)
    """
    # HINT: skeleton.copy() copies a skeleton; its xzx can then be assigned.
    # BEGIN SOLUTION
    copy = skeleton.copy()
    copy.xzx = np.reshape(A, (-1, 3))
    return copy
    # END SOLUTION


# %%
def kinematics_jacobian(skeleton, b):
    """Kinematic Jacobian ``J = dx/da`` of the tips of bones ``b`` by finite differences.

    skeleton  a kinlab.Skeleton, linearised at its pose skeleton.xzx (degrees)
    b         (k,) bone indices
    returns   (3k, 3n) numpy array, J[3k+c, 3j+d] = ∂x_bk,c / ∂a_j,d per degree
    """
    # HINT: perturb one angle at a time by h = 1e-7 degrees (copy_skeleton_at, transformed_tips).
    # BEGIN SOLUTION
    h = 1e-7
    a = skeleton.xzx.ravel()
    x = transformed_tips(skeleton, b)
    J = np.zeros((len(x), len(a)))
    for j in range(len(a)):
        step = a.copy()
        step[j] += h
        J[:, j] = (transformed_tips(copy_skeleton_at(skeleton, step), b) - x) / h
    return J
    # END SOLUTION


# %%
def end_effectors_objective_and_gradient(skeleton, b, xb0):
    """The IK energy of end effectors ``b`` with goals ``xb0``, its gradient and the projection.

    skeleton  a kinlab.Skeleton (its joint limits xzx_min / xzx_max bound the pose)
    b         (k,) bone indices whose tips are constrained
    xb0       (3k,) goal positions [x0 y0 z0 x1 ...]
    returns   (f, grad_f, proj_z), three functions of the stacked (3n,) pose a in degrees:
              f(a) -> float E(a) = Σ_k ‖x_bk(a) - x̂_k‖²,
              grad_f(a) -> (3n,) dE/da = Jᵀ · 2 (x(a) - x̂),
              proj_z(a) -> (3n,) a clamped to the joint limits
    """
    # HINT: each function poses a copy of the skeleton with copy_skeleton_at.
    # BEGIN SOLUTION
    lo, hi = skeleton.xzx_min.ravel(), skeleton.xzx_max.ravel()

    def f(a):
        x = transformed_tips(copy_skeleton_at(skeleton, a), b)
        return float(np.sum((x - xb0) ** 2))

    def grad_f(a):
        posed = copy_skeleton_at(skeleton, a)
        J = kinematics_jacobian(posed, b)
        return J.T @ (2 * (transformed_tips(posed, b) - xb0))

    def proj_z(a):
        return np.maximum(lo, np.minimum(hi, a))

    return f, grad_f, proj_z
    # END SOLUTION


# %%
def line_search(f, proj_z, z, dz, max_step):
    """Step length along ``dz`` that lowers ``f`` once projected.

    Start at σ = max_step and halve until f(proj_z(z + σ·dz)) < f(z); give up with 0 once σ
    is negligible (e.g. after 40 halvings).

    f, proj_z  functions of a (3n,) pose, as end_effectors_objective_and_gradient returns
    z, dz      (3n,) current pose and search direction
    max_step   the first σ to try
    returns    σ (a float: max_step · 2^-k), or 0.0 when no tried step lowers f
    """
    # BEGIN SOLUTION
    f0 = f(z)
    sigma = max_step
    for _ in range(41):
        if f(proj_z(z + sigma * dz)) < f0:
            return sigma
        sigma /= 2
    return 0.0
    # END SOLUTION


# %%
def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    """Minimise ``f`` within the joint limits by projected gradient descent.

    Repeat Δz = -grad_f(z), σ = line_search(f, proj_z, z, Δz, 10000), z ← proj_z(z + σ·Δz),
    for max_iters iterations (or until no step lowers f).

    f, grad_f, proj_z  functions of a (3n,) pose, as end_effectors_objective_and_gradient returns
    max_iters          number of iterations
    z                  (3n,) start pose in degrees
    returns            (3n,) numpy array: the final pose
    """
    # BEGIN SOLUTION
    z = np.array(z, dtype=float)
    for _ in range(max_iters):
        dz = -grad_f(z)
        sigma = line_search(f, proj_z, z, dz, 10000.0)
        if sigma == 0:
            break
        z = proj_z(z + sigma * dz)
    return z
    # END SOLUTION
