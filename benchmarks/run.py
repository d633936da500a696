"""kinlab's benchmark suite: LBS, FK and IK against plain numpy and peer libraries.

    python benchmarks/run.py            # everything (~5-10 min on 2 cores); replaces each suite's section of RESULTS.md
    python benchmarks/run.py --quick    # smaller problems, prints only
    python benchmarks/run.py --only lbs fk
    python benchmarks/run.py --blas-threads 1 --cpu-time   # on a busy shared box: see --help

Peers come from the ``bench`` extra (``pip install -e .[bench]``); a missing one is reported and skipped.
Times are medians of interleaved repeats, so load from other processes hits every candidate alike.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

if "--blas-threads" in sys.argv[:-1]:  # OpenBLAS reads this once, when numpy loads it: set it first
    os.environ["OPENBLAS_NUM_THREADS"] = sys.argv[sys.argv.index("--blas-threads") + 1]

import _common  # first: puts the source tree on sys.path
import bench_fk
import bench_ik
import bench_lbs
import bench_mocap

SUITES = {"lbs": bench_lbs, "fk": bench_fk, "ik": bench_ik, "mocap": bench_mocap}
RESULTS = Path(__file__).with_name("RESULTS.md")


def markers(suite: str) -> tuple[str, str]:
    """The comments that delimit ``suite``'s section of RESULTS.md."""
    return f"<!-- benchmarks/run.py {suite}: begin -->", f"<!-- benchmarks/run.py {suite}: end -->"


def write_results(suite: str, text: str) -> None:
    """Replace ``suite``'s section of RESULTS.md (other sections belong to other benchmarks)."""
    old = RESULTS.read_text() if RESULTS.exists() else "# Benchmark results\n"
    begin, end = markers(suite)
    block = f"{begin}\n{text}\n{end}"
    if begin in old and end in old:
        new = old[: old.index(begin)] + block + old[old.index(end) + len(end) :]
    else:
        new = old.rstrip("\n") + "\n\n" + block + "\n"
    RESULTS.write_text(new)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Run kinlab's LBS / FK / IK benchmarks side by side with their peers.")
    p.add_argument("--quick", action="store_true", help="smaller problems and fewer repeats; do not write RESULTS.md")
    p.add_argument("--only", nargs="+", choices=sorted(SUITES), default=list(SUITES), help="run only these suites")
    p.add_argument("--no-write", action="store_true", help="print, but do not update benchmarks/RESULTS.md")
    p.add_argument("--blas-threads", type=int, help="set OPENBLAS_NUM_THREADS for this run")
    p.add_argument(
        "--cpu-time",
        action="store_true",
        help="time with this process's CPU time instead of the wall clock (immune to other processes' load; "
        "use with --blas-threads 1)",
    )
    args = p.parse_args(argv)
    if args.cpu_time:
        _common.use_cpu_time()
    date = subprocess.run(["date", "-u"], capture_output=True, text=True, check=False).stdout.strip()
    command = shlex.join(["python", "benchmarks/run.py", *(sys.argv[1:] if argv is None else argv)])
    for name in args.only:
        print(f"running {name} ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        sec = SUITES[name].run(quick=args.quick)
        met = sum(t.met for t in sec.targets)
        text = "\n\n".join(
            [
                f"## {sec.title}",
                f"Command: `{command}` from the repository root ({time.perf_counter() - t0:.0f} s for this section). "
                f"Date: {date}. Clock: {_common.CLOCK['name']}. Machine:",
                _common.machine(),
                f'**Targets: {met} of {len(sec.targets)} met** (all ratios from this one run; "time / kinlab" > 1 '
                "means kinlab is faster).",
                sec.markdown(),
            ]
        )
        print(text + "\n")
        if not (args.quick or args.no_write):
            write_results(name, text)
            print(f"wrote {name}'s section of {RESULTS}", file=sys.stderr)


if __name__ == "__main__":
    main()
