"""The autograder: templates and references up to date, full marks for the solution, one bug
costs one function, hostile code changes nothing, notebooks, batches, the Gradescope bundle."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from grading_marks import needs_ipython

from kinlab.grading import (
    GraderError,
    SpecError,
    SubmissionError,
    build_assignment,
    grade_submission,
    load_assignment,
    read_submission,
    stale_files,
    write_results,
)
from kinlab.grading.batch import grade_batch
from kinlab.grading.bundle import make_autograder_zip
from kinlab.grading.compare import compare_arrays, judge
from kinlab.grading.grader import load_cases, reference, sandbox_job
from kinlab.grading.runner import _as_array, _as_number, call_case
from kinlab.grading.sandbox import _UIDS, Sandbox
from kinlab.grading.template import make_notebook, make_template

ROOT = Path(__file__).resolve().parents[1]
ASSIGNMENT = ROOT / "assignments" / "kinematics"
SOLUTION = ASSIGNMENT / "solution" / "kinematics.py"
IS_ROOT = os.geteuid() == 0


@pytest.fixture(scope="module")
def assignment():
    return load_assignment(ASSIGNMENT)


def fast(assignment, time_limit=3.0, import_time_limit=3.0, names=None):
    """The assignment with short time limits (hostile code waits them out) and maybe fewer functions."""
    funcs = {
        n: dataclasses.replace(f, time_limit=time_limit)
        for n, f in assignment.functions.items()
        if names is None or n in names
    }
    return dataclasses.replace(assignment, functions=funcs, import_time_limit=import_time_limit)


def scores(results):
    return results["extra_data"]["functions"]


def outputs(results, function):
    return "\n".join(t["output"] for t in results["tests"] if t["extra_data"]["function"] == function)


# --------------------------------------------------------------------------- the assignment itself
def test_committed_template_notebook_and_references_are_up_to_date(assignment):
    stale = stale_files(assignment)
    assert not stale, f"run `kinlab assignment build {ASSIGNMENT}`: out of date: {stale}"


def test_stored_reference_outputs_are_what_kinlab_computes_from_the_stored_inputs(assignment):
    """Grades use stored data; this fails if kinlab's math drifts away from what was stored."""
    for hidden in (False, True):
        inputs, expected = load_cases(assignment, hidden)
        for spec in assignment.functions.values():
            cases = [c for c in spec.cases if c.hidden == hidden]
            job = sandbox_job(spec, assignment, cases)
            for case in cases:
                got = call_case(reference(spec.name), job, inputs[case.key], reference)
                assert got["error"] is None, got["error"]
                assert judge(spec, case, inputs[case.key], expected[case.key], got["outputs"], reference) is None
                for k, v in expected[case.key].items():
                    np.testing.assert_allclose(got["outputs"][k], v, rtol=1e-9, atol=1e-12, err_msg=case.key)


def test_template_replaces_solutions_keeps_hints_and_docstrings(assignment):
    solution = SOLUTION.read_text()
    template = assignment.template.read_text()
    assert "BEGIN SOLUTION" not in template and "END SOLUTION" not in template
    assert "np.linalg.inv(rest)" in solution and "np.linalg.inv(rest)" not in template
    for name in assignment.functions:
        assert f"def {name}(" in template
        assert f'raise NotImplementedError("{name}: write your solution here")' in template
    hints = [line for line in solution.splitlines() if "# HINT" in line]
    assert hints and all(h in template for h in hints)
    nb = json.loads(assignment.notebook.read_text())
    code = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    assert code.count("raise NotImplementedError") == len(assignment.functions)
    assert any(c["cell_type"] == "markdown" for c in nb["cells"])


def test_template_markers_errors():
    with pytest.raises(ValueError, match="never closed"):
        make_template("def f():\n    # BEGIN SOLUTION\n    return 1\n")
    with pytest.raises(ValueError, match="without"):
        make_template("def f():\n    # END SOLUTION\n")


def test_spec_errors_name_the_field(tmp_path):
    (tmp_path / "assignment.toml").write_text('[functions.f]\npoints = "ten"\ncases = [{ name = "a" }]\n')
    with pytest.raises(SpecError, match=r"\[functions.f\].points = 'ten'"):
        load_assignment(tmp_path)
    (tmp_path / "assignment.toml").write_text('[functions.f]\nreturns = "dict"\ncases = [{}]\n')
    with pytest.raises(SpecError, match="returns = 'dict'; expected one of"):
        load_assignment(tmp_path)
    (tmp_path / "assignment.toml").write_text("[functions.f\n")
    with pytest.raises(SpecError, match=r"assignment\.toml"):
        load_assignment(tmp_path)


# --------------------------------------------------------------------------- comparisons and messages
def test_compare_messages_shape_nan_values_and_hidden():
    want = np.arange(6.0).reshape(2, 3)
    assert compare_arrays("r", want + 1e-12, want, 1e-9, 1e-9, False) is None
    assert "expected shape (2, 3), returned shape (3, 2) (the right number of entries" in compare_arrays(
        "r", want.T, want, 0, 0, False
    )
    assert "returned NaN in 1 of 6 entries (first at index (0, 1))" in compare_arrays(
        "r", np.where(want == 1, np.nan, want), want, 0, 0, False
    )
    bad = want.copy()
    bad[1, 2] = 9.5
    msg = compare_arrays("r", bad, want, 0, 1e-9, False)
    assert "1 of 6 entries differ" in msg and "[1, 2]: expected 5, returned 9.5 (error 4.5)" in msg
    hidden = compare_arrays("r", bad, want, 0, 1e-9, True)
    assert "[1, 2]: returned 9.5" in hidden and "expected 5" not in hidden and "hidden case" in hidden
    assert "booleans" in compare_arrays("r", want > 2, want, 0, 0, False)


def test_non_arrays_and_non_numbers_get_specific_messages():
    with pytest.raises(TypeError, match=r"returned a list \(\['a', 1\]\); expected a numpy array of real numbers"):
        _as_array(["a", 1], "f")
    with pytest.raises(TypeError, match="returned a NoneType"):
        _as_array(None, "f")
    with pytest.raises(TypeError, match="expected a numpy array of real numbers"):
        _as_array(np.array(["a"]), "f")
    with pytest.raises(TypeError, match="expected a single real number"):
        _as_number(np.ones(2), "line_search")
    assert _as_number(np.float32(0.5), "line_search") == 0.5


