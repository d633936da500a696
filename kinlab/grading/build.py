"""``kinlab assignment build``: template, notebook, case inputs and reference outputs.

Reference outputs are computed by kinlab's own functions through the same calling code the
student process uses (:func:`kinlab.grading.runner.call_case`) and stored as npz, so grades
compare against fixed data: a later change in kinlab cannot silently change grades.
"""

from __future__ import annotations

import io
import json
import runpy
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .cases import build_inputs
from .grader import META, load_cases, reference, sandbox_job, stale_cases
from .runner import call_case, resolve
from .spec import SOLUTION_REFERENCE, Assignment, FunctionSpec, SpecError
from .template import make_notebook, make_template

__all__ = ["build_assignment", "built_files", "reference_function", "stale_files", "verify_references"]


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


def reference_function(assignment: Assignment, spec: FunctionSpec, solution: dict | None = None) -> Callable:
    """The function whose outputs are the expected ones: a dotted name, or the solution file's own."""
    if spec.reference != SOLUTION_REFERENCE:
        try:
            return resolve(spec.reference)[2]
        except (ImportError, AttributeError):
            raise SpecError(
                f"[functions.{spec.name}].reference = {spec.reference!r} cannot be imported; give a dotted "
                f'name (module.function) or reference = "{SOLUTION_REFERENCE}" for the solution\'s own {spec.name}'
            ) from None
    namespace = solution if solution is not None else runpy.run_path(str(assignment.solution), run_name="solution")
    if not callable(namespace.get(spec.name)):
        raise SpecError(
            f"[functions.{spec.name}].reference = 'solution', but {assignment.solution} defines no {spec.name}"
        )
    return namespace[spec.name]


def built_files(assignment: Assignment) -> dict[Path, bytes]:
    """Every generated file and its content."""
    files = _templates(assignment)
    uses_solution = any(f.reference == SOLUTION_REFERENCE for f in assignment.functions.values())
    solution = runpy.run_path(str(assignment.solution), run_name="solution") if uses_solution else None
    for hidden in (False, True):
        cases, expected, recipes = {}, {}, {}
        for spec in assignment.functions.values():
            chosen = [c for c in spec.cases if c.hidden == hidden]
            job = sandbox_job(spec, assignment, chosen)
            ref = reference_function(assignment, spec, solution) if chosen else None
            for case in chosen:
                inputs = build_inputs(spec, case)
                res = call_case(ref, job, inputs, reference)
                if res["error"]:
                    raise SpecError(f"[functions.{spec.name}] case {case.name!r}: the reference raised\n{res['error']}")
                cases.update({f"{case.key}::{k}": v for k, v in inputs.items()})
                expected.update({f"{case.key}::{k}": v for k, v in res["outputs"].items()})
                recipes[case.key] = spec.recipe_id(case)
        if cases:
            meta = {"recipes": recipes}
            if not hidden:  # students' `kinlab check` splits points without the hidden cases file
                meta["cases"] = {f.name: len(f.cases) for f in assignment.functions.values()}
            cases[META] = np.array(json.dumps(meta, sort_keys=True))
            files[assignment.data_path(hidden, "cases")] = _npz_bytes(cases)
            files[assignment.data_path(hidden, "expected")] = _npz_bytes(expected)
    return files


def stale_files(assignment: Assignment) -> list[Path]:
    """Generated files that are missing or out of date.

    The template and notebook must match the solution; the case files must have been built from
    exactly the cases of ``assignment.toml`` (their recipes are stored with them).  Their values
    are fixed data: they change only when an instructor runs ``kinlab assignment build`` (so a
    change in kinlab's demo rigs or math never changes grades silently).
    """
    templates = _templates(assignment) if assignment.solution.exists() else {}  # none where only cases are
    stale = [p for p, data in templates.items() if not p.exists() or p.read_bytes() != data]
    for hidden in (False, True):
        if stale_cases(assignment, hidden, exact=True) or (
            any(c.hidden == hidden for f in assignment.functions.values() for c in f.cases)
            and not assignment.data_path(hidden, "expected").exists()
        ):
            stale += [assignment.data_path(hidden, what) for what in ("cases", "expected")]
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


def verify_references(assignment: Assignment, rtol: float = 1e-9, atol: float = 1e-12) -> tuple[int, list[str]]:
    """Recompute the stored reference outputs from the stored inputs with the kinlab, numpy and
    scipy installed here; returns (cases checked, problems).  Functions whose reference is the
    solution are not checked (the bundle does not hold it)."""
    checked, problems = 0, []
    for hidden in (False, True):
        chosen = {f.name: [c for c in f.cases if c.hidden == hidden] for f in assignment.functions.values()}
        if not any(chosen.values()):
            continue
        inputs, expected = load_cases(assignment, hidden)
        for spec in assignment.functions.values():
            if spec.reference == SOLUTION_REFERENCE or not chosen[spec.name]:
                continue
            job = sandbox_job(spec, assignment, chosen[spec.name])
            ref = reference_function(assignment, spec)
            for case in chosen[spec.name]:
                got = call_case(ref, job, inputs[case.key], reference)
                checked += 1
                if got["error"]:
                    problems.append(f"{case.key}: the reference raised {got['error'].splitlines()[-1]}")
                    continue
                for k, want in expected[case.key].items():
                    have = got["outputs"].get(k)
                    if have is None or have.shape != want.shape or not np.allclose(have, want, rtol=rtol, atol=atol):
                        problems.append(f"{case.key}: {k} differs from the stored reference output")
    return checked, problems
