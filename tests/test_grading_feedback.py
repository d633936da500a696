"""What a student reads: every message a whole sentence, notes only where they are true, limits named."""

from __future__ import annotations

import dataclasses
import itertools
import re
import string
from pathlib import Path

import pytest

from kinlab.grading import grade_submission, load_assignment
from kinlab.grading.messages import MESSAGES, say

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "assignments" / "kinematics" / "solution" / "kinematics.py"
SAMPLES = {"reason": "no such file", "name": "kinematics.py", "sha": "0123456789ab", "package": "pandas",
           "statement": "import pandas as pd",
           "stop": "took longer than 5 s (wall clock) and was stopped", "function": "slerp", "defined": "np, lerp",
           "kb": 16, "memory_mb": 2048,
           "callees": "euler_angles_to_transform", "error": "ValueError: bad", "limit": 5.0, "signal": "SIGBUS",
           "status": 3, "time": "3 ms", "got": 12.5, "most": 20, "hidden": 7.5,
           "when": "shown after the due date",
           # the reasons of a wrong result, and the description of a call
           "output": "grad_f", "label": "the result", "want_shape": (12,), "got_shape": (4, 3),
           "hint": " (transposed?)", "count": 3, "size": 160, "first": (0, 1, 2), "atol": 1e-8, "rtol": 1e-6,
           "dtype": "float32", "where": "In [3]", "got_text": "0.5", "want_text": "0.25", "error_text": "0.25",
           "more": 4, "sigma": 0.125, "want": 0.25, "f0": 2.5, "f1": 1.5, "max_step": 1.0, "twice": 0.25, "j": 7,
           "value": 95.5, "lo": -45, "hi": 90, "e0": 2.5, "e": 0.5, "reference": " (the reference reaches 1e-12)",
           "gaps": "0.1, 0.2", "e_ref": 1e-12, "args": "skeleton", "rig": "robot-arm", "n": 7, "posed": " (posed)",
           "keys": "(0, [1, 2, 3])", "arg": "xzx", "bones": [6], "shape": (10, 3), "values": [10, 20, 30],
           "callee": "kinlab.forward_kinematics", "what": "slerp", "type": "list", "text": "[1, 2]"}  # fmt: skip
# Parts of a line that the feedback assembles (a reason after "Wrong result:", a row of values, an
# argument of the call, what a value is): phrases, not sentences of their own.
PHRASES = ("wrong_", "row_", "label_", "hint_", "arg_", "value_", "returned_", "forbidden_call",
           "statement_failed", "called")  # fmt: skip


@pytest.fixture(scope="module")
def assignment():
    return load_assignment(ROOT / "assignments" / "kinematics")


def grade(path, assignment, names, time_limit=5.0):
    """Grade only ``names``, with short time limits (a hang waits them out)."""
    funcs = {n: dataclasses.replace(f, time_limit=time_limit) for n, f in assignment.functions.items()}
    short = dataclasses.replace(assignment, functions=funcs, import_time_limit=time_limit)
    return grade_submission(path, short, only=names)


def outputs(results, function):
    return "\n".join(t["output"] for t in results["tests"] if t["extra_data"]["function"] == function)


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_every_message_renders_as_whole_sentences(name):
    fields = {f for _, f, _, _ in string.Formatter().parse(MESSAGES[name]) if f}
    assert fields <= set(SAMPLES), fields - set(SAMPLES)
    text = say(name, **{f: SAMPLES[f] for f in fields})
    assert "{" not in text and "  " not in text.strip()
    words = re.findall(r"[\w']+", text.lower())
    doubled = [a for a, b in itertools.pairwise(words) if a == b and len(a) > 1 and a.isalpha()]  # not "f: f(z)"
    assert not doubled, text  # no doubled word ("the process the cases")
    if name.startswith(PHRASES):
        assert not text.endswith("."), text  # the line that holds it is punctuated where it is assembled
    elif name.startswith(("stop_", "ended_", "no_network", "top_level_timeout")):  # they complete a sentence
        assert text[0].islower() and not text.endswith("."), text
        for subject in ("Your file's top-level code {stop}.", "No result: the process that ran the cases {stop}."):
            assert "code the" not in subject.format(stop=text) and "cases the" not in subject.format(stop=text)
    else:
        assert text[0].isupper() or MESSAGES[name].startswith(("(", "{")), text
        assert text.endswith((".", ":", ")")) or name in ("submission", "total"), text  # those two are labels


