"""Grading one submission: run each function in the sandbox, judge it, write Gradescope JSON.

``results.json`` follows Gradescope's format: ``score``, ``max_score``, ``execution_time``,
``output``, ``tests`` (one per function and case: ``name``, ``score``, ``max_score``,
``status``, ``output``, ``visibility``, ``extra_data.function``), plus ``extra_data`` with the
per-function scores, the submission's hash and the grader's version.
"""

from __future__ import annotations

import json
import os
import re
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import kinlab

from .. import __version__
from ..errors import KinlabError
from . import audit, pictures
from .compare import describe_call, judge
from .messages import say
from .protocol import IMPORTED, MISSING, CaseOutcome, Job, case_file
from .runner import call_case, resolve
from .sandbox import ChildResult, Limits, Sandbox
from .spec import Assignment, Case, FunctionSpec, split_points
from .submission import SubmissionError, read_submission

__all__ = ["GraderError", "case_points", "grade_submission", "grader_failure", "load_cases", "write_results"]

META = "__meta__"  # cases.npz entry: JSON of what the stored cases were built from


class GraderError(KinlabError, RuntimeError):
    """The grader could not run (missing or stale reference data, broken sandbox); not the student's fault."""


def _read_npz(path: Path, assignment: Assignment) -> dict[str, np.ndarray]:
    if not path.exists():
        raise GraderError(f"{path} is missing; run `kinlab assignment build {assignment.root}` first")
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def load_cases(assignment: Assignment, hidden: bool) -> tuple[dict, dict]:
    """Stored case inputs and reference outputs: ({case key: {name: array}}, same for expected)."""
    out = []
    for what in ("cases", "expected"):
        data: dict[str, dict[str, np.ndarray]] = {}
        for k, v in _read_npz(assignment.data_path(hidden, what), assignment).items():
            if k != META:
                key, name = k.split("::", 1)
                data.setdefault(key, {})[name] = v
        out.append(data)
    return out[0], out[1]


def stored_meta(assignment: Assignment, hidden: bool) -> dict[str, Any]:
    """``{"recipes": {case key: recipe id}, "cases": {function: number of cases, hidden included}}``."""
    path = assignment.data_path(hidden, "cases")
    with np.load(path, allow_pickle=False) as npz:
        return json.loads(str(npz[META])) if META in npz.files else {"recipes": {}, "cases": {}}


def stale_cases(assignment: Assignment, hidden: bool, exact: bool = False) -> list[str]:
    """Cases of the spec that differ from (or are missing in) what the stored cases were built from.

    exact  also stored cases the spec no longer has (they do not matter to grading)
    """
    path = assignment.data_path(hidden, "cases")
    wanted = {c.key: f.recipe_id(c) for f in assignment.functions.values() for c in f.cases if c.hidden == hidden}
    if not path.exists():
        return sorted(wanted)
    stored = stored_meta(assignment, hidden)
    bad = sorted(k for k, v in wanted.items() if stored["recipes"].get(k) != v)
    if assignment.solution_sha256 not in (None, stored.get("solution", assignment.solution_sha256)):
        bad.append(f"{assignment.solution.name}, edited since the build")  # its references may have changed
    if not hidden and assignment.hidden_loaded:
        bad += [f"{f.name} (number of cases)" for f in assignment.functions.values()
                if stored["cases"].get(f.name) != len(f.cases)]  # fmt: skip
    return bad + (sorted(set(stored["recipes"]) - set(wanted)) if exact else [])


def case_points(assignment: Assignment) -> dict[str, float]:
    """Points of every case (public and hidden), each function's points split so they sum exactly."""
    counts = stored_meta(assignment, False)["cases"] if not assignment.hidden_loaded else {}
    out = {}
    for f in assignment.functions.values():
        public = [c for c in f.cases if not c.hidden]
        shares = split_points(f.points, counts.get(f.name, len(f.cases)))
        for c in f.cases:
            out[c.key] = shares[c.index + (len(public) if c.hidden else 0)]
    return out


