"""The grading sub-commands of ``kinlab``: assignment (new, build, verify, audit, keys), check, grade,
grade-batch, autograder-zip."""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["add_commands"]


def _assignment(path: str | None, near: Path | None = None, hidden: bool = True):
    from .spec import load_assignment

    if path is None:  # the folder of the submission, then the current folder
        for folder in ([near.parent if near.is_file() else near] if near else []) + [Path.cwd()]:
            if (folder / "assignment.toml").exists():
                return load_assignment(folder, hidden=hidden)
        raise FileNotFoundError("no assignment.toml beside the submission or here; pass --assignment DIR")
    return load_assignment(path, hidden=hidden)


def _cmd_new(args: argparse.Namespace) -> int:
    from .build import build_assignment
    from .scaffold import new_assignment
    from .spec import load_assignment

    folder = new_assignment(args.folder)
    a = load_assignment(folder)
    build_assignment(a)
    print(f"wrote {folder}: assignment.toml, solution/{folder.name}.py, hidden/cases.toml, the template and cases")
    print("next steps:")
    print(f"  edit {folder / 'assignment.toml'} and {folder / 'solution' / a.solution.name}, then")
    print(f"  kinlab assignment build {folder}")
    print(f"  kinlab check {folder / 'solution' / a.solution.name} --assignment {folder}")
    print(f"  kinlab grade {folder / a.template.name} --assignment {folder} --results {folder / 'results.json'}")
    return 0


def _cmd_build(args: argparse.Namespace) -> int:
    from .build import build_assignment
    from .bundle import make_autograder_zip

    a = _assignment(args.assignment)
    written = build_assignment(a, log=print)
    for p in written:
        print(f"wrote {p.relative_to(a.root)}")
    n_cases = sum(len(f.cases) for f in a.functions.values())
    print(f"{a.name}: {len(a.functions)} functions, {n_cases} cases; {len(written) or 'no'} files changed")
    (a.root / "build").mkdir(exist_ok=True)
    bundle = make_autograder_zip(a, a.root / "build" / "autograder.zip")
    print(f"wrote {bundle.relative_to(a.root)} (the Gradescope bundle; build/ is not committed)")
    print(_timeout_line(a))
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    import numpy as np
    import scipy

    from .build import stale_files, verify_references

    a = _assignment(args.assignment)
    stale = stale_files(a)
    if stale:
        names = ", ".join(str(p.relative_to(a.root)) for p in stale)
        print(f"{a.name}: out of date ({names}); run `kinlab assignment build {a.root}` first")
        return 1
    checked, problems = verify_references(a)
    versions = f"numpy {np.__version__}, scipy {scipy.__version__}"
    for p in problems:
        print(f"  {p}")
    if problems:
        print(f"{a.name}: {len(problems)} stored reference outputs differ from what kinlab computes with {versions}")
        return 1
    print(f"{a.name}: the stored reference outputs of {checked} cases hold with {versions}")
    return 0


def _cmd_audit(args: argparse.Namespace) -> int:
    from .audit import audit_mutants, mutant_line, run_audit

    a = _assignment(args.assignment)
    if args.mutants:
        findings = audit_mutants(a, args.mutants)
        for f in findings:
            print(mutant_line(f))
        caught = sum(f.public_lost > 0 for f in findings)
        print(f"mutants: {len(findings)} submissions in {args.mutants}; {caught} caught by the public cases")
        return 0 if caught == len(findings) else 1
    _, ok = run_audit(a, print)
    return 0 if ok else 1


