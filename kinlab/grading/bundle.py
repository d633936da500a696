"""``kinlab autograder-zip``: the Gradescope bundle (``setup.sh``, ``run_autograder``).

The zip holds a wheel of the kinlab that made it (written from the installed package, so any
install can make a bundle, a checkout or a plain ``pip install kinlab``), ``requirements.txt``
(what students may use, matplotlib included, and the numpy / scipy range), the assignment spec,
its public and hidden cases and reference outputs, but not the solution.  Gradescope unpacks it
into ``/autograder/source``, runs ``setup.sh`` once (which also checks the stored references
against the numpy and scipy it installed), then ``run_autograder`` for each submission, which
grades ``/autograder/submission`` into ``/autograder/results/results.json``.
``KINLAB_AUTOGRADER_ROOT`` (default ``/autograder``) and ``KINLAB_PYTHON`` override the paths,
so the bundle can be tried locally in a folder laid out like ``/autograder``.
"""

from __future__ import annotations

import base64
import hashlib
import importlib.metadata
import io
import re
import stat
import sys
import zipfile
from pathlib import Path

import numpy as np
import scipy

import kinlab

from .build import stale_files
from .grader import GraderError
from .spec import Assignment

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["RUN_AUTOGRADER", "SETUP_SH", "autograder_timeout", "make_autograder_zip", "make_wheel"]

SETUP_SH = """#!/usr/bin/env bash
# Gradescope runs this once, as root, when it builds the autograder image.
set -euo pipefail
ROOT="${KINLAB_AUTOGRADER_ROOT:-/autograder}"
SOURCE="$ROOT/source"
# `python3 -m venv` needs ensurepip, which Debian and Ubuntu ship apart (python3-venv).
if ! python3 -c "import ensurepip, venv" >/dev/null 2>&1; then
    apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q python3 python3-venv python3-pip
fi
python3 -m venv "$ROOT/venv"
"$ROOT/venv/bin/python" -m pip install --quiet --upgrade pip
"$ROOT/venv/bin/python" -m pip install --quiet "$SOURCE"/wheels/kinlab-*.whl -r "$SOURCE/requirements.txt"
# The stored reference outputs must still be what kinlab computes with the numpy/scipy installed.
"$ROOT/venv/bin/python" -m kinlab assignment verify "$SOURCE/assignment"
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

STUDENT_PACKAGES = ["matplotlib>=3.5"]  # what the template tells students they may use, besides kinlab
GRADER_PACKAGES = ["ipython>=8.0"]  # the grader reads notebook cells with IPython's input transformer


def _zip_info(arcname: str, executable: bool = False) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(arcname, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = ((0o755 if executable else 0o644) | stat.S_IFREG) << 16
    return info


def _add(zf: zipfile.ZipFile, arcname: str, data: bytes, executable: bool = False) -> None:
    zf.writestr(_zip_info(arcname, executable), data)


def _metadata_from_pyproject(pyproject: Path) -> str | None:
    """Core metadata (PEP 566) from a checkout's pyproject.toml, or None if it is not kinlab's."""
    with open(pyproject, "rb") as fh:
        project = tomllib.load(fh).get("project", {})
    if project.get("name") != "kinlab":
        return None
    lines = ["Metadata-Version: 2.1", "Name: kinlab", f"Version: {kinlab.__version__}"]
    lines += [f"Summary: {project.get('description', '')}", f"Requires-Python: {project.get('requires-python', '')}"]
    lines += [f"Requires-Dist: {d}" for d in project.get("dependencies", [])]
    for extra, deps in project.get("optional-dependencies", {}).items():
        lines.append(f"Provides-Extra: {extra}")
        for d in deps:
            req, _, marker = d.partition(";")
            marker = f"({marker.strip()}) and " if marker.strip() else ""
            lines.append(f'Requires-Dist: {req.strip()}; {marker}extra == "{extra}"')
    return "\n".join(lines) + "\n"


def kinlab_metadata() -> str:
    """kinlab's core metadata: from the checkout it runs from, else from its installed dist-info."""
    pyproject = Path(kinlab.__file__).resolve().parents[1] / "pyproject.toml"
    text = _metadata_from_pyproject(pyproject) if pyproject.exists() else None
    if text is None:
        try:
            dist = importlib.metadata.distribution("kinlab")
        except importlib.metadata.PackageNotFoundError:
            raise GraderError(
                f"cannot tell kinlab's dependencies: {pyproject} is not kinlab's and kinlab has no installed "
                "metadata (pip install kinlab, or run from a checkout)"
            ) from None
        text = re.sub(r"(?m)^Version: .*$", f"Version: {kinlab.__version__}", dist.read_text("METADATA") or "")
    return text


