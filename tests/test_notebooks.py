"""The course notebooks run top to bottom and their numeric cells still print what is committed.

Each notebook runs under nbval in a subprocess (`--nbval-lax`: only cells marked
``# NBVAL_CHECK_OUTPUT`` are compared; pictures and widgets are not), with kinlab importable from
this source tree whether or not it is installed.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))

pytest.importorskip("nbval", reason="nbval is in the dev extra: pip install '.[dev]'")
pytest.importorskip("pyvista", reason="the notebooks need the jupyter extra: pip install '.[jupyter]'")


def test_every_notebook_is_here():
    names = [p.stem for p in NOTEBOOKS]
    assert [n[:2] for n in names] == ["00", "01", "02", "03", "04", "05"], names


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_and_checked_outputs_match(notebook, tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--nbval-lax", "--nbval-current-env",
         "--nbval-cell-timeout=120", "-o", "addopts=", "--rootdir", str(tmp_path), str(notebook)],
        cwd=notebook.parent, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-2000:]
