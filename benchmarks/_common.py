"""Shared benchmark helpers: interleaved timing, machine description, markdown tables."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a source tree: kinlab is not installed
    sys.path.insert(0, str(ROOT))


# The clock every benchmark reads.  ``run.py --cpu-time`` switches it to this process's CPU time,
# which other processes' load cannot inflate (with single-threaded BLAS it equals the wall time of
# an idle machine; with threaded BLAS it would add up the threads).
CLOCK = {"now": time.perf_counter, "name": "wall-clock time (time.perf_counter)"}


def use_cpu_time() -> None:
    CLOCK.update(now=time.process_time, name="CPU time of the benchmark process (time.process_time)")


def now() -> float:
    return CLOCK["now"]()


@dataclass
class Timing:
    name: str
    seconds: list[float] = field(default_factory=list)  # per call, one entry per round

    @property
    def median(self) -> float:
        return float(np.median(self.seconds))

    @property
    def p90(self) -> float:
        return float(np.percentile(self.seconds, 90))


def compare(cands: dict[str, Callable[[], object]], repeats: int = 15, sample_s: float = 0.004) -> dict[str, Timing]:
    """Time candidates side by side: rounds that call each once in turn (the machine is noisy).

    Each sample repeats a fast candidate enough times to last ~``sample_s``; a candidate slower than
    ~1 s per call runs in fewer rounds.  Returns per-call timings per candidate.
    """
    loops = {}
    for name, f in cands.items():  # warm up and calibrate
        t0 = now()
        f()
        dt = now() - t0
        loops[name] = max(1, int(sample_s / max(dt, 1e-9)))
    out = {name: Timing(name) for name in cands}
    names = list(cands)
    for r in range(repeats):
        for name in names[r % len(names) :] + names[: r % len(names)]:  # rotate who goes first
            t = out[name]
            if r >= 3 and sum(t.seconds) > 20.0:  # a slow peer: enough samples
                continue
            k = loops[name]
            t0 = now()
            for _ in range(k):
                cands[name]()
            t.seconds.append((now() - t0) / k)
    return out


def fmt_time(s: float) -> str:
    if s < 1e-3:
        return f"{s * 1e6:.1f} µs"
    if s < 1.0:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"


def table(header: list[str], rows: list[list[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


@dataclass
class Target:
    what: str
    value: float
    goal: str
    met: bool

    def row(self) -> list[object]:
        return [self.what, f"{self.value:.3g}", self.goal, "met" if self.met else "**not met**"]


@dataclass
class Section:
    title: str
    body: list[str] = field(default_factory=list)
    targets: list[Target] = field(default_factory=list)

    def markdown(self) -> str:
        """The body and the targets table (``run.py`` adds the ``## title`` heading and the run's details)."""
        parts = list(self.body)
        if self.targets:
            parts.append(table(["target", "measured", "goal", ""], [t.row() for t in self.targets]))
        return "\n\n".join(parts)


def machine() -> str:
    """``lscpu`` head, core count, BLAS and OpenBLAS environment, library versions."""

    def run(cmd: list[str]) -> str:
        try:
            return subprocess.run(cmd, capture_output=True, text=True, check=False).stdout.strip()
        except OSError:
            return "(unavailable)"

    lscpu = "\n".join(
        line
        for line in run(["lscpu"]).splitlines()
        if line.split(":")[0].strip()
        in {"Architecture", "CPU(s)", "Model name", "Thread(s) per core", "L2 cache", "L3 cache"}
    )
    env = {k: v for k, v in os.environ.items() if k.startswith(("OPENBLAS", "OMP_", "MKL_"))}
    try:
        from threadpoolctl import threadpool_info

        blas = "; ".join(
            f"{i['internal_api']} {i['version']} {i['architecture']} threads={i['num_threads']}"
            for i in threadpool_info()
        )
    except ImportError:
        blas = "(threadpoolctl not installed)"
    return "\n".join(
        [
            "```",
            lscpu,
            f"nproc: {run(['nproc'])}",
            f"python {platform.python_version()}, numpy {np.__version__}",
            f"BLAS: {blas}",
            f"BLAS/OpenMP environment: {env or 'none set'}",
            f"load average at start: {os.getloadavg()}",
            "```",
        ]
    )
