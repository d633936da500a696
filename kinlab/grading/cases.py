"""Case inputs: built from the recipes of ``assignment.toml`` and stored as plain arrays.

A case's inputs are a flat ``{name: ndarray}`` dict (an npz file), never pickled objects.  A
skeleton ``S`` is stored as ``S.parent``, ``S.rest_T``, ``S.length``, ``S.weight_index``, ``S.xzx``,
``S.xzx_min``, ``S.xzx_max``; a keyframe track as ``keyframes.t`` (K,) and ``keyframes.values`` (K, 3).

The recipe fields and their defaults are those of :data:`kinlab.grading.spec.KEYS`; an
argument kinlab does not know (a new function's own argument) takes its literal value from the
case (``{ u = [1, 0, 0], angle = 30 }``).
"""

from __future__ import annotations

import difflib
from typing import Any

import numpy as np

from ..kinematics import forward_kinematics, transformed_tips
from ..rigs.demo import demo_rig
from ..skeleton import Skeleton
from .spec import ARGUMENTS, KEYS, Case, FunctionSpec, SpecError

__all__ = ["SKELETON_FIELDS", "build_inputs", "decode_keyframes", "decode_skeleton", "encode_skeleton"]

SKELETON_FIELDS = ("parent", "rest_T", "length", "weight_index", "xzx", "xzx_min", "xzx_max")
_NEEDS_RIG = {a.name for a in ARGUMENTS.values() if a.rig}


def encode_skeleton(skel: Skeleton, prefix: str = "skeleton") -> dict[str, np.ndarray]:
    return {f"{prefix}.{k}": np.array(getattr(skel, k)) for k in SKELETON_FIELDS}


def decode_skeleton(inputs: dict[str, np.ndarray], prefix: str = "skeleton") -> Skeleton:
    return Skeleton(**{k: inputs[f"{prefix}.{k}"] for k in SKELETON_FIELDS})


def decode_keyframes(inputs: dict[str, np.ndarray]) -> list[tuple[float, np.ndarray]]:
    return [(float(t), v.copy()) for t, v in zip(inputs["keyframes.t"], inputs["keyframes.values"], strict=True)]


def _random_pose(skel: Skeleton, rng: np.random.Generator, scale: float, clip: bool = True) -> np.ndarray:
    """(n, 3) degrees: uniform within the joint limits, ±scale where a limit is infinite."""
    lo = np.where(np.isfinite(skel.xzx_min), skel.xzx_min, -scale) if clip else np.full_like(skel.xzx_min, -scale)
    hi = np.where(np.isfinite(skel.xzx_max), skel.xzx_max, scale) if clip else np.full_like(skel.xzx_max, scale)
    return rng.uniform(lo, hi)


def _shuffled(skel: Skeleton, rng: np.random.Generator) -> Skeleton:
    """The same skeleton with its bones listed in a random order (parents often after children)."""
    perm = rng.permutation(skel.n_bones)  # new bone k is old bone perm[k]
    new_of_old = np.argsort(perm)
    parent = np.where(skel.parent[perm] >= 0, new_of_old[np.maximum(skel.parent[perm], 0)], -1)
    return Skeleton(
        parent, skel.rest_T[perm], skel.length[perm], skel.weight_index[perm], skel.xzx[perm],
        skel.xzx_min[perm], skel.xzx_max[perm], [skel.names[i] for i in perm],
    )  # fmt: skip


def _field(recipe: dict[str, Any], name: str) -> Any:
    """A recipe field, or its default from the spec's table."""
    return recipe.get(name, KEYS["case"][name].default)


def _skeleton_of(recipe: dict[str, Any], rng: np.random.Generator, scale: float) -> tuple[Any, Skeleton]:
    """The case's rig and its skeleton, posed and maybe shuffled as the recipe says."""
    rig = demo_rig(recipe["rig"])
    skel = rig.skeleton
    pose = _field(recipe, "pose")
    if pose == "random":
        skel.xzx = _random_pose(skel, rng, scale, clip=_field(recipe, "within_limits"))
    elif pose == "animation":
        skel.xzx = rig.animation.sample(float(_field(recipe, "time")))
    elif pose != "rest":
        skel.xzx = np.asarray(pose, float)
    if _field(recipe, "shuffle"):
        skel = _shuffled(skel, rng)
    return rig, skel


def _keyframes(recipe: dict[str, Any], rng: np.random.Generator) -> dict[str, np.ndarray]:
    k = _field(recipe, "keyframes")
    if k == "random":
        n = int(_field(recipe, "n_keys"))
        times = rng.uniform(-1, 1) + np.cumsum(rng.uniform(0.3, 2.0, n))
        keys = np.column_stack([times, rng.uniform(-90, 90, (n, 3))])
    else:
        keys = np.asarray(k, float)
    t = _field(recipe, "t")
    t = rng.uniform(keys[0, 0] - 0.3, keys[-1, 0] + 0.3) if t == "random" else t
    return {"keyframes.t": keys[:, 0], "keyframes.values": keys[:, 1:], "t": np.float64(t)}


