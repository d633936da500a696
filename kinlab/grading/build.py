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
from .grader import reference, sandbox_job
from .runner import call_case
from .spec import Assignment, SpecError
from .template import make_notebook, make_template

__all__ = ["build_assignment", "built_files", "stale_files", "stored_case_keys"]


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


def _templates(assignment: Assignment) -> dict[Path, bytes]:
    template = make_template(assignment.solution.read_text(), str(assignment.solution))
    return {assignment.template: template.encode(), assignment.notebook: make_notebook(template).encode()}


def built_files(assignment: Assignment) -> dict[Path, bytes]:
    """Every generated file and its content."""
    files = _templates(assignment)
    for hidden in (False, True):
        cases, expected = {}, {}
        for spec in assignment.functions.values():
            chosen = [c for c in spec.cases if c.hidden == hidden]
            job = sandbox_job(spec, assignment, chosen)
            for case in chosen:
                inputs = build_inputs(spec, case)
                res = call_case(reference(spec.reference.removeprefix("kinlab.")), job, inputs, reference)
                if res["error"]:
                    raise SpecError(f"[functions.{spec.name}] case {case.name!r}: the reference raised\n{res['error']}")
                cases.update({f"{case.key}::{k}": v for k, v in inputs.items()})
                expected.update({f"{case.key}::{k}": v for k, v in res["outputs"].items()})
        if cases:
            files[assignment.data_path(hidden, "cases")] = _npz_bytes(cases)
            files[assignment.data_path(hidden, "expected")] = _npz_bytes(expected)
    return files


def stored_case_keys(path: Path) -> set[str]:
    with np.load(path, allow_pickle=False) as npz:
        return {k.split("::", 1)[0] for k in npz.files}


def stale_files(assignment: Assignment) -> list[Path]:
    """Generated files that are missing or out of date.

    The template and notebook must match the solution; the case files must hold exactly the
    cases of ``assignment.toml``.  Their values are fixed data: they change only when an
    instructor runs ``kinlab assignment build`` (so a change in kinlab's demo rigs or math
    never changes grades silently).
    """
    stale = [p for p, data in _templates(assignment).items() if not p.exists() or p.read_bytes() != data]
    for hidden in (False, True):
        keys = {c.key for f in assignment.functions.values() for c in f.cases if c.hidden == hidden}
        for what in ("cases", "expected"):
            path = assignment.data_path(hidden, what)
            if keys and (not path.exists() or stored_case_keys(path) != keys):
                stale.append(path)
    return stale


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
