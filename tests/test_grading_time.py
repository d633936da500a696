"""Time limits per case, and top-level code that never ends: what is slow costs only itself."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import tempfile
from pathlib import Path

import pytest
from grading_marks import needs_ipython

from kinlab.grading import grade_submission, load_assignment
from kinlab.grading.template import make_notebook

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "assignments" / "kinematics" / "solution" / "kinematics.py"
NAME = "euler_angles_to_transform"


@pytest.fixture(scope="module")
def assignment():
    a = load_assignment(ROOT / "assignments" / "kinematics")
    funcs = {n: dataclasses.replace(f, time_limit=1.0) for n, f in a.functions.items()}
    return dataclasses.replace(a, functions=funcs, import_time_limit=2.0)


def cases_of(res, name):
    return [t for t in res["tests"] if t["extra_data"]["function"] == name]


@pytest.mark.parametrize("slow", ["while True:\n            pass", "import time\n        time.sleep(60)"])
def test_a_slow_case_fails_alone_with_a_message_that_says_the_limit_is_per_case(assignment, tmp_path, slow):
    """Slow only when θ2 = 90: that case fails, its limit named; the function's other cases pass."""
    source = SOLUTION.read_text().replace(
        "    c1, c2, c3 = np.cos", f"    if xzx[1] == 90:\n        {slow}\n    c1, c2, c3 = np.cos", 1
    )
    (tmp_path / "kinematics.py").write_text(source)
    res = grade_submission(tmp_path / "kinematics.py", assignment, only=[NAME])
    tests = cases_of(res, NAME)
    slow_cases = [t for t in tests if "xzx = [0.0, 90.0, 0.0]" in t["output"]]
    assert slow_cases and all(t["status"] == "failed" for t in slow_cases)
    assert all(t["status"] == "passed" for t in tests if t not in slow_cases), [t["output"] for t in tests]
    text = slow_cases[0]["output"]
    limit = "used more than 1 s of CPU time" if "while" in slow else "took longer than 11 s (wall clock"
    assert f"It was stopped: this case {limit}" in text and "the limit is per case" in text, text
    assert re.search(r"The reference takes \d+ (µs|ms) here\.", text), text


@needs_ipython
def test_top_level_code_that_never_ends_costs_only_what_it_leaves_undefined(assignment, tmp_path):
    nb = json.loads(make_notebook(SOLUTION.read_text()))
    forever = {
        "cell_type": "code",
        "metadata": {},
        "execution_count": 9,
        "outputs": [],
        "source": ["while True:\n", "    pass"],
    }
    nb["cells"].append(forever)
    (tmp_path / "kinematics.ipynb").write_text(json.dumps(nb))
    names = ["euler_angles_to_transform", "forward_kinematics", "catmull_rom_interpolation"]
    res = grade_submission(tmp_path / "kinematics.ipynb", assignment, only=names)
    assert res["score"] == res["max_score"] == 30, res["output"]
    assert "In [9], line 1 failed: this statement was stopped: your file's top-level code took longer than 2 s " \
           "(import_time_limit)" in res["output"], res["output"]  # fmt: skip


@pytest.fixture
def tally():
    """A file that the sandbox user may append to: each run of a submission's top-level code adds a line."""
    folder = Path(tempfile.mkdtemp(dir="/tmp"))
    folder.chmod(0o777)
    yield folder / "runs.txt"
    shutil.rmtree(folder, ignore_errors=True)


def _counting(source: str, tally: Path) -> str:
    return f"with open({str(tally)!r}, 'a') as _f:\n    _f.write('ran\\n')\n\n" + source


def test_top_level_code_runs_once_per_submission_not_once_per_function(assignment, tmp_path, tally):
    (tmp_path / "kinematics.py").write_text(_counting(SOLUTION.read_text(), tally))
    res = grade_submission(tmp_path / "kinematics.py", assignment)
    assert res["score"] == res["max_score"], res["output"]
    assert tally.read_text() == "ran\n"  # ten functions, one run of the file


def test_a_function_that_kills_its_process_costs_only_its_own_cases(assignment, tmp_path, tally):
    """The process dies in catmull_rom_interpolation (graded fourth; no other function calls it): its
    cases fail with the reason, the functions after it are graded in a fresh process (which runs the
    top-level code again), and every other case passes."""
    name = "catmull_rom_interpolation"
    source = re.sub(rf"(def {name}\(.*\):\n)", r"\1    import os\n    os._exit(3)\n", SOLUTION.read_text(), count=1)
    assert "os._exit(3)" in source
    (tmp_path / "kinematics.py").write_text(_counting(source, tally))
    res = grade_submission(tmp_path / "kinematics.py", assignment)
    assert list(assignment.functions).index(name) not in (0, len(assignment.functions) - 1)
    dead = cases_of(res, name)
    assert dead and all(t["status"] == "failed" for t in dead)
    assert "exit status 3" in dead[0]["output"], dead[0]["output"]
    lost = [t["name"] for t in res["tests"] if t["status"] != "passed" and t not in dead]
    assert not lost, lost
    assert tally.read_text() == "ran\nran\n"