def _mesh(recipe: dict[str, Any], rig: Any, skel: Skeleton, rng: np.random.Generator) -> dict[str, np.ndarray]:
    stride = int(_field(recipe, "vertex_stride"))
    W = rig.weights[::stride]
    if _field(recipe, "weights") == "random":
        W = rng.uniform(0, 1, W.shape) ** 4
        W /= W.sum(axis=1, keepdims=True)
    return {"V": rig.vertices[::stride], "W": W, "T": forward_kinematics(skel)}


def _ik(recipe, args, rig, skel, rng, scale, out) -> None:
    """The IK arguments (b, A, xb0, z, dz), in this order: each may use the ones before."""
    if {"b", "xb0", "f"} & args:
        b = _field(recipe, "b")
        b = rig.ik_bones if b == "ik" else range(skel.n_bones) if b == "all" else b
        out["b"] = np.asarray(list(b), np.int64)
    if "A" in args:
        A = _field(recipe, "A")
        out["A"] = _random_pose(skel, rng, scale).ravel() if A == "random" else np.asarray(A, float)
    if {"xb0", "f"} & args:
        goal = skel.at(_random_pose(skel, np.random.default_rng(int(_field(recipe, "goal_seed"))), scale))
        out["xb0"] = transformed_tips(goal, out["b"])
    if "z" in args:
        z = _field(recipe, "z")
        z = (
            np.zeros(3 * skel.n_bones)
            if z == "rest"
            else _random_pose(skel, rng, scale).ravel()
            if z == "random"
            else z
        )
        out["z"] = np.asarray(z, float)
    if "dz" in args:
        from .. import end_effectors_objective_and_gradient

        _, grad_f, _ = end_effectors_objective_and_gradient(skel, out["b"], out["xb0"])
        out["dz"] = {"descent": -1.0, "ascent": 1.0}[_field(recipe, "dz")] * grad_f(out["z"])


def _literals(recipe: dict[str, Any], args: tuple[str, ...], out: dict[str, Any], where: str) -> None:
    """Arguments kinlab does not know: literal values from the case."""
    for name in args:
        if name in out or (name in ARGUMENTS and ARGUMENTS[name].composite):
            continue
        if name not in recipe:
            close = difflib.get_close_matches(name, list(ARGUMENTS), n=1)
            hint = f"did you mean {close[0]!r} (an argument kinlab builds)? If not, " if close else ""
            raise SpecError(f"{where}: no value for argument {name!r}; {hint}add {name} = <literal value> to the case")
        try:
            out[name] = np.asarray(recipe[name])
        except ValueError:  # a ragged list
            out[name] = np.empty(0, object)
        if out[name].dtype == object:
            raise SpecError(f"{where}: {name} = {recipe[name]!r}; expected a number, a string or a rectangular list")


def build_inputs(spec: FunctionSpec, case: Case) -> dict[str, np.ndarray]:
    """The input arrays of one case, from its recipe (deterministic: seeded)."""
    r = case.recipe
    where = f"[functions.{spec.name}] case {case.name!r}"
    rng = np.random.default_rng(int(_field(r, "seed")))
    scale = float(_field(r, "scale"))
    args = set(spec.args)
    out: dict[str, Any] = {}
    rig = skel = None
    if "rig" in r:
        rig, skel = _skeleton_of(r, rng, scale)
        out.update(encode_skeleton(skel))
    needs_skel = _NEEDS_RIG & args
    if needs_skel and skel is None:
        raise SpecError(f'{where}: arguments {sorted(needs_skel)} need a rig; add rig = "robot-arm" (or another)')
    if "xzx" in args:
        x = _field(r, "xzx")
        out["xzx"] = rng.uniform(-180, 180, 3) if x == "random" else np.asarray(x, float)
    if "keyframes" in args:
        out.update(_keyframes(r, rng))
    if "V" in args:
        out.update(_mesh(r, rig, skel, rng))
    _ik(r, args, rig, skel, rng, scale, out)
    for name in ("max_step", "max_iters"):
        if name in args:
            out[name] = np.asarray(_field(r, name))
    _literals(r, spec.args, out, where)
    if spec.returns == "objective":
        probes = [_random_pose(skel, rng, 120.0, clip=False).ravel() for _ in range(int(_field(r, "probes")))]
        out["probes"] = np.stack(probes)
    return {k: np.asarray(v) for k, v in out.items()}
