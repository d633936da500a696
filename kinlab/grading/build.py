"""``kinlab assignment build``: template, notebook, case inputs and reference outputs.

Reference outputs are computed by kinlab's own functions through the same calling code the
student process uses (:func:`kinlab.grading.runner.call_case`) and stored as npz, so grades
compare against fixed data: a later change in kinlab cannot silently change grades.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np

from .cases import build_inputs
from .grader import _job, _reference
from .runner import call_case
from .spec import Assignment, SpecError
from .template import make_notebook, make_template

__all__ = ["build_assignment", "stale_files"]


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """Deterministic npz bytes (fixed zip timestamps), so an unchanged build changes no file."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.array(arrays[name], order="C"), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, member.getvalue())
    return buf.getvalue()


def built_files(assignment: Assignment) -> dict[Path, bytes]:
    """Every generated file and its content."""
    solution = assignment.solution.read_text()
    template = make_template(solution, str(assignment.solution))
    files = {assignment.template: template.encode(), assignment.notebook: make_notebook(template).encode()}
    for hidden in (False, True):
        cases, expected = {}, {}
        for spec in assignment.functions.values():
            chosen = [c for c in spec.cases if c.hidden == hidden]
            job = _job(spec, assignment, chosen)
            for case in chosen:
                inputs = build_inputs(spec, case)
                res = call_case(_reference(spec.reference.removeprefix("kinlab.")), job, inputs, _reference)
                if res["error"]:
                    raise SpecError(f"[functions.{spec.name}] case {case.name!r}: the reference raised\n{res['error']}")
                cases.update({f"{case.key}::{k}": v for k, v in inputs.items()})
                expected.update({f"{case.key}::{k}": v for k, v in res["outputs"].items()})
        if cases:
            files[assignment.data_path(hidden, "cases")] = _npz_bytes(cases)
            files[assignment.data_path(hidden, "expected")] = _npz_bytes(expected)
    return files


def stale_files(assignment: Assignment) -> list[Path]:
    """Generated files that are missing or differ from what a build would write now."""
    return [p for p, data in built_files(assignment).items() if not p.exists() or p.read_bytes() != data]


def build_assignment(assignment: Assignment) -> list[Path]:
    """Write the generated files that changed; returns them."""
    written = []
    for path, data in built_files(assignment).items():
        if path.exists() and path.read_bytes() == data:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        written.append(path)
    return written
