"""Grading speed: one full grading of a correct submission, and a batch of 40 with --jobs 2.

Run from the repository root:  python benchmarks/bench_grading.py
Targets: one grading <= 15 s wall, a batch of 40 submissions with --jobs 2 <= 5 min.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ASSIGNMENT = ROOT / "assignments" / "kinematics"
SOLUTION = (ASSIGNMENT / "solution" / "kinematics.py").read_text()
CORPUS = sorted((ROOT / "tests" / "submissions" / "correct").glob("*.*"))


def kinlab(*args: str) -> tuple[float, float]:
    """Wall seconds, and CPU seconds of the whole process tree (independent of other load)."""
    cpu0 = _children_cpu()
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "kinlab", *args], cwd=ROOT, check=True, capture_output=True)
    return time.perf_counter() - t0, _children_cpu() - cpu0


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main() -> None:
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "one.py").write_text(SOLUTION)
        singles = [kinlab("grade", str(tmp / "one.py"), "--assignment", str(ASSIGNMENT), "--results",
                          str(tmp / "r.json")) for _ in range(3)]  # fmt: skip
        subs = tmp / "subs"
        subs.mkdir()
        for i in range(40):  # 30 correct (the corpus, cycled), 5 with a bug, 5 that do not even parse
            if i < 30:
                src = CORPUS[i % len(CORPUS)]
                (subs / f"student{i:02d}{src.suffix}").write_bytes(src.read_bytes())
                continue
            src = SOLUTION.replace("sigma /= 2", "sigma /= 3") if i < 35 else "def broken(:\n" + SOLUTION
            (subs / f"student{i:02d}.py").write_text(src)
        batch = kinlab("grade-batch", str(subs), "--assignment", str(ASSIGNMENT), "--out", str(tmp / "out"),
                       "--jobs", "2")  # fmt: skip
        resume = kinlab("grade-batch", str(subs), "--assignment", str(ASSIGNMENT), "--out", str(tmp / "out"),
                        "--jobs", "2")  # fmt: skip
    wall, cpu = min(singles)
    print(f"load average before: {load[0]:.1f} on {os.cpu_count()} CPUs (other work on the machine slows wall times)")
    print(f"kinlab grade, correct submission (10 functions, 37 cases): {wall:.1f} s wall (best of 3), "
          f"{cpu:.1f} s CPU (target <= 15 s wall)")  # fmt: skip
    print(
        f"kinlab grade-batch, 40 submissions, --jobs 2: {batch[0]:.0f} s wall, {batch[1]:.0f} s CPU (target <= 300 s)"
    )
    print(f"kinlab grade-batch again (all finished, resumed): {resume[0]:.1f} s wall")


if __name__ == "__main__":
    main()