def test_stopped_top_level_code_and_a_process_that_ended_read_as_sentences(assignment, tmp_path):
    source = SOLUTION.read_text()
    (tmp_path / "hang.py").write_text(source + "\nimport time\ntime.sleep(60)\n")
    res = grade(tmp_path / "hang.py", assignment, ["euler_angles_to_transform"], 2.0)
    assert res["score"] == 10, res["output"]  # what was defined before the slow statement is graded
    assert "this statement was stopped: your file's top-level code took longer than 2 s" in res["output"]
    assert "top-level code the submission's" not in res["output"]
    exits = source.replace("    T[:3, :3] = rx3 @ rz2 @ rx1\n", "    T[:3, :3] = rx3 @ rz2 @ rx1\n    os._exit(3)\n")
    (tmp_path / "exits.py").write_text("import os\n" + exits)
    out = outputs(grade(tmp_path / "exits.py", assignment, ["euler_angles_to_transform"]), "euler_angles_to_transform")
    assert "No result: the process that ran the cases ended the Python process itself (exit status 3" in out, out


def test_the_callee_note_appears_only_when_the_function_called_it_and_also_on_errors(assignment, tmp_path):
    source = SOLUTION.read_text()
    inline = source.replace("above @ rest @ euler_angles_to_transform(skeleton.xzx[i])", "above @ rest @ _rot(i)")
    inline += "\n\ndef _rot(i):\n    return np.eye(4)\n"  # wrong on purpose: its own rotation, never the callee
    (tmp_path / "inline.py").write_text(inline)
    res = grade(tmp_path / "inline.py", assignment, ["forward_kinematics"])
    out = outputs(res, "forward_kinematics")
    assert "Wrong result" in out and "Graded with kinlab's" not in out, out
    assert "Graded with kinlab's euler_angles_to_transform" in outputs(
        grade(SOLUTION, assignment, ["forward_kinematics"]), "forward_kinematics"
    )
    # A consistently transposed Jacobian: the objective, written for it, fails with kinlab's Jacobian.
    transposed = source.replace("    return J\n", "    return J.T\n").replace(
        "return J.T @ (2 * (transformed_tips(posed, b) - xb0))", "return J @ (2 * (transformed_tips(posed, b) - xb0))"
    )
    (tmp_path / "transposed.py").write_text(transposed)
    name = "end_effectors_objective_and_gradient"
    out = outputs(grade(tmp_path / "transposed.py", assignment, [name], 10.0), name)
    assert "It raised an error" in out and "matmul" in out, out
    assert re.search(r"Graded with kinlab's [\w, ]*kinematics_jacobian[^)]*instead, it passes too", out), out


def test_memory_errors_name_the_limit_and_truncated_appears_only_when_output_was_cut(assignment, tmp_path):
    source = SOLUTION.read_text()
    big = "    print('hello')\n    big = np.ones((1 << 29,))\n"  # 4 GiB: fine on a laptop, not under the cap
    hog = source.replace("    T = np.eye(4)\n", big + "    T = np.eye(4)\n", 1)
    (tmp_path / "hog.py").write_text(hog)
    out = outputs(grade(tmp_path / "hog.py", assignment, ["euler_angles_to_transform"]), "euler_angles_to_transform")
    assert "MemoryError" in out and "the grader caps memory at memory_limit_mb = 2048 MB" in out, out
    assert "Output printed while grading euler_angles_to_transform:\n    hello" in out and "truncated" not in out, out


def test_a_module_missing_on_the_grader_is_named_in_every_case_it_costs(assignment, tmp_path):
    source = SOLUTION.read_text().replace("import numpy as np\n", "import numpy as np\nimport pandas as pd\n", 1)
    source = source.replace("    T = np.eye(4)\n", "    T = np.eye(4) + 0 * pd.Series([0.0]).sum()\n", 1)
    (tmp_path / "kinematics.py").write_text(source)
    res = grade(tmp_path / "kinematics.py", assignment, ["euler_angles_to_transform", "catmull_rom_interpolation"])
    costs = [t["output"] for t in res["tests"] if t["extra_data"]["function"] == "euler_angles_to_transform"]
    assert costs and all("pandas is not installed where this is graded: `import pandas as pd` failed" in o
                         for o in costs), costs  # fmt: skip
    assert "pandas is not installed" not in outputs(res, "catmull_rom_interpolation")
    assert res["extra_data"]["functions"]["catmull_rom_interpolation"] == 10
