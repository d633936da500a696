"""``kinlab assignment build``: template, notebook, case inputs and reference outputs, proved.

Reference outputs are computed by kinlab's own functions through the same calling code the
student process uses (:func:`kinlab.grading.runner.call_case`) and stored as npz, so grades
compare against fixed data: a later change in kinlab cannot silently change grades.

Before anything is written, the build proves the assignment in a staging folder: the solution
must get full marks on every public and hidden case (a wrong reference, a function the solution
does not define, a time limit too short all show here), and the template must score 0 without
its top-level code failing.  It then audits the catalogue of student bugs on the cases
(:mod:`kinlab.grading.audit`) and keeps what each bug returns on the visible cases, for the
feedback's "Likely cause:" lines.  What students must never read (the hidden cases and their
references, the solution) is then written readable by its owner only (0600 files, 0700 folders).
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import runpy
import shutil
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .audit import diagnoses_files, run_audit
from .cases import build_inputs
from .grader import META, grade_submission, load_cases, reference, sandbox_job, stale_cases
from .pictures import feedback_text
from .runner import call_case, resolve
from .spec import SOLUTION_REFERENCE, Assignment, FunctionSpec, SpecError
from .template import make_notebook, make_template

__all__ = [
    "build_assignment",
    "built_files",
    "prove_assignment",
    "protect",
    "reference_function",
    "stale_files",
    "verify_references",
]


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
    template = make_template(assignment.require_solution().read_text(), str(assignment.solution))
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
            meta = {"recipes": recipes, "solution": assignment.solution_sha256}  # an edited solution is stale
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


def _staged(assignment: Assignment, files: dict[Path, bytes], folder: Path) -> Assignment:
    """A copy of ``assignment`` in ``folder``, with the built ``files``: what the build proves."""

    def inside(path: Path) -> Path:
        rel = path.relative_to(assignment.root) if path.is_relative_to(assignment.root) else Path("_") / path.name
        return folder / rel

    sources = [assignment.root / "assignment.toml", assignment.solution, assignment.hidden_cases]
    for path in filter(None, sources):
        inside(path).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, inside(path))
    for path, data in files.items():
        inside(path).parent.mkdir(parents=True, exist_ok=True)
        inside(path).write_bytes(data)
    hidden = assignment.hidden_cases and inside(assignment.hidden_cases)
    return dataclasses.replace(
        assignment, root=folder, solution=inside(assignment.solution), template=inside(assignment.template),
        hidden_cases=hidden,
    )  # fmt: skip


def _why(test: dict) -> str:
    """What a failed case's feedback says went wrong (without the description of the call)."""
    lines = feedback_text(test).splitlines()
    if lines and lines[0].startswith("Called "):
        lines = lines[1:]
        while lines and lines[0].startswith("    "):  # the arguments of the call
            lines = lines[1:]
    text = [line.strip() for line in lines if line.strip() and not line.startswith("(Graded with")]
    if not text:
        return "failed"
    return text[0] + (f" {text[1]}" if text[0].endswith(":") and len(text) > 1 else "")


def _prove(staged: Assignment) -> list[str]:
    """The problems of a staged build: cases the solution does not pass, a template that gives
    points away or whose top-level code fails."""
    problems = []
    solution = grade_submission(staged.solution, staged)
    for t in solution["tests"]:
        if t["score"] < t["max_score"]:
            problems.append(f"the solution gets {t['score']:g} / {t['max_score']:g} on {t['name']}: {_why(t)}")
    template = grade_submission(staged.template, staged)
    crashed = "top-level code raised errors" in template["output"]
    if crashed:
        problems.append(f"the template's top-level code fails:\n{template['output'].split('raised errors')[1]}")
    failed = {t["name"] for t in solution["tests"] if t["score"] < t["max_score"]}
    for t in template["tests"]:
        if t["name"] in failed:  # said above
            continue
        if t["score"] > 0:
            problems.append(
                f"the template gets {t['score']:g} points on {t['name']} (mark the solution code of that "
                "function # BEGIN SOLUTION ... # END SOLUTION)"
            )
        elif "NotImplementedError" not in t["output"] and not crashed:
            problems.append(f"the template fails {t['name']} without its NotImplementedError stub: {_why(t)}")
    return problems


def prove_assignment(assignment: Assignment, files: dict[Path, bytes] | None = None) -> list[str]:
    """Grade the solution (full marks on every public and hidden case) and the template (0, no
    crash) against the built ``files`` in a staging folder; returns the problems, one per case."""
    files = built_files(assignment) if files is None else files
    with tempfile.TemporaryDirectory(prefix="kinlab-build-") as tmp:
        return _prove(_staged(assignment, files, Path(tmp)))


def protect(assignment: Assignment) -> list[Path]:
    """Make what students must never read owner-only: 0600 files in 0700 folders (the hidden
    folder with its cases and references, the hidden cases file, the solution); returns them."""
    files = [assignment.solution, assignment.hidden_cases, *sorted((assignment.root / "hidden").glob("*"))]
    files = [p for p in dict.fromkeys(filter(None, files)) if p.is_file()]
    folders = {p.parent for p in files if p.parent != assignment.root}
    for path in files:
        os.chmod(path, 0o600)
    for path in folders:
        os.chmod(path, 0o700)
    return sorted(folders) + files


def build_assignment(assignment: Assignment, log: Callable[[str], None] | None = None) -> list[Path]:
    """Build, prove, audit and write the generated files that changed; returns them.

    Writes nothing when the proof fails: a SpecError lists each case the solution does not pass
    (and anything wrong with the template).  The audit of the catalogue's bugs (its summary and
    the bugs the public cases miss, to ``log``) gives ``public/diagnoses.npz``, the bugs' results
    on the visible cases.
    """
    files = built_files(assignment)
    with tempfile.TemporaryDirectory(prefix="kinlab-build-") as tmp:
        staged = _staged(assignment, files, Path(tmp))
        problems = _prove(staged)
        if problems:
            raise SpecError(
                f"{assignment.root}: the build does not hold, so nothing was written:\n"
                + "\n".join(f"  {p}" for p in problems)
                + "\nfix the solution, the cases or the references in assignment.toml, then build again"
            )
        findings, _ = run_audit(staged, log or (lambda line: None), full=False)
    if findings:
        files[assignment.root / "public" / "diagnoses.npz"] = _npz_bytes(diagnoses_files(assignment, findings))
    written = []
    for path, data in files.items():
        if path.exists() and path.read_bytes() == data:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        written.append(path)
    protect(assignment)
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
