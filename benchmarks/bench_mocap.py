"""Motion capture in, glTF out: read a 10,000-frame, 30-joint BVH; write a 100k-vertex, 30-bone,
300-frame .glb.

    python benchmarks/bench_mocap.py            # prints, and writes its section of RESULTS.md
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_mocap.py --cpu-time   # on a busy shared machine
    python benchmarks/run.py --only mocap       # the same section inside run.py's report

Baselines measured in the same run: ``np.loadtxt`` of the BVH's numbers alone (the parse that any
reader must do) and writing the .glb's vertex arrays as raw bytes (the I/O floor).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from _common import CLOCK, Section, Target, compare, fmt_time, machine, table, use_cpu_time

import kinlab as kl

RESULTS = Path(__file__).with_name("RESULTS.md")
BEGIN, END = "<!-- benchmarks/bench_mocap.py: begin -->", "<!-- benchmarks/bench_mocap.py: end -->"


def bvh_text(frames: int, joints: int = 30, seed: int = 0) -> str:
    """A CMU-like BVH: a chain-and-branches tree, ZYX rotations, 6 channels on the root."""
    rng = np.random.default_rng(seed)
    parent = [-1] + [int(rng.integers(max(0, k - 3), k)) for k in range(1, joints)]
    kids = [[c for c in range(joints) if parent[c] == j] for j in range(joints)]
    lines = ["HIERARCHY"]

    def write(j: int, depth: int) -> None:
        pad = "\t" * depth
        lines.extend([f"{pad}{'ROOT' if j == 0 else 'JOINT'} j{j}", pad + "{"])
        lines.append(f"{pad}\tOFFSET {' '.join(f'{v:.5f}' for v in rng.normal(size=3))}")
        chans = (
            "6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
            if j == 0
            else "3 Zrotation Yrotation Xrotation"
        )
        lines.append(f"{pad}\tCHANNELS {chans}")
        for c in kids[j]:
            write(c, depth + 1)
        if not kids[j]:
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET 0.00000 1.00000 0.00000", f"{pad}\t}}"])
        lines.append(pad + "}")

    write(0, 0)
    data = rng.uniform(-90, 90, (frames, 3 * joints + 3))
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: .0083333"]
    body = "\n".join(" ".join(f"{v:.4f}" for v in row) for row in data)
    return "\n".join(lines) + "\n" + body + "\n"


def big_rig(nv: int = 100_000, nb: int = 30, frames: int = 300, seed: int = 0) -> kl.Rig:
    """A 30-bone chain with a 100k-vertex tube, 4 influences per vertex, 300 frames at 30 fps."""
    rng = np.random.default_rng(seed)
    joints = np.column_stack([np.arange(nb + 1) * 0.1, np.zeros(nb + 1), np.zeros(nb + 1)])
    skel = kl.Skeleton.from_joints(joints)
    n_around = 100
    V, F = kl.tube_mesh(joints[0], joints[-1], 0.05, n_around=n_around, n_along=(nv - 2) // n_around)
    near = np.clip((V[:, 0] / 0.1).astype(int), 0, nb - 1)
    W = np.zeros((len(V), nb))
    for k in range(4):
        W[np.arange(len(V)), np.clip(near + k - 1, 0, nb - 1)] += rng.random(len(V)) + 0.1
    W /= W.sum(axis=1, keepdims=True)
    t = np.arange(frames) / 30
    anim = kl.Animation(nb, {b: (t, rng.uniform(-30, 30, (frames, 3))) for b in range(nb)}, interpolation="linear")
    return kl.Rig(skel, V, F, W, anim, name="bench")


def run(quick: bool = False) -> Section:
    frames = 2_000 if quick else 10_000
    sec = Section("Motion capture: BVH in, glTF out" + (" (quick)" if quick else ""))
    with tempfile.TemporaryDirectory() as tmp:
        bvh = Path(tmp) / "big.bvh"
        bvh.write_text(bvh_text(frames))
        numbers = bvh.read_text().split("Frame Time: .0083333\n", 1)[1]
        rig = big_rig(20_000 if quick else 100_000, frames=60 if quick else 300)
        glb = Path(tmp) / "big.glb"
        raw = Path(tmp) / "raw.bin"

        def raw_write() -> None:
            W = rig.weights
            top = np.argsort(-W, axis=1)[:, :4]
            raw.write_bytes(
                rig.vertices.astype(np.float32).tobytes()
                + top.astype(np.uint8).tobytes()
                + np.take_along_axis(W, top, axis=1).astype(np.float32).tobytes()
                + rig.faces.astype(np.uint32).tobytes()
            )

        times = compare(
            {
                "kl.read_bvh": lambda: kl.read_bvh(bvh),
                "np.loadtxt of the numbers only": lambda: np.loadtxt(numbers.splitlines()),
            },
            repeats=5,
        )
        times |= compare(
            {"kl.write_gltf (.glb)": lambda: kl.write_gltf(rig, glb), "raw bytes of the vertex arrays": raw_write},
            repeats=5,
        )
        size = glb.stat().st_size
    read, parse = times["kl.read_bvh"].median, times["np.loadtxt of the numbers only"].median
    write, floor = times["kl.write_gltf (.glb)"].median, times["raw bytes of the vertex arrays"].median
    sec.body.append(
        f"BVH: {frames:,} frames, 30 joints (93 channels, CMU-like ZYX rotations), random angles; the reader parses, "
        "checks every line's value count, converts to rest bones along +x and continuous twist-bend-twist angles "
        f"and builds the Animation. glTF: {len(rig.vertices):,} vertices, {len(rig.faces):,} triangles, 30 bones, "
        f"4 influences per vertex, {rig.animation.n_keys // 30} frames baked (file {size / 1e6:.1f} MB)."
    )
    sec.body.append(
        table(
            ["what", "median", "p90", "vs baseline"],
            [
                ["kl.read_bvh", fmt_time(read), fmt_time(times["kl.read_bvh"].p90), f"{read / parse:.2f}× np.loadtxt"],
                [
                    "np.loadtxt of the numbers only (baseline)",
                    fmt_time(parse),
                    fmt_time(times["np.loadtxt of the numbers only"].p90),
                    "1×",
                ],
                [
                    "kl.write_gltf (.glb)",
                    fmt_time(write),
                    fmt_time(times["kl.write_gltf (.glb)"].p90),
                    f"{write / floor:.1f}× raw bytes",
                ],
                [
                    "raw bytes of the vertex arrays (floor)",
                    fmt_time(floor),
                    fmt_time(times["raw bytes of the vertex arrays"].p90),
                    "1×",
                ],
            ],
        )
    )
    if not quick:
        sec.targets += [
            Target("read a 10,000-frame, 30-joint BVH (s)", read, "≤ 1 s", read <= 1.0),
            Target("write a 100k-vertex, 30-bone, 300-frame .glb (s)", write, "≤ 2 s", write <= 2.0),
        ]
    return sec


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="smaller problems; print only")
    p.add_argument("--cpu-time", action="store_true", help="time with this process's CPU time (immune to other load)")
    args = p.parse_args()
    if args.cpu_time:
        use_cpu_time()
    date = subprocess.run(["date", "-u"], capture_output=True, text=True, check=False).stdout.strip()
    sec = run(quick=args.quick)
    text = "\n\n".join(
        [
            "## Motion capture and glTF (`benchmarks/bench_mocap.py`)",
            f"Measured {date} with `{' '.join(['python', 'benchmarks/bench_mocap.py', *sys.argv[1:]])}` from the "
            f"repository root, timed by {CLOCK['name']}. Machine:",
            machine(),
            sec.markdown(),
        ]
    )
    print(text)
    if not args.quick:
        old = RESULTS.read_text()
        block = f"{BEGIN}\n{text}\n{END}"
        new = (
            old[: old.index(BEGIN)] + block + old[old.index(END) + len(END) :]
            if BEGIN in old
            else old.rstrip("\n") + "\n\n" + block + "\n"
        )
        RESULTS.write_text(new)
        print(f"\nwrote {RESULTS}", file=sys.stderr)


if __name__ == "__main__":
    main()
