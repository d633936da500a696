"""Shared fixtures: the course rigs from ../shared (skipped cleanly when absent), each compiled
backend; hypothesis without deadlines (a per-example time limit is a timed assertion, which fails
on a busy machine)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("kinlab", deadline=None)
settings.load_profile("kinlab")

COURSE_RIGS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "course-rigs"


def course_rig_paths() -> list[Path]:
    return sorted(COURSE_RIGS.glob("*.json")) if COURSE_RIGS.is_dir() else []


@pytest.fixture(params=course_rig_paths() or [None], ids=lambda p: p.stem if p else "absent")
def course_rig_path(request) -> Path:
    """Each course rig JSON in ../shared/data/course-rigs; skips when that folder is absent."""
    if request.param is None:
        pytest.skip(f"course rigs not found at {COURSE_RIGS} (they live in ../shared beside the repo)")
    return request.param


@pytest.fixture(params=["numba", "numpy"])
def backend(request, monkeypatch) -> str:
    """kinlab's compiled kernels (numba, the `fast` extra), or the numpy/scipy fallback
    (``KINLAB_NO_NUMBA=1``, read on every call); the numba one skips where numba is not installed."""
    if request.param == "numba":
        pytest.importorskip("numba", reason="numba (the `fast` extra) is not installed")
        monkeypatch.delenv("KINLAB_NO_NUMBA", raising=False)
    else:
        monkeypatch.setenv("KINLAB_NO_NUMBA", "1")
    return request.param
