"""Case inputs: built from the recipes of ``assignment.toml`` and stored as plain arrays.

A case's inputs are a flat ``{name: ndarray}`` dict (an npz file), never pickled objects.  A
skeleton ``S`` is stored as ``S.parent``, ``S.rest_T``, ``S.length``, ``S.weight_index``, ``S.xzx``,
``S.xzx_min``, ``S.xzx_max``; a keyframe track as ``keyframes.t`` (K,) and ``keyframes.values`` (K, 3).

The recipe fields are listed (with their defaults) in :data:`kinlab.grading.spec.KEYS`; an
argument kinlab does not know (a new function's own argument) takes its literal value from the
case (``{ u = [1, 0, 0], angle = 30 }``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..kinematics import forward_kinematics, transformed_tips
from ..rigs.demo import demo_rig
from ..skeleton import Skeleton
from .spec import Case, FunctionSpec, SpecError

__all__ = ["SKELETON_FIELDS", "build_inputs", "decode_keyframes", "decode_skeleton", "encode_skeleton"]

SKELETON_FIELDS = ("parent", "rest_T", "length", "weight_index", "xzx", "xzx_min", "xzx_max")
_COMPOSITE = ("skeleton", "keyframes", "f", "grad_f", "proj_z")  # arguments rebuilt from several arrays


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


def build_inputs(spec: FunctionSpec, case: Case) -> dict[str, np.ndarray]:
    """The input arrays of one case, from its recipe (deterministic: seeded)."""
    r = case.recipe
    where = f"[functions.{spec.name}] case {case.name!r}"
    rng = np.random.default_rng(int(r.get("seed", 0)))
    scale = float(r.get("scale", 60.0))
    out: dict[str, Any] = {}
    rig = skel = None
    if "rig" in r:
        rig = demo_rig(r["rig"])
        skel = rig.skeleton
        pose = r.get("pose", "rest")
        if pose == "random":
            skel.xzx = _random_pose(skel, rng, scale)
        elif pose == "animation":
            skel.xzx = rig.animation.sample(float(r.get("time", 0.0)))
        elif pose != "rest":
            skel.xzx = np.asarray(pose, float)
        if r.get("shuffle"):
            skel = _shuffled(skel, rng)
        out.update(encode_skeleton(skel))
    needs_skel = {"skeleton", "V", "T", "W", "A", "b", "xb0", "z", "f", "grad_f", "proj_z"} & set(spec.args)
    if needs_skel and skel is None:
        raise SpecError(f'{where}: arguments {sorted(needs_skel)} need a rig; add rig = "robot-arm" (or another)')
    if "xzx" in spec.args:
        x = r.get("xzx", "random")
        out["xzx"] = rng.uniform(-180, 180, 3) if x == "random" else np.asarray(x, float)
    if "keyframes" in spec.args:
        k = r.get("keyframes", "random")
        if k == "random":
            n = int(r.get("n_keys", 4))
            times = rng.uniform(-1, 1) + np.cumsum(rng.uniform(0.3, 2.0, n))
            keys = np.column_stack([times, rng.uniform(-90, 90, (n, 3))])
        else:
            keys = np.asarray(k, float)
        out["keyframes.t"], out["keyframes.values"] = keys[:, 0], keys[:, 1:]
        t = r.get("t", "random")
        out["t"] = np.float64(rng.uniform(keys[0, 0] - 0.3, keys[-1, 0] + 0.3) if t == "random" else t)
    if "b" in spec.args or "xb0" in spec.args or "f" in spec.args:
        b = r.get("b", "ik")
        b = rig.ik_bones if b == "ik" else range(skel.n_bones) if b == "all" else b
        out["b"] = np.asarray(list(b), np.int64)
    if "V" in spec.args:
        stride = int(r.get("vertex_stride", 1))
        out["V"] = rig.vertices[::stride]
        W = rig.weights[::stride]
        if r.get("weights", "rig") == "random":
            W = rng.uniform(0, 1, W.shape) ** 4
            W /= W.sum(axis=1, keepdims=True)
        out["W"] = W
        out["T"] = forward_kinematics(skel)
    if "A" in spec.args:
        A = r.get("A", "random")
        out["A"] = _random_pose(skel, rng, scale).ravel() if A == "random" else np.asarray(A, float)
    if "xb0" in spec.args or "f" in spec.args:
        goal = skel.at(_random_pose(skel, np.random.default_rng(int(r.get("goal_seed", 1))), scale))
        out["xb0"] = transformed_tips(goal, out["b"])
    if "z" in spec.args:
        z = r.get("z", "random")
        n3 = 3 * skel.n_bones
        out["z"] = np.zeros(n3) if z == "rest" else _random_pose(skel, rng, scale).ravel() if z == "random" else z
        out["z"] = np.asarray(out["z"], float)
    if "dz" in spec.args:
        from .. import end_effectors_objective_and_gradient

        _, grad_f, _ = end_effectors_objective_and_gradient(skel, out["b"], out["xb0"])
        sign = {"descent": -1.0, "ascent": 1.0}[r.get("dz", "descent")]
        out["dz"] = sign * grad_f(out["z"])
    for name, default in (("max_step", 10000.0), ("max_iters", 50)):
        if name in spec.args:
            out[name] = np.asarray(r.get(name, default))
    for name in spec.args:  # arguments kinlab does not know: literal values from the case
        if name in out or name in _COMPOSITE:
            continue
        if name not in r:
            raise SpecError(f"{where}: no value for argument {name!r}; add {name} = <literal value> to the case")
        try:
            out[name] = np.asarray(r[name])
        except ValueError:  # a ragged list
            out[name] = np.empty(0, object)
        if out[name].dtype == object:
            raise SpecError(f"{where}: {name} = {r[name]!r}; expected a number, a string or a rectangular list")
    if spec.returns == "objective":
        m = int(r.get("probes", 4))
        out["probes"] = np.stack([_random_pose(skel, rng, 120.0, clip=False).ravel() for _ in range(m)])
    return {k: np.asarray(v) for k, v in out.items()}
