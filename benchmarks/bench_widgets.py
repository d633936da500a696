"""Widget latency: slider change -> new picture, in the kernel and in a real browser.

    python benchmarks/bench_widgets.py            # kernel figures (20k-vertex skinned mesh, 800x600)
    python benchmarks/bench_widgets.py --browser  # also run tests/test_browser.py and summarise it

Prints Markdown for benchmarks/RESULTS.md.  Baselines measured in the same run: an empty scene
(the fixed cost of a render + read-back + JPEG) and the same mesh at 400x300.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import kinlab as kl  # noqa: E402
from kinlab.rigs.demo import tube_mesh  # noqa: E402


def big_finger(n_around: int = 100, n_along: int = 200) -> kl.Rig:
    """The finger rig with a 20 002-vertex tube and envelope weights."""
    rig = kl.demo_rig("finger")
    V, F = tube_mesh([0, 0, 0], [1.0, 0, 0], 0.08, n_around=n_around, n_along=n_along, taper=0.6)
    W = kl.automatic_weights(V, F, rig.skeleton, method="envelope")
    return kl.Rig(rig.skeleton, V, F, W, rig.animation, ik_bones=[3], name="finger-20k")


def stats(ms: list[float]) -> str:
    a = np.array(ms)
    return f"median {np.median(a):.1f} ms, p90 {np.percentile(a, 90):.1f} ms (n = {a.size})"


def kernel(rig: kl.Rig, size: tuple[int, int], n: int = 40) -> dict[str, list[float]]:
    """Slider set -> picture in the Image widget, one change at a time (each waited for)."""
    w = kl.PoseWidget(rig, size=size)
    try:
        w.wait()
        slider = next(s for s in w.sliders if not s.disabled)
        values = np.linspace(slider.min, slider.max, n)
        total = []
        for v in values:
            t0 = time.perf_counter()
            slider.value = float(v)
            w.wait()
            total.append(1000 * (time.perf_counter() - t0))
        # the parts, on a Scene of the same rig and size (same thread)
        parts = {"skinning + normals": [], "render + read-back": [], "JPEG encode": []}
        scene = kl.viz.Scene(rig, window_size=size, cell_owned=False)
        poses = rig.animation.sample(np.linspace(0, 2, n))
        from io import BytesIO

        from PIL import Image

        for pose in poses:
            t0 = time.perf_counter()
            scene.update(pose)
            t1 = time.perf_counter()
            img = scene.image()
            t2 = time.perf_counter()
            Image.fromarray(img).save(BytesIO(), format="JPEG", quality=85)
            t3 = time.perf_counter()
            parts["skinning + normals"].append(1000 * (t1 - t0))
            parts["render + read-back"].append(1000 * (t2 - t1))
            parts["JPEG encode"].append(1000 * (t3 - t2))
        scene.close()
        return {"slider -> picture": total, **parts}
    finally:
        w.close()


def empty_scene(size: tuple[int, int], n: int = 40) -> list[float]:
    rig = kl.Rig(kl.demo_rig("finger").skeleton, name="bones only")
    with kl.viz.Scene(rig, window_size=size, skeleton=False, cell_owned=False) as scene:
        out = []
        for _ in range(n):
            t0 = time.perf_counter()
            scene.encode("jpeg")
            out.append(1000 * (time.perf_counter() - t0))
    return out


def browser() -> dict[str, list[float]]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "latency.json"
        env = dict(os.environ, KINLAB_BROWSER_RESULTS=str(out))
        subprocess.run(
            [sys.executable, "-m", "pytest", "-q", str(ROOT / "tests" / "test_browser.py")], env=env, check=True
        )
        return json.loads(out.read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--browser", action="store_true", help="also measure in chromium via tests/test_browser.py")
    args = parser.parse_args()
    rig = big_finger()
    print(f"mesh: {len(rig.vertices)} vertices, {len(rig.faces)} faces, {rig.skeleton.n_bones} bones (LBS, smooth)\n")
    print("| measured | 800x600 | 400x300 |\n| --- | --- | --- |")
    big, small = kernel(rig, (800, 600)), kernel(rig, (400, 300))
    for key in big:
        print(f"| {key} | {stats(big[key])} | {stats(small[key])} |")
    base = [stats(empty_scene(size)) for size in ((800, 600), (400, 300))]
    print(f"| baseline: empty scene, render + JPEG | {base[0]} | {base[1]} |")
    if args.browser:
        print("\n| notebook#widget | key press -> new picture loaded in chromium |\n| --- | --- |")
        for key, ms in sorted(browser().items()):
            print(f"| {key} | {stats(ms)} |")


if __name__ == "__main__":
    main()
