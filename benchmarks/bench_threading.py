"""What numba's threading layer costs kinlab's LBS kernels: one parallel call, and a 4-sparse product.

    python benchmarks/bench_threading.py                            # the layer kinlab picks (workqueue)
    NUMBA_THREADING_LAYER=omp python benchmarks/bench_threading.py  # GNU OpenMP, for comparison

Prints the median wall time of an empty ``prange`` kernel (the layer's cost per call) and of the
fixed-width sparse kernel ``kinlab._kernels.lbs_ell`` on 100,000 random 4-weight rows, on one and on
two threads.  The layer is read when numba first starts its threads, so each layer needs its own run.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from kinlab import _kernels as K


@numba.njit(parallel=True)
def _empty(x):
    for t in numba.prange(x.shape[0]):
        x[t] += 1.0


def _median_us(f, repeats: int) -> float:
    f()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6


def main() -> None:
    x = np.zeros(100)
    _empty(x)
    print(f"threading layer: {numba.threading_layer()}, {numba.config.NUMBA_NUM_THREADS} threads at most")
    for threads in (1, 2):
        numba.set_num_threads(threads)
        print(f"  empty prange kernel, {threads} thread(s): {_median_us(lambda: _empty(x), 200):.1f} µs per call")
    rng = np.random.default_rng(0)
    nv = 100_000
    C, D = rng.integers(0, 30, (nv, 4)), rng.random((nv, 4))
    S, V, out = rng.random((30, 12)), rng.random((nv, 3)), np.empty((nv, 3))
    for threads in (1, 2):
        numba.set_num_threads(threads)
        us = _median_us(lambda: K.lbs_ell(C, D, S, V, None, out, None), 50)
        print(f"  lbs_ell, 100,000 rows of 4 weights, {threads} thread(s): {us / 1000:.2f} ms")


if __name__ == "__main__":
    main()
