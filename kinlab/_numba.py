"""Whether kinlab's compiled kernels run: numba is installed and ``KINLAB_NO_NUMBA`` is not set.

The one switch for every kernel module (``kinlab._kernels`` for skinning, ``kinlab.ik._compiled``
for the IK iterations): without numba, or with ``KINLAB_NO_NUMBA=1``, the same results come
from numpy/scipy.  The variable is read on every call, so a test can flip it per case.
"""

from __future__ import annotations

import functools
import importlib
import os
from types import ModuleType


def kernels(module: str) -> ModuleType | None:
    """The kernel module ``kinlab.<module>``, or None without numba or with ``KINLAB_NO_NUMBA`` set."""
    if os.environ.get("KINLAB_NO_NUMBA", "") not in ("", "0"):
        return None
    return _imported(module)


@functools.cache
def _imported(module: str) -> ModuleType | None:
    try:
        return importlib.import_module(f"kinlab.{module}")
    except ImportError:  # numba is not installed (or does not support this numpy)
        return None