def _cmd_keys(args: argparse.Namespace) -> int:
    from .spec import keys_table

    print(keys_table())
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    from . import pictures
    from .grader import grade_submission
    from .spec import SpecError

    a = _assignment(args.assignment, Path(args.submission), hidden=False)
    for name in args.function or []:
        if name not in a.functions:
            close = difflib.get_close_matches(name, list(a.functions), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; the graded functions: {', '.join(a.functions)}"
            raise SpecError(f"--function {name!r} is not a graded function of {a.name}{hint}")
    res = grade_submission(args.submission, a, hidden=False, only=args.function or None)
    print(res["output"].split("\nScore:")[0])
    _warn_imports(a, args.submission)
    per: dict[str, list[float]] = {}
    for t in res["tests"]:
        mark = "ok  " if t["status"] == "passed" else "FAIL"
        print(f"{mark} {t['name']}  ({t['score']:g} / {t['max_score']:g})")
        if t["status"] != "passed" or args.verbose:
            print("\n".join("       " + line for line in pictures.feedback_text(t).splitlines()))
        got = per.setdefault(t["extra_data"]["function"], [0.0, 0.0])
        got[0], got[1] = got[0] + t["score"], got[1] + t["max_score"]
    print("\nPublic cases, points per function (the autograder also runs hidden cases for the other points):")
    for name, (got, most) in per.items():
        print(f"  {name:40s} {round(got, 2):g} / {round(most, 2):g} public  (of {a.functions[name].points:g})")
    total = sum(a.functions[n].points for n in per)
    print(f"public cases: {res['score']:g} / {res['max_score']:g} points (of {total:g} in all)")
    if args.html:
        page = Path(args.html)
        page.write_text(pictures.report_page(res, f"kinlab check: {Path(args.submission).name}"), encoding="utf-8")
        drawn = sum(t["output_format"] == "html" for t in res["tests"])
        why = "" if pictures.available() else " (install matplotlib for pictures of failing cases)"
        print(f"wrote {page.resolve()}: the feedback with {drawn or 'no'} picture{'s' * (drawn != 1)}{why}")
    return 0 if res["score"] == res["max_score"] else 1


def _cmd_grade(args: argparse.Namespace) -> int:
    from .. import __version__
    from .grader import grade_submission, grader_failure, write_results

    max_score = 0.0
    try:
        a = _assignment(args.assignment)
        max_score = a.max_score
        results = grade_submission(args.submission, a)
        code = 0
    except Exception as exc:  # the grader failed: still write results.json, then say so
        results, code = grader_failure(exc, max_score), 1
        print(f"kinlab {__version__} grade: the grader failed: {exc}", file=sys.stderr)
    write_results(results, args.results)
    if code == 0:
        print(results["output"])
        for note in results["extra_data"].get("instructor_notes", []):
            print(f"note for the instructor: {note}", file=sys.stderr)
        _warn_imports(a, args.submission)
        hidden = sum(t["max_score"] for t in results["tests"] if t["extra_data"]["hidden"])
        print(f"total: {results['score']:g} / {results['max_score']:g} points "
              f"(visible and hidden cases; hidden cases hold {hidden:g} of them)")  # fmt: skip
    print(f"wrote {Path(args.results).resolve()}")
    return code


def _warn_imports(a, submission: str) -> None:
    """Warn (stderr) about imports the autograder image does not install: outside the standard
    library, kinlab and its dependencies, matplotlib and the assignment's student_packages."""
    from .sandbox import submission_imports
    from .submission import SubmissionError, read_submission

    try:
        chunks = read_submission(submission, (a.template.name, a.notebook.name)).chunks
    except SubmissionError:
        return
    allowed = {_import_name(r) for r in a.student_packages + _installed_with_kinlab()}
    allowed |= set(sys.stdlib_module_names) | {"kinlab", "mpl_toolkits"}
    extra = sorted({n.split(".")[0] for n in submission_imports(chunks)} - allowed)
    if extra:
        listed = ", ".join(a.student_packages) or "none"
        print(f"warning: {Path(submission).name} imports {', '.join(extra)}, which the autograder does not install "
              f"(besides numpy, scipy, matplotlib and kinlab, the assignment's student_packages: {listed})",
              file=sys.stderr)  # fmt: skip


def _import_name(requirement: str) -> str:
    """``"scikit-image>=0.20"`` -> ``"scikit_image"`` (the distribution's name as an import name)."""
    return re.split(r"[\s\[<>=!~;]", requirement.strip(), maxsplit=1)[0].lower().replace("-", "_").replace(".", "_")


def _installed_with_kinlab() -> list[str]:
    """What the bundle installs for students besides kinlab: kinlab's own dependencies and matplotlib."""
    from .bundle import GRADER_PACKAGES, STUDENT_PACKAGES, kinlab_metadata

    core = re.findall(r"(?m)^Requires-Dist: ([^;\n]+)$", kinlab_metadata())
    return core + GRADER_PACKAGES + STUDENT_PACKAGES


def _cmd_batch(args: argparse.Namespace) -> int:
    from .batch import BatchInterrupted, grade_batch

    a = _assignment(args.assignment)
    try:
        book = grade_batch(args.submissions, a, args.out, jobs=args.jobs, force=args.force)
    except BatchInterrupted as stop:
        print(f"\ninterrupted: {stop}", file=sys.stderr)
        return 130
    print(f"gradebook: {book}")
    return 0


def _cmd_zip(args: argparse.Namespace) -> int:
    from .bundle import make_autograder_zip

    a = _assignment(args.assignment)
    path = make_autograder_zip(a, args.output)
    print(f"wrote {path}: upload it as the Gradescope autograder (setup.sh, run_autograder)")
    print(_timeout_line(a))
    return 0


def _timeout_line(a) -> str:
    from .bundle import autograder_timeout

    seconds = autograder_timeout(a)
    return (
        f"set the autograder timeout on Gradescope to at least {seconds // 60} minutes ({seconds} s: "
        f"{len(a.functions)} functions x ({a.import_time_limit:g} s import + their time_limit) + start-up)"
    )


def _template_here() -> str:
    """The template's file name of the assignment in the current folder (for ``check --help``)."""
    try:
        with open("assignment.toml", "rb") as fh:
            head = tomllib.load(fh).get("assignment", {})
        return str(head.get("template") or f"{Path.cwd().name}.py")
    except (OSError, ValueError, AttributeError):
        return "assignment's file (the template you were given, e.g. kinematics.py)"


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register the grading sub-commands on the ``kinlab`` parser."""
    p = sub.add_parser("assignment", help="instructors: create, build and check an assignment")
    p2 = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = p2.add_parser("new", help="write a small working assignment into a new folder NAME, to start from")
    b.add_argument("folder", help="the new folder (its name is the assignment's name)")
    b.set_defaults(func=_cmd_new)
    b = p2.add_parser(
        "build", help="generate the student template and notebook, case inputs, reference outputs, autograder bundle"
    )
    b.add_argument("assignment", nargs="?", default=".", help="assignment folder (holding assignment.toml)")
    b.set_defaults(func=_cmd_build)
    b = p2.add_parser("verify", help="check the stored reference outputs against the kinlab/numpy/scipy installed")
    b.add_argument("assignment", nargs="?", default=".", help="assignment folder (holding assignment.toml)")
    b.set_defaults(func=_cmd_verify)
    b = p2.add_parser("audit", help="grade one-bug variants of the solution (the catalogue of student bugs)")
    b.add_argument("assignment", nargs="?", default=".", help="assignment folder (holding assignment.toml)")
    b.add_argument("--mutants", metavar="FOLDER", help="grade your own one-bug submissions instead "
                   "(FOLDER/NAME/<template> or FOLDER/NAME.py)")  # fmt: skip
    b.set_defaults(func=_cmd_audit)
    b = p2.add_parser("keys", help="list every key of assignment.toml and the hidden cases file")
    b.set_defaults(func=_cmd_keys)

    p = sub.add_parser("check", help="students: run the public cases on your file before submitting")
    p.add_argument("submission", help=f"your {_template_here()} (or the .ipynb)")
    p.add_argument("--assignment", help="assignment folder (default: beside the file, or the current folder)")
    p.add_argument("--function", action="append", help="check only this function (repeatable)")
    p.add_argument("-v", "--verbose", action="store_true", help="show the feedback of passing cases too")
    p.add_argument("--html", metavar="FILE", help="also write the feedback as a web page, with a picture of "
                   "each failing FK, skinning and IK case beside the reference")  # fmt: skip
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser(
        "grade", help="autograde one submission (.py, .ipynb or a folder) into a Gradescope results.json"
    )
    p.add_argument("submission", help="a .py, a .ipynb, or a folder holding one")
    p.add_argument("--assignment", required=True, help="assignment folder (holding assignment.toml)")
    p.add_argument("--results", default="results.json", help="where to write results.json (default ./results.json)")
    p.set_defaults(func=_cmd_grade)

    p = sub.add_parser("grade-batch", help="autograde a folder of submissions: results per student and a CSV gradebook")
    p.add_argument("submissions", help="folder with one .py, .ipynb or folder per student (or a Gradescope export)")
    p.add_argument("--assignment", required=True, help="assignment folder (holding assignment.toml)")
    p.add_argument("--out", required=True, help="output folder: STUDENT/results.json and gradebook.csv")
    p.add_argument("--jobs", type=int, default=1, help="submissions graded at the same time (default 1)")
    p.add_argument("--force", action="store_true", help="grade everything again, even what is already graded")
    p.set_defaults(func=_cmd_batch)

    p = sub.add_parser("autograder-zip", help="write the Gradescope autograder bundle (setup.sh, run_autograder)")
    p.add_argument("--assignment", required=True, help="assignment folder (holding assignment.toml)")
    p.add_argument("-o", "--output", default="autograder.zip", help="zip file to write (default autograder.zip)")
    p.set_defaults(func=_cmd_zip)
