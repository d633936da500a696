"""Inverse kinematics: the kinematic Jacobian, the lecture's projected gradient descent, and a
fast bounded solver."""

from .jacobian import kinematics_jacobian
from .solver import IKResult, solve_ik, solve_ik_batch
from .textbook import end_effectors_objective_and_gradient, line_search, projected_gradient_descent

__all__ = [
    "kinematics_jacobian",
    "end_effectors_objective_and_gradient", "line_search", "projected_gradient_descent",
    "solve_ik", "solve_ik_batch", "IKResult",
]  # fmt: skip
