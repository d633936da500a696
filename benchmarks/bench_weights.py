"""Skinning-weights benchmark: speed of heat/envelope weights, and their quality on the course rigs.

    python benchmarks/bench_weights.py            (from the repository root; prints Markdown)

Speed: a procedural 20-bone creature (one tube per bone, ~15k vertices, parts overlapping at
the joints like the course robot arm).  Quality: on each course rig in ../shared/data/course-rigs
(skipped when absent), automatic weights against the rig's own .dmat weights: per-vertex argmax
agreement, mean absolute weight difference, and the LBS vertex error under random poses within
the joint limits relative to the mesh's bounding-box diagonal.
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import kinlab as kl  # noqa: E402

COURSE_RIGS = ROOT.parent / "shared" / "data" / "course-rigs"


def creature(n_around: int = 30, n_along: int = 25) -> tuple[np.ndarray, np.ndarray, kl.Skeleton]:
    """A 4-bone spine with four bent 4-bone limbs (20 bones), one closed tube per bone."""
    spine = np.array([[0, 0, 0], [0, 0.3, 0], [0, 0.6, 0.05], [0, 0.9, 0.05], [0, 1.2, 0]])
    joints, edges = [*spine], [(i, i + 1) for i in range(4)]
    for root, side, drop in [(1, 1, -1), (1, -1, -1), (3, 1, 1), (3, -1, 1)]:
        prev = root
        for k in range(4):  # each limb bends a little more at every joint
            angle = np.radians(15 + 20 * k) * drop
            step = 0.25 * np.array([side * np.cos(angle), np.sin(angle), 0.05 * k])
            joints.append(joints[prev] + step)
            edges.append((prev, len(joints) - 1))
            prev = len(joints) - 1
    joints = np.array(joints)
    skel = kl.Skeleton.from_joints(joints, edges)
    parts = [kl.tube_mesh(joints[a], joints[b], 0.06, n_around=n_around, n_along=n_along) for a, b in edges]
    V = np.vstack([p[0] for p in parts])
    F = np.vstack([p[1] + i * len(parts[0][0]) for i, p in enumerate(parts)])
    return V, F, skel


def best_time(fn, repeat: int = 3) -> tuple[float, float]:
    """Best wall-clock and best CPU seconds of ``repeat`` calls."""
    wall, cpu = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def lbs_error(rig: kl.Rig, W: np.ndarray, poses: np.ndarray) -> tuple[float, float]:
    """Mean and max distance between LBS with W and with the rig's weights, over poses, / bbox diagonal."""
    diag = np.linalg.norm(np.ptp(rig.vertices, axis=0))
    errors = []
    for pose in poses:
        T = kl.forward_kinematics(rig.skeleton, pose)
        ref = kl.linear_blend_skinning(rig.vertices, rig.skeleton, T, rig.weights, check=False)
        got = kl.linear_blend_skinning(rig.vertices, rig.skeleton, T, W, check=False)
        errors.append(np.linalg.norm(got - ref, axis=1))
    errors = np.concatenate(errors) / diag
    return float(errors.mean()), float(errors.max())


def speed_section() -> list[str]:
    V, F, skel = creature()
    lines = [
        f"Procedural creature: {len(V)} vertices, {len(F)} faces, {skel.n_weights} bones (20 overlapping tubes).",
        "",
        "| method | wall s (best of 3) | CPU s (best of 3) | target |",
        "|---|---|---|---|",
    ]
    for method in ("heat", "envelope"):
        wall, cpu = best_time(lambda m=method: kl.automatic_weights(V, F, skel, m))
        target = ("≤ 3 s: met" if wall <= 3 else "≤ 3 s: NOT met") if method == "heat" else "baseline"
        lines.append(f"| {method} | {wall:.2f} | {cpu:.2f} | {target} |")
    vis_off = best_time(lambda: kl.automatic_weights(V, F, skel, visibility=False))
    lines.append(f"| heat, visibility=False | {vis_off[0]:.2f} | {vis_off[1]:.2f} | (cost of the ray tests) |")
    return lines


def quality_section() -> list[str]:
    paths = sorted(COURSE_RIGS.glob("*.json")) if COURSE_RIGS.is_dir() else []
    if not paths:
        return [f"Course rigs not found at {COURSE_RIGS}: quality figures skipped."]
    lines = [
        "| rig | vertices | method | argmax agreement | mean abs weight diff | LBS error mean / max (of bbox diag) "
        "| wall s |",
        "|---|---|---|---|---|---|---|",
    ]
    notes = []
    rng = np.random.default_rng(0)
    for path in paths:
        rig = kl.read_rig(path)
        skel = rig.skeleton
        lo, hi = np.clip(skel.xzx_min, -180, 180), np.clip(skel.xzx_max, -180, 180)
        poses = rng.uniform(lo, hi, (20, skel.n_bones, 3))
        for method in ("heat", "envelope"):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", kl.KinlabWarning)
                t0 = time.perf_counter()
                W = kl.automatic_weights(rig.vertices, rig.faces, skel, method)
                wall = time.perf_counter() - t0
            agree = np.mean(W.argmax(axis=1) == rig.weights.argmax(axis=1))
            mad = np.abs(W - rig.weights).mean()
            mean, worst = lbs_error(rig, W, poses)
            lines.append(
                f"| {path.stem} | {len(rig.vertices)} | {method} | {agree:.1%} | {mad:.4f} | {mean:.2%} / {worst:.1%} "
                f"| {wall:.2f} |"
            )
            notes += [f'- {path.stem}, {method}: warned "{w.message}"' for w in caught]
    return [*lines, "", *notes]


def main() -> None:
    load = os.getloadavg()[0]
    print(f"### Speed ({os.cpu_count()} CPUs, 1-minute load average {load:.1f} at the start)")
    print("\n".join(speed_section()))
    print("\n### Quality against the course rigs' .dmat weights (20 random poses within the joint limits)")
    print("\n".join(quality_section()))


if __name__ == "__main__":
    main()
