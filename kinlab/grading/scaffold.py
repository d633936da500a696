"""``kinlab assignment new NAME``: a small working assignment to start from.

It grades one of kinlab's functions (``euler_angles_to_transform``, reference ``kinlab``) and one
function of the instructor's own (``rotate_about_z``, reference ``"solution"``, cases with literal
arguments), with public and hidden cases; it builds as written and its solution scores 100.
"""

from __future__ import annotations

from pathlib import Path

from .spec import SpecError

__all__ = ["new_assignment"]

_TOML = """# {name}: what is graded, how, and on which cases (`kinlab assignment keys` lists every key).
# Edit, then run `kinlab assignment build {name}`.

[assignment]
name = "{name}"
title = "{name}"
solution = "solution/{name}.py"
template = "{name}.py"
hidden_cases = "hidden/cases.toml"

[functions.euler_angles_to_transform]
points = 50
args = ["xzx"]        # kinlab's argument name: cases give its value (or "random" with a seed)
forbidden = ["kinlab.rotations.euler_angles_to_rotation"]
cases = [
    {{ name = "bend 90 degrees", xzx = [0, 90, 0] }},
    {{ name = "random angles", xzx = "random", seed = 1 }},
]

[functions.rotate_about_z]
points = 50
args = ["points", "degrees"]   # the function's own arguments: literal values in each case
reference = "solution"         # expected outputs come from the solution below
cases = [
    {{ name = "quarter turn", points = [[1, 0, 0], [0, 2, 0]], degrees = 90 }},
    {{ name = "a point on the axis", points = [[0, 0, 3]], degrees = 33 }},
]
"""

_HIDDEN = """# Hidden cases: only the autograder bundle holds them; keep this folder private.

[functions.euler_angles_to_transform]
cases = [{ name = "hidden: random angles", xzx = "random", seed = 101 }]

[functions.rotate_about_z]
cases = [{ name = "hidden: negative angle", points = [[1, 2, 3], [-4, 5, 0.5]], degrees = -135 }]
"""

_SOLUTION = '''# %% [markdown]
# # {name}
#
# Angles are in **degrees**.  Test your work with `kinlab check {name}.py`.

# %%
import numpy as np

import kinlab as kl


# %%
def euler_angles_to_transform(xzx):
    """Twist-bend-twist rotation ``Rx(θ3) · Rz(θ2) · Rx(θ1)`` as a homogeneous transform.

    xzx      (3,) angles (θ1, θ2, θ3) in degrees
    returns  (4, 4) numpy array with zero translation
    """
    # BEGIN SOLUTION
    def rx(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])

    t1, t2, t3 = np.deg2rad(xzx)
    c2, s2 = np.cos(t2), np.sin(t2)
    T = np.eye(4)
    T[:3, :3] = rx(t3) @ np.array([[c2, -s2, 0], [s2, c2, 0], [0, 0, 1]]) @ rx(t1)
    return T
    # END SOLUTION


# %%
def rotate_about_z(points, degrees):
    """Points rotated counter-clockwise (seen from +z) about the z axis.

    points   (k, 3) positions
    degrees  the angle in degrees
    returns  (k, 3) numpy array
    """
    # BEGIN SOLUTION
    c, s = np.cos(np.deg2rad(degrees)), np.sin(np.deg2rad(degrees))
    return np.asarray(points, float) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
    # END SOLUTION
'''


def new_assignment(folder: str | Path) -> Path:
    """Write a new assignment into ``folder`` (its name is the assignment's); returns the folder."""
    folder = Path(folder)
    name = folder.name
    if not name.isidentifier():
        raise SpecError(f"assignment name {name!r}: expected a Python identifier (letters, digits, _)")
    if folder.exists() and any(folder.iterdir()):
        raise SpecError(f"{folder} exists and is not empty; choose a new folder")
    (folder / "solution").mkdir(parents=True, exist_ok=True)
    (folder / "hidden").mkdir(exist_ok=True)
    (folder / "assignment.toml").write_text(_TOML.format(name=name))
    (folder / "hidden" / "cases.toml").write_text(_HIDDEN)
    (folder / "solution" / f"{name}.py").write_text(_SOLUTION.format(name=name))
    return folder