def make_wheel() -> tuple[str, bytes]:
    """A wheel of the running kinlab (its package files and metadata): (file name, bytes).

    Built from the installed files themselves, so it needs neither a checkout nor a build tool.
    """
    pkg = Path(kinlab.__file__).resolve().parent
    name = f"kinlab-{kinlab.__version__}"
    info = f"{name}.dist-info"
    files = {
        f"kinlab/{p.relative_to(pkg).as_posix()}": p.read_bytes()
        for p in sorted(pkg.rglob("*"))
        if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".pyo")
    }
    files[f"{info}/METADATA"] = kinlab_metadata().encode()
    files[f"{info}/WHEEL"] = (
        b"Wheel-Version: 1.0\nGenerator: kinlab.grading.bundle\nRoot-Is-Purelib: true\nTag: py3-none-any\n"
    )
    files[f"{info}/entry_points.txt"] = b"[console_scripts]\nkinlab = kinlab.cli:main\n"
    record = io.StringIO()
    for arc, data in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        record.write(f"{arc},sha256={digest},{len(data)}\n")
    record.write(f"{info}/RECORD,,\n")
    files[f"{info}/RECORD"] = record.getvalue().encode()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for arc, data in files.items():
            _add(zf, arc, data)
    return f"{name}-py3-none-any.whl", buf.getvalue()


def _requirements(assignment: Assignment) -> str:
    """numpy and scipy from kinlab's lower bound up to the next major release of the ones here,
    matplotlib and the assignment's ``student_packages`` for students; setup.sh then checks the
    stored references with what it installed."""
    lows = dict(re.findall(r"(?m)^Requires-Dist: (numpy|scipy)(>=[\w.]+)", kinlab_metadata()))
    lines = [f"{mod.__name__}{lows.get(mod.__name__, '')},<{int(mod.__version__.split('.')[0]) + 1}"
             for mod in (np, scipy)]  # fmt: skip
    return "\n".join(lines + GRADER_PACKAGES + STUDENT_PACKAGES + assignment.student_packages) + "\n"


SETUP_SECONDS = 60  # the grader's own start: Python, numpy, kinlab, the fork server, reading the cases


def autograder_timeout(assignment: Assignment) -> int:
    """Seconds to set as Gradescope's autograder timeout: the most one grading can take under the
    assignment's own limits (the top-level code runs again after a function whose process died, so
    each function may cost the import limit and its own time limit), plus the grader's start-up,
    rounded up to whole minutes."""
    worst = SETUP_SECONDS + sum(assignment.import_time_limit + f.time_limit for f in assignment.functions.values())
    return int(-(-worst // 60) * 60)


def make_autograder_zip(assignment: Assignment, output: str | Path) -> Path:
    """Write the Gradescope bundle for ``assignment`` to ``output``; returns its path.

    Refuses (GraderError) while the assignment's generated files are out of date.
    """
    stale = stale_files(assignment)
    if stale:
        names = ", ".join(str(p.relative_to(assignment.root)) for p in stale)
        raise GraderError(
            f"{assignment.root} is out of date ({names}); run `kinlab assignment build {assignment.root}` "
            "first, so the bundle grades with the cases of assignment.toml"
        )
    output = Path(output)
    with zipfile.ZipFile(output, "w") as zf:
        _add(zf, "setup.sh", SETUP_SH.encode(), executable=True)
        _add(zf, "run_autograder", RUN_AUTOGRADER.encode(), executable=True)
        _add(zf, "requirements.txt", _requirements(assignment).encode())
        wheel, data = make_wheel()
        _add(zf, f"wheels/{wheel}", data)
        keep = [assignment.root / "assignment.toml"]
        if assignment.hidden_cases is not None:
            keep.append(assignment.hidden_cases)
        keep += sorted((assignment.root / "public").glob("*"))
        keep += sorted((assignment.root / "hidden").glob("*"))
        for path in dict.fromkeys(keep):
            if path.is_file():
                _add(zf, f"assignment/{path.relative_to(assignment.root)}", path.read_bytes())
    return output
