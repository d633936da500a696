"""``kinlab autograder-zip``: the Gradescope bundle (``setup.sh``, ``run_autograder``).

The zip holds kinlab's source (installed by ``setup.sh``), the assignment spec, its public and
hidden cases and reference outputs, but not the solution.  Gradescope unpacks it into
``/autograder/source``, runs ``setup.sh`` once, then ``run_autograder`` for each submission,
which grades ``/autograder/submission`` into ``/autograder/results/results.json``.
``KINLAB_AUTOGRADER_ROOT`` (default ``/autograder``) and ``KINLAB_PYTHON`` override the paths,
so the bundle can be tried locally in a folder laid out like ``/autograder``.
"""

from __future__ import annotations

import stat
import zipfile
from pathlib import Path

import kinlab

from .spec import Assignment

__all__ = ["RUN_AUTOGRADER", "SETUP_SH", "make_autograder_zip"]

SETUP_SH = """#!/usr/bin/env bash
# Gradescope runs this once, as root, when it builds the autograder image.
set -euo pipefail
ROOT="${KINLAB_AUTOGRADER_ROOT:-/autograder}"
SOURCE="$ROOT/source"
if ! python3 -m venv --help >/dev/null 2>&1; then
    apt-get update -q && apt-get install -y -q python3 python3-venv python3-pip
fi
python3 -m venv "$ROOT/venv"
"$ROOT/venv/bin/python" -m pip install --quiet --upgrade pip
"$ROOT/venv/bin/python" -m pip install --quiet "$SOURCE/kinlab-src"
# Student code runs as 'nobody': let it import what is installed, never read the hidden cases.
chmod o+x "$ROOT"
chmod -R o+rX "$ROOT/venv"
chmod -R go-rwx "$SOURCE/assignment/hidden"
"""

RUN_AUTOGRADER = """#!/usr/bin/env bash
# Gradescope runs this for every submission, as root; kinlab writes results.json whatever happens.
set -uo pipefail
ROOT="${KINLAB_AUTOGRADER_ROOT:-/autograder}"
PYTHON="${KINLAB_PYTHON:-$ROOT/venv/bin/python}"
mkdir -p "$ROOT/results"
exec "$PYTHON" -m kinlab grade "$ROOT/submission" --assignment "$ROOT/source/assignment" \\
    --results "$ROOT/results/results.json"
"""


def _add(zf: zipfile.ZipFile, arcname: str, data: bytes, executable: bool = False) -> None:
    info = zipfile.ZipInfo(arcname, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = ((0o755 if executable else 0o644) | stat.S_IFREG) << 16
    zf.writestr(info, data)


def make_autograder_zip(assignment: Assignment, output: str | Path) -> Path:
    """Write the Gradescope bundle for ``assignment`` to ``output``; returns its path."""
    output = Path(output)
    pkg = Path(kinlab.__file__).resolve().parent
    repo = pkg.parent
    if not (repo / "pyproject.toml").exists():
        raise FileNotFoundError(
            f"{repo / 'pyproject.toml'} not found: the bundle installs kinlab from its source tree; "
            "run autograder-zip from a kinlab checkout"
        )
    with zipfile.ZipFile(output, "w") as zf:
        _add(zf, "setup.sh", SETUP_SH.encode(), executable=True)
        _add(zf, "run_autograder", RUN_AUTOGRADER.encode(), executable=True)
        for path in sorted(pkg.rglob("*.py")):
            _add(zf, f"kinlab-src/{path.relative_to(repo)}", path.read_bytes())
        for name in ("pyproject.toml", "README.md"):
            if (repo / name).exists():  # README.md: pyproject's readme
                _add(zf, f"kinlab-src/{name}", (repo / name).read_bytes())
        keep = [assignment.root / "assignment.toml"]
        keep += sorted((assignment.root / "public").glob("*"))
        keep += sorted((assignment.root / "hidden").glob("*"))
        for path in keep:
            if path.is_file():
                _add(zf, f"assignment/{path.relative_to(assignment.root)}", path.read_bytes())
    return output