def reference(name: str) -> Callable:
    """kinlab's own function ``name`` (the judges use kinlab's IK objective)."""
    return resolve(f"kinlab.{name}")[2]


def sandbox_job(spec: FunctionSpec, assignment: Assignment, cases: list[Case]) -> Job:
    """What the student process needs to grade ``spec`` on ``cases`` (the sandbox adds its limits)."""
    return Job(
        function=spec.name,
        args=list(spec.args),
        returns=spec.returns,
        calls=list(spec.calls),
        references={c: assignment.functions[c].reference for c in spec.calls},
        graded=[g for g in assignment.functions if hasattr(kinlab, g)],  # kinlab's versions are forbidden
        forbidden=list(spec.forbidden),
        cases=[c.key for c in cases],
    )


def _tighten(paths: list[Path]) -> list[str]:
    """As root: make the protected folders root-only; returns what was changed."""
    changed = []
    for root in paths:
        for p in [root, *root.rglob("*")]:
            st = p.lstat()
            if p.is_symlink():
                continue
            want = (st.st_mode & 0o700) | (0o700 if p.is_dir() else 0)
            if st.st_mode & 0o077 or st.st_uid != 0:
                os.chown(p, 0, 0)
                os.chmod(p, want)
                changed.append(str(p))
    return changed


