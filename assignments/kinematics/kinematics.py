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
    raise NotImplementedError("euler_angles_to_transform: write your solution here")


# %%
def forward_kinematics(skeleton):
    """Posed transforms of every bone, from ``skeleton.xzx``.

    T[i] = T[parent[i]] · rest_T[i] · R(xzx[i]) · rest_T[i]⁻¹, with T = identity above a root.

    skeleton  a kinlab.Skeleton, posed by skeleton.xzx ((n, 3) degrees)
    returns   (n, 4, 4) numpy array of rest-to-posed transforms
    """
    # HINT: a parent may come after its child in the list: compute T[parent] first (recursion
    # with memoisation, or skeleton.order, which lists parents before children).
    raise NotImplementedError("forward_kinematics: write your solution here")


# %%
def transformed_tips(skeleton, b):
    """Posed tip positions of the bones ``b``.

    skeleton  a kinlab.Skeleton, posed by skeleton.xzx (degrees)
    b         (k,) bone indices
    returns   (3k,) numpy array [x0 y0 z0 x1 y1 z1 ...]
    """
    # HINT: the tip of bone i is T[i] · rest_T[i] · (length[i], 0, 0, 1).
    raise NotImplementedError("transformed_tips: write your solution here")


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
    raise NotImplementedError("catmull_rom_interpolation: write your solution here")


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
    raise NotImplementedError("linear_blend_skinning: write your solution here")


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
    raise NotImplementedError("copy_skeleton_at: write your solution here")


# %%
def kinematics_jacobian(skeleton, b):
    """Kinematic Jacobian ``J = dx/da`` of the tips of bones ``b`` by finite differences.

    skeleton  a kinlab.Skeleton, linearised at its pose skeleton.xzx (degrees)
    b         (k,) bone indices
    returns   (3k, 3n) numpy array, J[3k+c, 3j+d] = ∂x_bk,c / ∂a_j,d per degree
    """
    # HINT: perturb one angle at a time by h = 1e-7 degrees (copy_skeleton_at, transformed_tips).
    raise NotImplementedError("kinematics_jacobian: write your solution here")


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
    raise NotImplementedError("end_effectors_objective_and_gradient: write your solution here")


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
    raise NotImplementedError("line_search: write your solution here")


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
    raise NotImplementedError("projected_gradient_descent: write your solution here")