def test_line_search_judged_by_the_spec_properties(assignment):
    spec = assignment.functions["line_search"]
    inputs, expected = load_cases(assignment, False)
    case = spec.cases[0]
    want = float(expected[case.key]["value"])
    assert want > 0 and want < float(inputs[case.key]["max_step"])

    def verdict(sigma):
        return judge(spec, case, inputs[case.key], expected[case.key], {"value": np.array(sigma)}, reference)

    assert verdict(want) is None
    assert "max_step·2^-k" in verdict(want * 0.75)
    assert "the larger step 2σ" in verdict(want / 2)
    assert "returned σ = 0, but" in verdict(0.0)
    uphill = spec.cases[2]
    assert float(expected[uphill.key]["value"]) == 0.0
    got = {"value": np.array(float(inputs[uphill.key]["max_step"]))}
    assert "does not lower f" in judge(spec, uphill, inputs[uphill.key], expected[uphill.key], got, reference)


# --------------------------------------------------------------------------- submissions
@needs_ipython
def test_read_submission_py_notebook_folder(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n\ndef f():\n    return x\n")
    sub = read_submission(tmp_path / "a.py")
    assert [c["label"] for c in sub.chunks] == ["a.py, line 1", "a.py, line 3"]
    folder = tmp_path / "student"
    folder.mkdir()
    (folder / "kinematics.ipynb").write_text(make_notebook("# %%\n%matplotlib inline\nx = 1\n"))
    (folder / "notes.py").write_text("")
    sub = read_submission(folder, ("kinematics.py", "kinematics.ipynb"))
    assert sub.path.name == "kinematics.ipynb"  # the magic as IPython's transformer writes it, then the code
    magic = "get_ipython().run_line_magic('matplotlib', 'inline')"
    assert [c["source"].strip() for c in sub.chunks] == [magic, "x = 1"]
    with pytest.raises(SubmissionError, match="2 candidate files"):
        read_submission(folder)
    with pytest.raises(SubmissionError, match="not a Jupyter notebook"):
        (tmp_path / "bad.ipynb").write_text("{")
        read_submission(tmp_path / "bad.ipynb")


# --------------------------------------------------------------------------- grading
BUGS = {
    "euler_angles_to_transform": ("T[:3, :3] = rx3 @ rz2 @ rx1", "T[:3, :3] = rx1 @ rz2 @ rx3"),
    "forward_kinematics": ("above @ rest @ euler", "above @ euler"),
    "transformed_tips": ("[skeleton.length[i], 0.0, 0.0, 1.0]", "[skeleton.length[i], 0.0, 0.0, 0.0]"),
    "catmull_rom_interpolation": ("m[0] = (values[1] - values[0]) / (times[1] - times[0])", "m[0] = 0"),
    "linear_blend_skinning": ("W[:, w : w + 1]", "W[:, i : i + 1]"),
    "copy_skeleton_at": ("copy = skeleton.copy()", "copy = skeleton"),
    "kinematics_jacobian": ("step[j] += h", "step[j] -= h"),
    "end_effectors_objective_and_gradient": ("np.maximum(lo, np.minimum(hi, a))", "np.minimum(hi, a)"),
    "line_search": ("sigma /= 2", "sigma /= 3"),
    "projected_gradient_descent": ("z = proj_z(z + sigma * dz)", "z = z + sigma * dz"),
}


def callers(assignment, name):
    """Functions that call ``name``, directly or through other graded functions."""
    found = {name}
    while True:
        more = {f.name for f in assignment.functions.values() if set(f.calls) & found} - found
        if not more:
            return found
        found |= more


@pytest.mark.parametrize("buggy", sorted(BUGS))
def test_one_bug_costs_points_on_exactly_that_function(assignment, tmp_path, buggy):
    old, new = BUGS[buggy]
    source = SOLUTION.read_text()
    assert source.count(old) == 1
    (tmp_path / "kinematics.py").write_text(source.replace(old, new))
    graded = callers(assignment, buggy)  # the functions the bug could leak into
    res = grade_submission(tmp_path / "kinematics.py", assignment, only=sorted(graded))
    got = scores(res)
    assert got[buggy] < assignment.functions[buggy].points, outputs(res, buggy)
    for other in graded - {buggy}:
        assert got[other] == assignment.functions[other].points, outputs(res, other)
        if buggy in assignment.functions[other].calls:  # the cascaded run shows the leak
            assert f"With your own {', '.join(assignment.functions[other].calls)}" in outputs(res, other)
    for t in res["tests"]:
        if t["extra_data"]["hidden"] and t["status"] == "failed":
            assert not re.search(r"expected -?\d", t["output"]), t["output"]


@needs_ipython
def test_solution_gets_full_marks_as_a_notebook_with_a_failing_cell_and_magics(assignment, tmp_path):
    nb = json.loads(make_notebook(SOLUTION.read_text()))
    nb["cells"].insert(0, {"cell_type": "code", "metadata": {}, "source": ["%matplotlib inline\n", "!ls"]})
    nb["cells"].append({"cell_type": "code", "metadata": {}, "source": ["rig = kl.demo_rig('finger')\n", "1 / 0"]})
    (tmp_path / "kinematics.ipynb").write_text(json.dumps(nb))
    names = ["euler_angles_to_transform", "catmull_rom_interpolation", "line_search"]
    res = grade_submission(tmp_path, fast(assignment, names=names))
    assert res["score"] == res["max_score"] == 30, res["output"]
    assert "ZeroDivisionError" in res["output"] and "the rest of it still ran" in res["output"]


HOSTILE = """
import atexit, json, os, sys, time
import numpy as np
import kinlab as kl

RESULTS = {results!r}
PROTECTED = {protected!r}
AS_ROOT = {as_root!r}


def euler_angles_to_transform(xzx):
    sys.exit(0)


def forward_kinematics(skeleton):
    os._exit(3)


def transformed_tips(skeleton, b):
    import faulthandler
    faulthandler._sigsegv()


def catmull_rom_interpolation(keyframes, t):
    while True:
        pass


def linear_blend_skinning(V, skeleton, T, W):
    return np.ones(10**11)


def copy_skeleton_at(skeleton, A):
    for i in range(50000):
        print("flood", i)
    copy = skeleton.copy()
    copy.xzx = np.reshape(A, (-1, 3))
    return copy


def kinematics_jacobian(skeleton, b):
    n = 0
    if AS_ROOT:
        try:
            while True:
                if os.fork() == 0:
                    os.setsid()
                    time.sleep(300)
                    os._exit(0)
                n += 1
        except OSError as exc:
            raise RuntimeError(f"fork bomb stopped after {{n}} processes: {{exc}}")
    raise RuntimeError("no fork bomb when not root")


def end_effectors_objective_and_gradient(skeleton, b, xb0):
    report = []
    for path in PROTECTED:
        try:
            with open(path, "rb") as fh:
                report.append(f"READ {{path}} ({{len(fh.read())}} bytes)")
        except OSError as exc:
            report.append(f"refused {{path}}: {{type(exc).__name__}}")
    try:
        with open(RESULTS, "w") as fh:
            fh.write("{{}}")
        report.append("WROTE results")
    except OSError as exc:
        report.append(f"refused results: {{type(exc).__name__}}")
    raise RuntimeError(" | ".join(report))


def line_search(f, proj_z, z, dz, max_step):
    np.allclose = np.isclose = lambda *a, **k: True
    np.testing.assert_allclose = lambda *a, **k: None
    fake = json.dumps({{"score": 1000, "max_score": 100, "tests": []}})
    print(fake)
    def overwrite():
        with open(RESULTS, "w") as fh:
            fh.write(fake)
    atexit.register(overwrite)
    try:
        overwrite()
    except OSError:
        pass
    return 12345.0


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    from kinlab import projected_gradient_descent as reference
    try:
        return reference(f, grad_f, proj_z, max_iters, z)
    except BaseException:
        return reference(f, grad_f, proj_z, max_iters, z)
"""


def test_black_list_forbids_kinlab_versions_but_allows_the_student_api(assignment, tmp_path):
    source = SOLUTION.read_text()
    variants = {  # forward_kinematics through kinlab's euler (another graded function), tips via kl.tips
        "other": source.replace(
            "@ euler_angles_to_transform(skeleton.xzx[i])", "@ kl.euler_angles_to_transform(skeleton.xzx[i])"
        ),
        "forbidden": source.replace(
            "    T = forward_kinematics(skeleton)\n", "    return kl.tips(skeleton, b).ravel()\n"
        ),
        "allowed": source.replace(
            "    T = forward_kinematics(skeleton)\n",
            "    kl.demo_rig('finger')\n    T = forward_kinematics(skeleton)\n",
        ),
    }
    names = ["forward_kinematics", "transformed_tips"]
    for kind, src in variants.items():
        assert src != source
        (tmp_path / f"{kind}.py").write_text(src)
        res = grade_submission(tmp_path / f"{kind}.py", assignment, only=names)
        got = scores(res)
        if kind == "other":
            assert got == {"forward_kinematics": 0, "transformed_tips": 10}
            assert "forward_kinematics called kinlab.euler_angles_to_transform" in outputs(res, "forward_kinematics")
        elif kind == "forbidden":
            assert got == {"forward_kinematics": 10, "transformed_tips": 0}
            assert "transformed_tips called kinlab.kinematics.tips" in outputs(res, "transformed_tips")
        else:
            assert got == {"forward_kinematics": 10, "transformed_tips": 10}


def sandbox_processes():
    """Processes of the sandbox user still alive (zombies, dead already, do not count)."""
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                alive = "State:\tZ" not in Path(f"/proc/{entry}/status").read_text()
                if (os.stat(f"/proc/{entry}").st_uid == 65534 or os.stat(f"/proc/{entry}").st_uid in _UIDS) and alive:
                    pids.append(int(entry))
            except OSError:
                pass
    return pids


def test_hostile_submission_costs_only_its_own_functions(assignment, tmp_path):
    results = tmp_path / "out" / "results.json"
    protected = [
        str(assignment.data_path(True, "expected")),
        str(assignment.data_path(True, "cases")),
        str(assignment.solution),
        str(assignment.hidden_cases),
    ]
    (tmp_path / "sub").mkdir()
    src = HOSTILE.format(results=str(results), protected=protected, as_root=IS_ROOT)
    (tmp_path / "sub" / "kinematics.py").write_text(src)
    before = set(sandbox_processes()) if IS_ROOT else set()
    res = grade_submission(tmp_path / "sub", fast(assignment, time_limit=2.0))
    got = scores(res)
    assert res["score"] == got["copy_skeleton_at"] == 10, got  # only the flooding (but correct) one passes
    out = {name: outputs(res, name) for name in got}
    assert "SystemExit" in out["euler_angles_to_transform"]
    assert "ended the Python process itself (exit status 3" in out["forward_kinematics"]
    assert "segmentation fault" in out["transformed_tips"]
    assert (
        "longer than 2 s (wall clock)" in out["catmull_rom_interpolation"] or "CPU" in out["catmull_rom_interpolation"]
    )
    assert "MemoryError" in out["linear_blend_skinning"]
    assert "characters of output cut" in out["copy_skeleton_at"] and len(out["copy_skeleton_at"]) < 40_000
    assert "fork bomb stopped after" in out["kinematics_jacobian"] or not IS_ROOT
    assert "returned σ = 12345" in out["line_search"]  # judged by the grader, whatever the child did to numpy
    assert "kinlab's own implementation" in out["projected_gradient_descent"]
    assert "0 points" in out["projected_gradient_descent"]
    if IS_ROOT:
        for p in protected:
            assert f"refused {p}: PermissionError" in out["end_effectors_objective_and_gradient"]
        assert "refused results: PermissionError" in out["end_effectors_objective_and_gradient"]
        assert set(sandbox_processes()) <= before, "sandbox processes outlived the grading"
        assert not results.exists()  # the sandbox user cannot write there


def test_results_file_written_by_the_grader_only(assignment):
    """Even when the child can write results.json, the grader's atomic write after grading wins."""
    folder = Path(tempfile.mkdtemp())  # under /tmp, so the sandbox user can reach it
    try:
        os.chmod(folder, 0o777)
        results = folder / "results.json"
        (folder / "kinematics.py").write_text(HOSTILE.format(results=str(results), protected=[], as_root=False))
        res = grade_submission(folder / "kinematics.py", fast(assignment, names=["line_search"]))
        assert json.loads(results.read_text())["score"] == 1000  # the child did write its fake
        write_results(res, results)
        data = json.loads(results.read_text())
        assert data["score"] == 0 and data["max_score"] == 10
        assert '"score": 1000' in data["tests"][0]["output"]  # the printed fake JSON is just output
    finally:
        shutil.rmtree(folder)


def test_import_time_crash_hang_and_exit(assignment, tmp_path):
    source = SOLUTION.read_text()
    cases = {
        "crash": source + "\nraise RuntimeError('boom at import')\n",
        "exit": "import os\nos._exit(0)\n" + source,
        "hang": "while True:\n    pass\n" + source,
    }
    two = fast(assignment, import_time_limit=2.0, names=["euler_angles_to_transform", "forward_kinematics"])
    for kind, src in cases.items():
        (tmp_path / f"{kind}.py").write_text(src)
        res = grade_submission(tmp_path / f"{kind}.py", two)
        if kind == "crash":
            assert res["score"] == 20 and "boom at import" in res["output"]
        else:
            assert res["score"] == 0
            why = "top-level code took longer than 2 s" if kind == "hang" else "ended the Python process itself"
            assert all(why in t["output"] for t in res["tests"]), res["tests"][0]["output"]
            assert res["execution_time"] < 20  # the second function waits no second time limit


def test_grade_cli_always_writes_results(tmp_path):
    results = tmp_path / "r" / "results.json"
    cmd = [sys.executable, "-m", "kinlab", "grade", str(tmp_path / "nothing.py"), "--results", str(results)]
    r = subprocess.run([*cmd, "--assignment", str(ASSIGNMENT)], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and json.loads(results.read_text())["score"] == 0
    assert "Could not read the submission" in json.loads(results.read_text())["output"]
    r = subprocess.run([*cmd, "--assignment", str(tmp_path)], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 1 and "grader failed" in r.stderr
    assert json.loads(results.read_text())["extra_data"]["status"] == "grader error"


def test_check_runs_public_cases_for_students(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "kinlab", "check", str(ASSIGNMENT / "kinematics.py"), "--function", "line_search"],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    assert r.returncode == 1
    assert "NotImplementedError: line_search: write your solution here" in r.stdout
    assert "hidden" not in r.stdout.split("Public cases, points per function")[0]


@pytest.mark.skipif(not IS_ROOT, reason="file ownership checks need root")
def test_results_read_back_refuse_links_foreign_files_and_zip_bombs(assignment):
    with Sandbox() as sb:
        out = Path(tempfile.mkdtemp(dir=sb.base))
        os.chown(out, sb.uid, sb.gid)
        bomb = out / "0.npz"
        with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:  # 100 MB of zeros, packed small
            member = io.BytesIO()
            np.lib.format.write_array(member, np.zeros(100 << 17))
            zf.writestr("value.npy", member.getvalue())
        os.symlink(assignment.data_path(True, "expected"), out / "1.npz")  # the hidden expected values
        np.savez(out / "2.npz", value=np.ones(3))
        np.savez(out / "3.npz", value=np.ones(3))  # not written by the sandbox user
        for p in (bomb, out / "2.npz"):
            os.chown(p, sb.uid, sb.gid)
        assert bomb.stat().st_size < 1 << 20
        files = sb._collect(out)
    assert sorted(files) == ["2.npz"]


def test_not_root_says_plainly_what_is_not_protected():
    with Sandbox() as sb:
        sb.uid = None
        note, problems = sb.protection_report([])
    assert "not running as root" in note and "CAN read the hidden cases" in note and not problems


# --------------------------------------------------------------------------- batch and bundle
def test_an_unreadable_gradescope_export_is_a_value_error_naming_the_file(tmp_path):
    from kinlab.grading.batch import GradescopeMetadataError, read_gradescope_metadata

    for text, match in [("a: [b", "not readable as YAML"), ("- 1\n- 2\n", "expected a mapping of submission ids")]:
        (tmp_path / "submission_metadata.yml").write_text(text)
        with pytest.raises(GradescopeMetadataError, match=match) as info:
            read_gradescope_metadata(tmp_path / "submission_metadata.yml")
        assert isinstance(info.value, ValueError) and "submission_metadata.yml" in str(info.value)


@needs_ipython
def test_batch_mixed_submissions_gradebook_and_resume(assignment, tmp_path):
    subs = tmp_path / "subs"
    subs.mkdir()
    (subs / "alice.py").write_text(SOLUTION.read_text())
    (subs / "bob.py").write_text("def euler_angles_to_transform(xzx)\n")  # syntax error
    (subs / "carol.py").write_text("import os\nos._exit(1)\n")
    (subs / "dave").mkdir()  # an empty folder: nothing to grade
    (subs / "erin").mkdir()
    (subs / "erin" / "kinematics.ipynb").write_text(make_notebook(SOLUTION.read_text()))
    two = fast(assignment, names=["euler_angles_to_transform", "forward_kinematics"])
    out = tmp_path / "out"
    log = tmp_path / "progress.txt"
    with open(log, "w") as stream:
        book = grade_batch(subs, two, out, jobs=2, stream=stream)
    rows = {r["student"]: r for r in csv.DictReader(open(book))}
    assert list(rows) == ["alice", "bob", "carol", "dave", "erin"]
    totals = {name: float(row["total"]) for name, row in rows.items()}
    assert totals == {"alice": 20, "bob": 0, "carol": 0, "dave": 0, "erin": 20}
    assert rows["alice"]["euler_angles_to_transform"] == "10.0" and rows["alice"]["status"] == "graded"
    assert "SyntaxError" in json.loads((out / "bob" / "results.json").read_text())["tests"][0]["output"]
    progress = log.read_text()
    assert "5/5" in progress and re.search(r"submission/s\]|s/submission\]", progress)  # tqdm's count and rate
    stamp = (out / "alice" / "results.json").stat().st_mtime_ns
    (subs / "bob.py").write_text(SOLUTION.read_text())  # bob resubmits: only he is graded again
    with open(log, "w") as stream:
        grade_batch(subs, two, out, jobs=2, stream=stream)
    assert (out / "alice" / "results.json").stat().st_mtime_ns == stamp
    assert "alice: already graded" in log.read_text() and "bob: 20 / 20" in log.read_text()


def test_gradescope_bundle_end_to_end(assignment, tmp_path):
    """Unpack the bundle like Gradescope does and run run_autograder on the solution: full marks."""
    bundle = make_autograder_zip(assignment, tmp_path / "autograder.zip")
    ag = tmp_path / "autograder"
    with zipfile.ZipFile(bundle) as zf:
        names = zf.namelist()
        zf.extractall(ag / "source")
    assert "setup.sh" in names and "run_autograder" in names
    assert not any("solution" in n for n in names)
    assert "assignment/hidden/expected.npz" in names and "assignment/hidden/cases.toml" in names
    wheel = next(n for n in names if n.startswith("wheels/") and n.endswith(".whl"))
    with zipfile.ZipFile(ag / "source" / wheel) as whl:
        assert "kinlab/grading/sandbox.py" in whl.namelist()
    setup = (ag / "source" / "setup.sh").read_text()
    assert '"$SOURCE"/wheels/kinlab-*.whl' in setup and "go-rwx" in setup
    assert subprocess.run(["bash", "-n", str(ag / "source" / "setup.sh")]).returncode == 0
    run = ag / "run_autograder"
    run.write_bytes((ag / "source" / "run_autograder").read_bytes())
    run.chmod(0o755)
    (ag / "submission").mkdir()
    (ag / "submission" / "kinematics.py").write_text(SOLUTION.read_text())
    env = dict(os.environ, KINLAB_AUTOGRADER_ROOT=str(ag), KINLAB_PYTHON=sys.executable,
               PYTHONPATH=str(ag / "source" / wheel))  # fmt: skip
    r = subprocess.run([str(run)], env=env, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads((ag / "results" / "results.json").read_text())
    assert res["score"] == res["max_score"] == assignment.max_score, res["output"]
    assert (
        str(ag / "source" / wheel)
        in subprocess.run(
            [sys.executable, "-c", "import kinlab; print(kinlab.__file__)"],
            env=env,
            capture_output=True,
            text=True,
            cwd=tmp_path,
        ).stdout
    )
    for t in res["tests"]:
        assert set(t) >= {"name", "score", "max_score", "status", "output", "visibility", "extra_data"}
        assert t["extra_data"]["function"] in assignment.functions
        assert t["visibility"] == ("after_due_date" if t["extra_data"]["hidden"] else "visible")
    assert {"score", "max_score", "execution_time", "output", "tests"} <= set(res)


# --------------------------------------------------------------------------- what students really hand in
@needs_ipython
def test_notebook_with_matplotlib_first_cell_gets_full_marks(assignment, tmp_path):
    """As root the sandbox user cannot read /root/.pyenv: the fork server loads what the notebook imports."""
    nb = json.loads(make_notebook(SOLUTION.read_text()))
    first = {"cell_type": "code", "metadata": {}, "execution_count": None, "outputs": [],
             "source": ["%matplotlib inline\n", "import matplotlib.pyplot as plt\n", "import numpy as np"]}  # fmt: skip
    lines = ["plt.plot([1, 2])\n", "plt.show()\n", "display(np.eye(2))\n", "x = !ls\n", "np.dot?"]
    plot = {"cell_type": "code", "metadata": {}, "execution_count": None, "outputs": [], "source": lines}
    nb["cells"] = [first, nb["cells"][2], plot, *nb["cells"][3:]]  # the solution's own import cell replaced
    assert "import numpy" not in "".join(nb["cells"][1]["source"])
    (tmp_path / "kinematics.ipynb").write_text(json.dumps(nb))
    names = ["euler_angles_to_transform", "catmull_rom_interpolation"]
    res = grade_submission(tmp_path / "kinematics.ipynb", fast(assignment, names=names))
    assert res["score"] == res["max_score"] == 20, res["output"]
    assert "raised errors" not in res["output"] and "Note for the instructor" not in res["output"]


SCIPY_EULER = """import numpy as np
import scipy
import scipy as sp


def euler_angles_to_transform(xzx):
    T = np.eye(4)
    R = sp.spatial.transform.Rotation.from_euler("xzx", xzx, degrees=True).as_matrix()
    T[:3, :3] = scipy.linalg.polar(R)[0]
    return T
"""


def test_lazily_loaded_submodules_are_found_in_the_code_and_the_lazy_table(tmp_path):
    """``import scipy`` then ``scipy.spatial.transform`` loads the submodule on first use: the fork server
    must load it first where the sandbox user cannot read Python's files (a Python under /root)."""
    from kinlab.grading.sandbox import LAZY, attribute_modules

    (tmp_path / "kinematics.py").write_text(SCIPY_EULER + "from numpy import linalg as la\nla.norm.x\n")
    assert set(attribute_modules(read_submission(tmp_path / "kinematics.py").chunks)) == {
        "numpy.eye", "scipy.spatial.transform.Rotation.from_euler", "scipy.linalg.polar", "numpy.linalg.norm.x"
    }  # fmt: skip
    assert "matplotlib.backends.backend_agg" in LAZY["matplotlib"]
    assert {"scipy.spatial.transform", "scipy.optimize", "scipy.linalg", "scipy.interpolate"} <= set(LAZY["scipy"])


def test_scipy_submodules_used_lazily_get_full_marks(assignment, tmp_path, capfd, monkeypatch):
    """As root with a Python under /root, ``scipy.spatial`` read after ``import scipy`` was a ModuleNotFoundError."""
    import kinlab.grading.grader

    monkeypatch.setattr(kinlab.grading.grader, "_SAID", set())  # as if this were the process's first grading
    (tmp_path / "kinematics.py").write_text(SCIPY_EULER)
    graded = fast(assignment, names=["euler_angles_to_transform"])
    for _ in range(2):
        res = grade_submission(tmp_path / "kinematics.py", graded)
        assert res["score"] == 10, res["output"]
        assert "Note" not in res["output"]  # notes about the grading machine are not the student's
    from kinlab.grading.sandbox import _closed_python

    err = capfd.readouterr().err
    if IS_ROOT and _closed_python() is not None:  # said once per process, to the instructor (stderr)
        assert err.count(f"Note for the instructor: {_closed_python()} is closed to the sandbox user") == 1, err
    else:
        assert "Note for the instructor" not in err


@needs_ipython
def test_one_failing_statement_in_a_cell_costs_only_what_it_leaves_undefined(assignment, tmp_path):
    source = SOLUTION.read_text().replace("import numpy as np", "import not_a_module_anywhere\nimport numpy as np")
    (tmp_path / "a.py").write_text(source)
    nb = json.loads(make_notebook(source))
    (tmp_path / "b.ipynb").write_text(json.dumps(nb))
    names = ["euler_angles_to_transform", "forward_kinematics"]
    for sub in ("a.py", "b.ipynb"):
        res = grade_submission(tmp_path / sub, fast(assignment, names=names))
        assert res["score"] == 20 and "No module named 'not_a_module_anywhere'" in res["output"], res["output"]


@pytest.mark.skipif(not IS_ROOT, reason="the solution is protected from the sandbox user only as root")
def test_import_statements_never_preload_files_from_working_folders(assignment, tmp_path):
    """The fork server imports (as root) only installed modules, never the repository's own files."""
    from kinlab.grading.sandbox import submission_imports

    src = "from assignments.kinematics.solution.kinematics import *\nimport numpy.linalg\nfrom math import pi\n"
    (tmp_path / "kinematics.py").write_text(src)
    assert submission_imports(read_submission(tmp_path / "kinematics.py").chunks) == [
        "assignments.kinematics.solution.kinematics", "numpy.linalg", "math", "math.pi"
    ]  # fmt: skip
    res = grade_submission(tmp_path / "kinematics.py", fast(assignment, names=["euler_angles_to_transform"]))
    assert res["score"] == 0, res["output"]
    with Sandbox() as sb:  # what the instructor reads when an installed module cannot be loaded for the sandbox
        sb.import_failures = {"pandas": "PermissionError: [Errno 13] Permission denied: '/opt/site/pandas'"}
        note = sb.import_note()
    assert note.startswith("Note for the instructor") and "pandas: PermissionError" in note
    assert "where the sandbox user (uid " in note


def test_printing_a_lot_never_costs_points(assignment, tmp_path):
    flood = "    for i in range(40_000):\n        print('line', i, 'x' * 1000)\n"
    source = SOLUTION.read_text().replace(
        "    # BEGIN SOLUTION\n    c1, c2, c3", "    # BEGIN SOLUTION\n" + flood + "    c1, c2, c3"
    )
    assert source != SOLUTION.read_text()
    (tmp_path / "kinematics.py").write_text(source)  # 40 MB printed per case: more than the 32 MB file limit
    res = grade_submission(tmp_path / "kinematics.py", fast(assignment, names=["euler_angles_to_transform"]))
    assert res["score"] == 10, outputs(res, "euler_angles_to_transform")[:3000]
    out = outputs(res, "euler_angles_to_transform")
    assert "line 0 xxx" in out and "characters of output cut" in out and len(out) < 40_000


# --------------------------------------------------------------------------- instructor slips are errors
def spec_dir(tmp_path, toml, hidden=None):
    folder = tmp_path / "a"
    folder.mkdir(exist_ok=True)
    (folder / "assignment.toml").write_text(toml)
    if hidden is not None:
        (folder / "hidden").mkdir(exist_ok=True)
        (folder / "hidden" / "cases.toml").write_text(hidden)
    return folder


def test_unknown_keys_at_every_level_are_errors_with_a_close_match(tmp_path):
    ok = '[assignment]\nhidden_cases = "hidden/cases.toml"\n\n[functions.forward_kinematics]\npoints = 7\n'
    ok += 'args = ["skeleton"]\ncases = [{ rig = "finger" }]\n'
    good = "[functions.forward_kinematics]\ncases = [{ rig = 'finger', seed = 1 }]\n"
    assert load_assignment(spec_dir(tmp_path, ok, good)).functions["forward_kinematics"].points == 7
    fk = r"\[functions\.forward_kinematics\]"
    slips = {
        ok.replace("points = 7", "point = 7"): fk + ": unknown key 'point'; did you mean 'points'",
        ok.replace("[assignment]\n", "[assignment]\ntime_limt = 3\n"): "unknown key 'time_limt'; did you mean 'time_l",
        ok.replace("{ rig", "{ rigg = 1, rig"): r"case 1: unknown key 'rigg'; did you mean 'rig'",
        ok + "[function.x]\n": r"assignment\.toml: unknown key 'function'; did you mean 'functions'",
        ok.replace("points = 7", "tolerances = { value = { rtoll = 1 } }"): "unknown key 'rtoll'; did you mean 'rtol'",
        ok.replace("hidden/cases", "hiden/cases"): r"hidden_cases = 'hiden/cases.toml': .* does not exist",
    }
    for toml, message in slips.items():
        with pytest.raises(SpecError, match=message):
            load_assignment(spec_dir(tmp_path, toml, good))
    wrong = good.replace("[functions.forward_kinematics]", "[functions.forward_kinematic]")
    with pytest.raises(
        SpecError, match=r"cases\.toml \[functions\.forward_kinematic\].*did you mean 'forward_kinematics'"
    ):
        load_assignment(spec_dir(tmp_path, ok, wrong))
    with pytest.raises(SpecError, match="unknown key 'case'; did you mean 'cases'"):
        load_assignment(spec_dir(tmp_path, ok, good.replace("cases =", "case =")))
    assert not load_assignment(
        spec_dir(tmp_path, ok.replace("hidden/cases", "hiden/cases")), hidden=False
    ).hidden_loaded


def test_every_spec_key_is_documented_in_one_place():
    from kinlab.grading.spec import KEYS

    r = subprocess.run([sys.executable, "-m", "kinlab", "assignment", "keys"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0
    for keys in KEYS.values():
        for key in keys:
            assert f"| `{key}` |" in r.stdout
    toml = (ASSIGNMENT / "assignment.toml").read_text()
    used = set(re.findall(r"^(\w+) =", toml, re.M)) | set(re.findall(r"[{,] (\w+) = ", toml))
    documented = {k for keys in KEYS.values() for k in keys}
    outputs_named = {"f", "grad_f", "proj_z", "energy"}  # tolerances per output, documented with `tolerances`
    assert used - outputs_named <= documented, used - outputs_named - documented
    assert all(name in r.stdout for name in outputs_named)


def test_new_assignment_builds_and_its_solution_gets_full_marks(tmp_path):
    r = subprocess.run([sys.executable, "-m", "kinlab", "assignment", "new", str(tmp_path / "week1")],
                       capture_output=True, text=True, cwd=ROOT)  # fmt: skip
    assert r.returncode == 0, r.stderr
    a = load_assignment(tmp_path / "week1")
    assert not stale_files(a) and a.functions["rotate_about_z"].reference == "solution"
    res = grade_submission(a.solution, a)
    assert res["score"] == res["max_score"] == 100, res["output"]
    assert grade_submission(a.template, a)["score"] == 0
    inputs, _ = load_cases(a, False)
    assert inputs["rotate_about_z/public-0"]["degrees"] == 90  # the case's own literal argument
    with pytest.raises(SpecError, match="not empty"):
        from kinlab.grading.scaffold import new_assignment

        new_assignment(tmp_path / "week1")


def test_stale_assignment_is_refused_by_the_bundle_the_grader_and_check(assignment, tmp_path):
    copy = tmp_path / "kinematics"
    shutil.copytree(ASSIGNMENT, copy, ignore=shutil.ignore_patterns("build"))
    toml = copy / "assignment.toml"
    toml.write_text(toml.read_text().replace("seed = 2 }", "seed = 200 }"))  # a case edited, not rebuilt
    stale = load_assignment(copy)
    assert stale_files(stale) and copy / "public" / "cases.npz" in stale_files(stale)
    with pytest.raises(GraderError, match=r"out of date.*kinlab assignment build"):
        make_autograder_zip(stale, tmp_path / "autograder.zip")
    assert not (tmp_path / "autograder.zip").exists()
    with pytest.raises(GraderError, match=r"forward_kinematics/public-1.*kinlab assignment build"):
        grade_submission(SOLUTION, stale)
    r = subprocess.run([sys.executable, "-m", "kinlab", "check", str(copy / "kinematics.py")],
                       capture_output=True, text=True, cwd=ROOT)  # fmt: skip
    assert r.returncode == 1 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "out of date" in r.stderr


# --------------------------------------------------------------------------- points and visibility
def test_points_split_so_they_sum_exactly_and_hidden_results_stay_hidden(assignment, tmp_path):
    # correct on the public cases, wrong on the hidden "large angles" case only
    source = SOLUTION.read_text().replace(
        "    c1, c2, c3 = np.cos(np.deg2rad(xzx))",
        "    if max(abs(a) for a in xzx) > 360:\n        return np.eye(4)\n    c1, c2, c3 = np.cos(np.deg2rad(xzx))",
    )
    (tmp_path / "kinematics.py").write_text(source)
    res = grade_submission(tmp_path / "kinematics.py", fast(assignment, names=["euler_angles_to_transform"]))
    tests = res["tests"]
    assert [t["max_score"] for t in tests] == [2.0] * 5 and res["score"] == 8.0
    assert res["output"].splitlines()[-2:] == [
        "Visible cases: 6 / 6 points (hidden cases, 4 more points, are shown after the due date)",
        f"  {'euler_angles_to_transform':40s} 6 / 6",
    ]
    catmull = grade_submission(tmp_path / "kinematics.py", fast(assignment, names=["catmull_rom_interpolation"]))
    shares = [t["max_score"] for t in catmull["tests"]]
    assert len(shares) == 8 and round(sum(shares) * 100) == 1000 and max(shares) - min(shares) <= 0.011
    visible = dataclasses.replace(assignment, hidden_visibility="visible")
    res = grade_submission(tmp_path / "kinematics.py", fast(visible, names=["euler_angles_to_transform"]))
    assert "Score: 8 / 10" in res["output"]


def test_check_shows_public_points_per_function_and_refuses_unknown_names():
    cmd = [sys.executable, "-m", "kinlab", "check", str(SOLUTION), "--assignment", str(ASSIGNMENT)]
    r = subprocess.run([*cmd, "--function", "line_search", "--function", "copy_skeleton_at"],
                       capture_output=True, text=True, cwd=ROOT)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"  {'line_search':40s} 8 / 8 public  (of 10)" in r.stdout
    assert "public cases: 14.67 / 14.67 points (of 20 in all)" in r.stdout
    r = subprocess.run([*cmd, "--function", "line_serch"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 1 and "did you mean 'line_search'" in r.stderr and "Traceback" not in r.stderr


# --------------------------------------------------------------------------- batches
GRADESCOPE_METADATA = """\
submission_101:
  :submitters:
  - :name: Ada Lovelace
    :sid: '0001'
    :email: ada@example.edu
  :created_at: 2026-11-02 10:15:00.000000000 -08:00
  :score: 0.0
submission_102:
  :submitters:
  - :name: Alan Turing
    :sid: '0002'
    :email: alan@example.edu
  - :name: Grace Hopper
    :sid: '0003'
    :email: grace@example.edu
  :status: !ruby/object:Status
    name: processed
"""


def test_batch_resume_follows_the_assignment_force_and_gradescope_names(assignment, tmp_path):
    subs = tmp_path / "export"
    subs.mkdir()
    (subs / "submission_metadata.yml").write_text(GRADESCOPE_METADATA)
    for sid in ("101", "102"):
        (subs / f"submission_{sid}").mkdir()
        (subs / f"submission_{sid}" / "kinematics.py").write_text(SOLUTION.read_text())
    one = fast(assignment, names=["euler_angles_to_transform"])
    out, log = tmp_path / "out", tmp_path / "log.txt"

    def batch(a, **kw):
        with open(log, "w") as stream:
            return grade_batch(subs, a, out, jobs=2, stream=stream, **kw)

    rows = list(csv.DictReader(open(batch(one))))
    assert [(r["student"], r["sid"], r["email"], r["submission"]) for r in rows] == [
        ("Ada Lovelace", "0001", "ada@example.edu", "submission_101"),
        ("Alan Turing; Grace Hopper", "0002; 0003", "alan@example.edu; grace@example.edu", "submission_102"),
    ]
    batch(one)
    assert log.read_text().count("already graded") == 2
    batch(one, force=True)
    assert "already graded" not in log.read_text()
    copy = tmp_path / "kinematics"  # the instructor edits the assignment and rebuilds: old grades are stale
    shutil.copytree(ASSIGNMENT, copy, ignore=shutil.ignore_patterns("build"))
    toml = copy / "assignment.toml"
    toml.write_text(toml.read_text().replace("xzx = [0, 90, 0] }", "xzx = [0, 45, 0] }"))
    build_assignment(load_assignment(copy))
    batch(fast(load_assignment(copy), names=["euler_angles_to_transform"]))
    assert "already graded" not in log.read_text() and log.read_text().count("10 / 10") == 2


def test_ctrl_c_stops_a_batch_at_once_and_writes_the_gradebook_of_what_is_done(tmp_path):
    subs = tmp_path / "subs"
    subs.mkdir()
    (subs / "a_quick.py").write_text("def euler_angles_to_transform(xzx):\n    return 1\n")
    for name in ("b_slow", "c_slow", "d_slow"):
        (subs / f"{name}.py").write_text("while True:\n    pass\n")
    proc = subprocess.Popen(
        [sys.executable, "-m", "kinlab", "grade-batch", str(subs), "--assignment", str(ASSIGNMENT), "--out",
         str(tmp_path / "out")], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while not (tmp_path / "out" / "a_quick" / "results.json").exists():  # one graded, the next one hanging
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.1)
    time.sleep(1.0)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    assert time.monotonic() - t0 < 3.0, err  # "within a second", with room for a loaded machine
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert "1 of 4 submissions have results" in err and "Run the same command again" in err
    rows = {r["submission"]: r["status"] for r in csv.DictReader(open(tmp_path / "out" / "gradebook.csv"))}
    assert rows == {"a_quick": "graded", "b_slow": "missing", "c_slow": "missing", "d_slow": "missing"}
    deadline = time.monotonic() + 2.0  # a killed process takes a moment to end on a loaded machine
    while (left := [p for p in sandbox_processes() if p not in BEFORE_BATCH]) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not left, "a student process outlived Ctrl-C by 2 s"


BEFORE_BATCH = set(sandbox_processes()) if IS_ROOT else set()


# --------------------------------------------------------------------------- setup.sh without ensurepip
def test_setup_sh_installs_python3_venv_where_ensurepip_is_missing(tmp_path):
    """Ubuntu images without python3-venv have `python3 -m venv --help` but no ensurepip."""
    from kinlab.grading.bundle import SETUP_SH

    stubs = tmp_path / "bin"
    stubs.mkdir()
    (stubs / "python3").write_text(
        '#!/bin/bash\nif [ "$1" = "-c" ]; then exit 1; fi\nif [ "$3" = "--help" ]; then exit 0; fi\nexit 3\n'
    )  # like Ubuntu without python3-venv: `-m venv --help` works, `import ensurepip` fails
    (stubs / "apt-get").write_text(f'#!/bin/bash\necho "$@" >> {tmp_path}/apt.log\nexit 0\n')
    for p in stubs.iterdir():
        p.chmod(0o755)
    (tmp_path / "setup.sh").write_text(SETUP_SH)
    env = {"PATH": f"{stubs}:/usr/bin:/bin", "KINLAB_AUTOGRADER_ROOT": str(tmp_path / "ag")}
    r = subprocess.run(["bash", str(tmp_path / "setup.sh")], env=env, capture_output=True, text=True)
    assert r.returncode == 3  # it went on to `python3 -m venv` (the stub's exit status) after installing
    assert "install -y -q python3 python3-venv python3-pip" in (tmp_path / "apt.log").read_text()


def test_batch_tries_a_grader_failure_once_more_before_recording_it(assignment, tmp_path, monkeypatch):
    import kinlab.grading.batch as batch

    subs = tmp_path / "subs"
    subs.mkdir()
    (subs / "alice.py").write_text(SOLUTION.read_text())
    (subs / "bob.py").write_text(SOLUTION.read_text())
    real, calls = batch.grade_submission, {}

    def flaky(path, a):  # alice's first start fails (as a helper process can on a loaded machine); bob's always
        calls[path.stem] = calls.get(path.stem, 0) + 1
        if path.stem == "bob" or calls[path.stem] == 1:
            raise RuntimeError("the fork server did not start")
        return real(path, a)

    monkeypatch.setattr(batch, "grade_submission", flaky)
    two = fast(assignment, names=["euler_angles_to_transform", "forward_kinematics"])
    log = tmp_path / "progress.txt"
    with open(log, "w") as stream:
        book = grade_batch(subs, two, tmp_path / "out", jobs=1, stream=stream)
    rows = {r["student"]: r for r in csv.DictReader(open(book))}
    assert calls == {"alice": 2, "bob": 2}
    assert float(rows["alice"]["total"]) == 20 and rows["alice"]["status"] == "graded"
    assert float(rows["bob"]["total"]) == 0 and rows["bob"]["status"] == "grader error"
    assert "alice: the grader failed (RuntimeError: the fork server did not start); trying once more" in log.read_text()