def grade_submission(
    submission_path: str | Path,
    assignment: Assignment,
    *,
    hidden: bool = True,
    only: list[str] | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Grade a submission; returns the Gradescope results dict (never raises for student faults).

    hidden  include the hidden cases (False for ``kinlab check``)
    only    grade only these functions (others are left out of the results)
    """
    t_start = time.monotonic()
    hidden = hidden and assignment.hidden_loaded
    _refuse_stale(assignment, hidden)
    inputs, expected = _case_arrays(assignment, hidden)
    functions = [f for f in assignment.functions.values() if only is None or f.name in only]
    header: list[str] = [f"{assignment.title}: kinlab {__version__} autograder"]
    graded = {f.name: [c for c in f.cases if hidden or not c.hidden] for f in functions}
    try:
        submission = read_submission(submission_path, (assignment.template.name, assignment.notebook.name))
    except SubmissionError as exc:
        header.append(say("unreadable", reason=exc))
        return _results(assignment, graded, {}, header, t_start, None)
    header.append(say("submission", name=submission.path.name, sha=submission.sha256[:12]))
    outcomes, import_errors, notes = _grade_functions(submission, assignment, functions, graded, inputs, expected, log)
    if import_errors:
        header.append(say("top_level_errors"))
        header += [_indent(e) for e in import_errors]
    results = _results(assignment, graded, outcomes, header, t_start, submission)
    results["extra_data"]["instructor_notes"] = notes
    return results


def _refuse_stale(assignment: Assignment, hidden: bool) -> None:
    """A GraderError when the stored cases were built from another assignment.toml or solution."""
    for hid in (False, True) if hidden else (False,):
        stale = stale_cases(assignment, hid)
        if stale:
            folder = "hidden" if hid else "public"
            raise GraderError(
                f"the stored {folder} cases are out of date with {assignment.root / 'assignment.toml'} "
                f"({', '.join(stale[:3])}{' ...' if len(stale) > 3 else ''}); "
                f"run `kinlab assignment build {assignment.root}` (and remake the Gradescope bundle)"
            )


def _case_arrays(assignment: Assignment, hidden: bool) -> tuple[dict, dict]:
    """Every graded case's inputs and reference outputs, by case key (the hidden ones with ``hidden``)."""
    data = [load_cases(assignment, False)]
    if hidden and any(c.hidden for f in assignment.functions.values() for c in f.cases):
        data.append(load_cases(assignment, True))
    return {k: v for d in data for k, v in d[0].items()}, {k: v for d in data for k, v in d[1].items()}


def _limits(spec: FunctionSpec, assignment: Assignment) -> Limits:
    """The sandbox's limits for one function: CPU seconds per case, wall clock only a generous guard."""
    return Limits(
        wall=max(3 * spec.time_limit, spec.time_limit + 10), import_wall=assignment.import_time_limit,
        cpu=spec.time_limit, memory_mb=assignment.memory_limit_mb, output_kb=assignment.output_limit_kb,
    )  # fmt: skip


def _grade_functions(submission, assignment, functions, graded, inputs, expected, log) -> tuple[dict, list, list]:
    """Run the functions' cases in the sandbox: (outcomes by function, top-level errors, instructor notes).

    One student process runs the top-level code once, then every function.  Where it dies in one
    function (a crash, a kill), that function's unfinished cases fail with the reason, and the
    functions after it run in a fresh process; a top-level statement stopped at its limit is then
    not run again (only what came before it).
    """
    outcomes: dict[str, list[dict]] = {}
    notes: list[str] = []  # for the instructor (console, batch log, extra_data), never in students' output
    import_errors: list[str] = []
    with Sandbox() as sandbox:
        note, problems = sandbox.protection_report(assignment.protected_paths)
        if problems:
            changed = _tighten(assignment.protected_paths)
            where = ", ".join(map(str, assignment.protected_paths))
            note += f" (made {len(changed)} files and folders under {where} root-only first)"
        notes.append(note)
        chunks, pending = submission.chunks, list(functions)
        while pending:
            if log:
                log(f"  {', '.join(spec.name for spec in pending)} ...")
            jobs = [sandbox_job(spec, assignment, graded[spec.name]) for spec in pending]
            cases = {c.key: inputs[c.key] for spec in pending for c in graded[spec.name]}
            children = sandbox.run_many(jobs, cases, chunks, [_limits(spec, assignment) for spec in pending])
            stopped_at = children[0].files.get(IMPORTED, {}).get("stopped_at")
            if stopped_at is not None:  # a fresh process runs only what came before it: no second wait
                chunks = chunks[:stopped_at]
            if not import_errors and children[0].phase != "import" and IMPORTED in children[0].files:
                import_errors = list(children[0].files[IMPORTED].get("errors", []))[:5]
            for spec, child in zip(pending, children, strict=False):
                cases_of = graded[spec.name]
                outcomes[spec.name] = _outcomes(spec, cases_of, child, inputs, expected, assignment, import_errors)
                audit.add_likely_causes(assignment, spec, cases_of, child, outcomes[spec.name])
            pending = pending[len(children) :]
        import_note = sandbox.import_note()  # after the first run: it knows the submission's imports
        if import_note:
            notes.append(import_note)
        _note_once(sandbox.closed_note())
    return outcomes, import_errors, notes


_SAID: set[str] = set()  # instructor notes already given by this process (a batch says each once)


def _note_once(note: str | None) -> None:
    """An instructor's note about the grading machine, on stderr once per process (a batch says it once).

    On Gradescope stderr is the autograder's log, which instructors see and students do not.
    """
    if note and note not in _SAID:
        _SAID.add(note)
        print(note, file=sys.stderr)


def _indent(text: str, pad: str = "    ") -> str:
    return "\n".join(pad + line for line in text.splitlines())


def _outcomes(spec: FunctionSpec, cases: list[Case], child: ChildResult, inputs, expected, assignment,
              top_errors: list[str]) -> list[dict]:  # fmt: skip
    """One dict per case: passed, output text (the whole feedback of each case is assembled here)."""
    files = child.files
    if child.phase == "import":
        why = say("top_level_stopped", stop=child.stopped, function=spec.name)
        return [{"case": c, "passed": False, "output": why} for c in cases]
    if MISSING in files:
        defined = ", ".join(files[MISSING].get("defined", [])[:20]) or "nothing"
        why = say("not_defined", function=spec.name, defined=defined)
        errors = files.get(IMPORTED, {}).get("errors", []) or top_errors  # a stopped statement: the first run's
        if errors:  # most likely the reason it is missing
            why += f"\n{say('top_level_failed_first')}\n{_indent(errors[0])}"
        return [{"case": c, "passed": False, "output": why} for c in cases]
    statuses = [_status(child, i) for i in range(len(cases))]
    forbidden = next((s.error for s in statuses if s is not None and s.forbidden), None)
    results = []
    for i, case in enumerate(cases):
        status = statuses[i]
        passed, verdict = _verdict(spec, case, i, child, inputs, expected, forbidden, assignment.memory_limit_mb)
        panels = None  # drawn later, under the submission's cap; a hidden case's picture would show its reference
        if not passed and not forbidden and _visibility(assignment, case) == "visible" and pictures.available():
            panels = pictures.case_panels(spec, inputs[case.key], child.files.get(case_file(i, "npz"), {}),
                                          expected[case.key])  # fmt: skip
        lines = [describe_call(spec, case, inputs[case.key]), verdict]
        if status is not None and status.called and not forbidden:  # it really called kinlab's callees
            called = [c for c in spec.calls if c in status.called]
            lines.append(_cascade_line(spec, case, i, child, inputs, expected, called))
        if i == 0 and child.output.strip():
            head = say("output_cut", function=spec.name, kb=assignment.output_limit_kb) if child.output_cut else None
            lines.append(f"{head or say('output', function=spec.name)}\n{_indent(child.output.rstrip())}")
        results.append({"case": case, "passed": passed, "output": "\n".join(lines), "panels": panels})
    return results


def _visibility(assignment: Assignment, case: Case) -> str:
    """The Gradescope visibility of a case's test."""
    return assignment.hidden_visibility if case.hidden else "visible"


def _verdict(spec, case, i, child, inputs, expected, forbidden, memory_mb) -> tuple[bool, str]:
    """Whether case ``i`` passed, and the sentence that says why (the heart of its feedback)."""
    status = _status(child, i)
    if forbidden:
        return False, forbidden
    if status is None:
        return False, say("no_result", stop=child.stopped or say("ended_early"))
    if status.timeout:  # stopped at its own limit: how long the reference takes tells how far off it is
        took = _reference_seconds(spec, case, inputs[case.key])
        return False, status.error + ("" if took is None else " " + say("reference_time", time=_duration(took)))
    if status.error:
        text = f"{say('raised')}\n{_indent(status.error)}"
        unbound = re.search(r"NameError: name '(\w+)' is not defined", status.error.strip().splitlines()[-1])
        missing = child.files.get(IMPORTED, {}).get("missing", {}).get(unbound[1] if unbound else None)
        if missing:  # the student's NameError is an import that failed here
            text = f"{say('missing_package', **missing)}\n{text}"
        if status.error.rstrip().splitlines()[-1].split(":")[0].endswith("MemoryError"):  # numpy's too
            text += "\n" + say("memory_error", memory_mb=memory_mb)
        return False, text
    msg = judge(spec, case, inputs[case.key], expected[case.key], child.files.get(case_file(i, "npz"), {}), reference)
    return (True, say("passed")) if msg is None else (False, f"{say('wrong')}\n{_indent(msg)}")


def _status(child: ChildResult, i: int, cascade: bool = False) -> CaseOutcome | None:
    """Case ``i``'s outcome as the student process wrote it (None when it never finished that case)."""
    data = child.files.get(case_file(i, "json", cascade))
    return None if data is None else CaseOutcome.from_json(data)


def _reference_seconds(spec: FunctionSpec, case: Case, inputs: dict[str, np.ndarray]) -> float | None:
    """Seconds kinlab's reference takes on this case, here (None for a reference that is not kinlab's)."""
    if not spec.reference.startswith("kinlab."):
        return None
    job = Job(function=spec.name, args=list(spec.args), returns=spec.returns)
    fn = resolve(spec.reference)[2]
    t0 = time.perf_counter()
    call_case(fn, job, inputs, reference)
    return time.perf_counter() - t0


def _duration(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:.0f} µs"
    return f"{seconds * 1e3:.0f} ms" if seconds < 1 else f"{seconds:.1f} s"


def _cascade_line(spec, case, i, child, inputs, expected, called) -> str:
    callees = ", ".join(called)
    status = _status(child, i, cascade=True)
    if status is None:
        return say("cascade_unfinished", callees=callees)
    if status.error:
        return say("cascade_raises", callees=callees, error=status.error.strip().splitlines()[-1])
    got = child.files.get(case_file(i, "npz", cascade=True), {})
    msg = judge(spec, case, inputs[case.key], expected[case.key], got, reference)
    if msg is None:
        return say("cascade_passes", callees=callees)
    return say("cascade_fails", callees=callees, reason=msg.splitlines()[0])


def _results(assignment, graded, outcomes, header, t_start, submission) -> dict[str, Any]:
    """Gradescope's results dict.  ``output`` (which students see at once) counts only the cases
    they can see now: while hidden cases are not visible, their results are left out of it.
    A case with panels (a failing visible case, see :mod:`.pictures`) gets its picture, up to
    :data:`~.pictures.MAX_PICTURES` per submission: its test's ``output_format`` is "html"."""
    points = case_points(assignment)
    hide = assignment.hidden_visibility != "visible"
    tests, per_function, shown = [], {}, {}
    drawn = 0
    for name, cases in graded.items():
        results = outcomes.get(name) or [{"case": c, "passed": False, "output": say("not_graded")} for c in cases]
        got = seen = seen_max = 0.0
        for o in results:
            case = o["case"]
            each = points[case.key]
            score = each if o["passed"] else 0.0
            got += score
            if not (case.hidden and hide):
                seen, seen_max = seen + score, seen_max + each
            png = pictures.render(o["panels"]) if o.get("panels") and drawn < pictures.MAX_PICTURES else None
            drawn += png is not None
            tests.append(
                {
                    "name": f"{name}: {case.name}" + (" (hidden)" if case.hidden else ""),
                    "score": score,
                    "max_score": each,
                    "status": "passed" if o["passed"] else "failed",
                    "output": o["output"] if png is None else pictures.html_feedback(o["output"], png, name),
                    "output_format": "text" if png is None else "html",
                    "visibility": _visibility(assignment, case),
                    "extra_data": {"function": name, "case": case.key, "hidden": case.hidden},
                }
            )
        per_function[name] = round(got, 2)
        shown[name] = (round(seen, 2), round(seen_max, 2))
    score = round(sum(per_function.values()), 2)
    max_score = round(sum(points[c.key] for cases in graded.values() for c in cases), 2)
    hidden_max = round(sum(points[c.key] for cases in graded.values() for c in cases if c.hidden), 2)
    if hide and hidden_max:
        when = {"hidden": "never shown", "after_due_date": "shown after the due date",
                "after_published": "shown once grades are published"}[assignment.hidden_visibility]  # fmt: skip
        total = round(sum(s for s, _ in shown.values()), 2)
        summary = [say("visible_total", got=total, most=round(max_score - hidden_max, 2), hidden=hidden_max, when=when)]
    else:
        summary = [say("total", got=score, most=max_score)]
    summary += [f"  {name:40s} {s:g} / {m:g}" for name, (s, m) in shown.items()]
    return {
        "score": score,
        "max_score": max_score,
        "execution_time": round(time.monotonic() - t_start, 3),
        "output": "\n".join(header + summary),
        "visibility": "visible",
        "stdout_visibility": "hidden",
        "tests": tests,
        "extra_data": {
            "kinlab": __version__,
            "assignment": assignment.name,
            "assignment_sha256": assignment.fingerprint,
            "status": "graded",
            "submission": None if submission is None else submission.path.name,
            "sha256": None if submission is None else submission.sha256,
            "functions": per_function,
        },
    }


def grader_failure(exc: BaseException, max_score: float = 0.0) -> dict[str, Any]:
    """Results saying the grader itself failed (the student should not be penalised silently)."""
    detail = "".join(traceback.format_exception(exc)).rstrip()
    return {
        "score": 0.0,
        "max_score": max_score,
        "execution_time": 0.0,
        "output": f"The autograder itself failed (not your code's fault); please tell your instructor.\n{detail}",
        "tests": [],
        "extra_data": {"kinlab": __version__, "status": "grader error"},
    }


def write_results(results: dict[str, Any], path: str | Path) -> None:
    """Write results.json atomically (a temporary file in the same folder, then a rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".results-", suffix=".json")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(results, fh, indent=2)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
