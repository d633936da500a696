"""kinlab: character animation and kinematics for teaching.

Angles are in degrees everywhere.  Conventions (twist-bend-twist Euler angles, canonical bones
along +x, forward kinematics, skinning, Catmull-Rom keys) are the course's, stated in the README's
Conventions section.
"""

from __future__ import annotations

from .animation import INTERPOLATIONS, Animation
from .errors import (
    KeyframeError,
    KinlabError,
    KinlabTypeError,
    KinlabValueError,
    KinlabWarning,
    RigFileError,
    ShapeError,
    SkeletonError,
    WeightsError,
)
from .ik import (
    IKResult,
    end_effectors_objective_and_gradient,
    kinematics_jacobian,
    line_search,
    projected_gradient_descent,
    solve_ik,
    solve_ik_batch,
)
from .kinematics import forward_kinematics, tails, tips, transformed_tips
from .rig import Rig
from .rigs import demo_rig, demo_rigs, read_dmat, read_mesh, read_rig, tube_mesh, write_dmat, write_mesh, write_rig
from .rotations import (
    axis_rotation,
    euler_angles_to_rotation,
    euler_angles_to_transform,
    quaternion_multiply,
    quaternion_to_rotation,
    rotation_to_quaternion,
)
from .skeleton import Skeleton, copy_skeleton_at, rest_transform
from .skinning import (
    SkinBinding,
    check_weights,
    dual_quaternion_skinning,
    lbs_matrix,
    linear_blend_skinning,
    rigid_skinning,
    stack_transforms,
)
from .splines import (
    catmull_rom_interpolation,
    ease_in,
    ease_in_out,
    ease_out,
    linear_interpolation,
    smoothstep,
    tcb_interpolation,
)
from .weights import automatic_weights, bone_columns, cotangent_laplacian, normalize, paint, prune, smooth

__version__ = "0.1.0"

# The 3D views and notebook widgets need the `jupyter` extra (pyvista, ipywidgets); they load on
# first use (kl.viz.Scene, kl.widgets.PoseWidget, kl.PoseWidget) so `import kinlab` stays light.
_LAZY = {
    "viz": "notebook.viz", "widgets": "notebook.widgets",
    "Scene": "notebook.viz", "render_animation": "notebook.viz",
    "PoseWidget": "notebook.widgets", "TimelineWidget": "notebook.widgets", "IKWidget": "notebook.widgets",
    "WeightsWidget": "notebook.widgets",
}  # fmt: skip


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        module = importlib.import_module(f".{_LAZY[name]}", __name__)
        return module if _LAZY[name].endswith("." + name) else getattr(module, name)
    raise AttributeError(f"module 'kinlab' has no attribute {name!r}")


__all__ = [
    "__version__",
    # errors
    "KinlabError", "KinlabValueError", "KinlabTypeError", "ShapeError", "SkeletonError",
    "WeightsError", "KeyframeError", "RigFileError", "KinlabWarning",
    # rotations, skeletons, forward kinematics
    "axis_rotation", "euler_angles_to_rotation", "euler_angles_to_transform",
    "rotation_to_quaternion", "quaternion_to_rotation", "quaternion_multiply",
    "Skeleton", "rest_transform", "copy_skeleton_at",
    "forward_kinematics", "transformed_tips", "tips", "tails",
    # skinning
    "rigid_skinning", "linear_blend_skinning", "dual_quaternion_skinning", "lbs_matrix",
    "stack_transforms", "check_weights", "SkinBinding",
    # keyframes
    "linear_interpolation", "catmull_rom_interpolation", "tcb_interpolation",
    "ease_in", "ease_out", "ease_in_out", "smoothstep", "Animation", "INTERPOLATIONS",
    # rigs and files
    "Rig", "read_rig", "write_rig", "read_dmat", "write_dmat", "read_mesh", "write_mesh",
    "demo_rig", "demo_rigs", "tube_mesh",
    # inverse kinematics
    "kinematics_jacobian", "end_effectors_objective_and_gradient", "line_search", "projected_gradient_descent",
    "solve_ik", "solve_ik_batch", "IKResult",
    # skinning weights
    "automatic_weights", "bone_columns", "cotangent_laplacian", "normalize", "prune", "smooth", "paint",
]  # fmt: skip
