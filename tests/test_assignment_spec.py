"""assignment.toml: every value checked against the one table of keys (kinds, ranges, defaults),
which `kinlab assignment keys`, the README's instructor section and the sandbox's limits share."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from kinlab.grading import SpecError, load_assignment
from kinlab.grading.sandbox import Limits
from kinlab.grading.spec import ARGUMENTS, KEYS, REQUIRED, keys_table

ROOT = Path(__file__).resolve().parents[1]

SPEC = """[assignment]
hidden_cases = "hidden/cases.toml"
rtol = 1e-6

[functions.euler_angles_to_transform]
points = 10
args = ["xzx"]
forbidden = ["kinlab.rotations.euler_angles_to_rotation"]
cases = [{ name = "bend", xzx = [0, 90, 0] }, { name = "random", xzx = "random", seed = 1 }]

[functions.forward_kinematics]
args = ["skeleton"]
cases = [{ name = "finger at rest", rig = "finger" }]
"""
HIDDEN = """[functions.euler_angles_to_transform]
cases = [{ name = "hidden: random", xzx = "random", seed = 2 }]
"""


def spec_dir(tmp_path: Path, toml: str = SPEC, hidden: str = HIDDEN) -> Path:
    folder = tmp_path / "week1"
    (folder / "hidden").mkdir(parents=True, exist_ok=True)
    (folder / "assignment.toml").write_text(toml)
    (folder / "hidden" / "cases.toml").write_text(hidden)
    return folder


def error(tmp_path: Path, toml: str = SPEC, hidden: str = HIDDEN) -> str:
    with pytest.raises(SpecError) as info:
        load_assignment(spec_dir(tmp_path, toml, hidden))
    assert isinstance(info.value, ValueError)
    return str(info.value)


def test_the_example_spec_loads_with_the_table_defaults(tmp_path):
    a = load_assignment(spec_dir(tmp_path))
    fk = a.functions["forward_kinematics"]
    assert fk.points == KEYS["[functions.NAME]"]["points"].default and fk.rtol == 1e-6
    assert a.time_limit == KEYS["[assignment]"]["time_limit"].default == Limits().wall == Limits().cpu
    assert a.import_time_limit == Limits().import_wall and a.memory_limit_mb == Limits().memory_mb
    assert a.output_limit_kb == Limits().output_kb and a.student_packages == []


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "points = 10",
            "points = -20",
            r"assignment\.toml \[functions\.euler_angles_to_transform\]\.points = -20; expected a number >= 0",
        ),
        ("rtol = 1e-6", "rtol = -1", r"assignment\.toml \[assignment\]\.rtol = -1; expected a number >= 0"),
        ("rtol = 1e-6", "time_limit = 0", r"assignment\.toml \[assignment\]\.time_limit = 0; expected a number > 0"),
        ("rtol = 1e-6", 'rtol = "1e-9"', r"rtol = '1e-9'; expected a number; remove the quotes"),
        ("points = 10", "points = true", r"points = True; expected a number$"),
        (
            "points = 10",
            "tolerances = { vaule = { rtol = 1 } }",
            r"tolerances .*unknown key 'vaule'; did you mean 'value'",
        ),
        (
            "points = 10",
            "tolerances = { value = { atol = -1 } }",
            r"tolerances\.value: atol = -1; expected a number >= 0",
        ),
        (
            '"kinlab.rotations.euler_angles_to_rotation"',
            '"kinlab.rotations.euler_angles_to_rotatoin"',
            r"forbidden: 'kinlab\.rotations\.euler_angles_to_rotatoin' is not a function .* nothing would be enforced",
        ),
        ('name = "random"', 'name = "bend"', r"two cases are named 'bend'.*euler_angles_to_transform/public-1"),
        (
            'rig = "finger"',
            'rig = "fingr"',
            r"assignment\.toml \[functions\.forward_kinematics\] case 'finger at rest': rig = 'fingr' is not a demo "
            r"rig; did you mean 'finger'\? \(the rigs: .*robot-arm",
        ),
        ("seed = 1 }", "seed = -1 }", r"case 'random': seed = -1; expected a number >= 0"),
        ('xzx = "random"', 'xzx = "randon"', r"xzx = 'randon'; expected one of .*; did you mean 'random'\?"),
        ("rtol = 1e-6", 'hidden_visibility = "after_due"', r"did you mean 'after_due_date'"),
        ("rtol = 1e-6", 'student_packages = ["pandas", "not a package!"]', r"student_packages has 'not a package!'"),
        (
            'cases = [{ name = "finger at rest", rig = "finger" }]',
            "",
            r"\[functions\.forward_kinematics\]: no cases; expected a list of tables",
        ),
    ],
)
def test_values_are_checked_naming_the_file_key_value_and_what_is_right(tmp_path, old, new, message):
    assert SPEC.count(old) == 1
    assert re.search(message, error(tmp_path, SPEC.replace(old, new))), error(tmp_path, SPEC.replace(old, new))


def test_a_function_needs_public_cases_even_with_hidden_ones(tmp_path):
    toml = SPEC.replace('cases = [{ name = "bend", xzx = [0, 90, 0] }, { name = "random", xzx = "random", seed = 1 }]',
                        "")  # fmt: skip
    assert "[functions.euler_angles_to_transform]: no cases" in error(tmp_path, toml)


def test_duplicate_names_across_public_and_hidden_cases(tmp_path):
    hidden = HIDDEN.replace("hidden: random", "bend")
    assert "two cases are named 'bend'" in error(tmp_path, hidden=hidden)


def test_a_function_renamed_in_the_spec_names_the_hidden_file_and_the_old_name(tmp_path):
    toml = SPEC.replace("functions.euler_angles_to_transform]", "functions.euler_angles_to_matrix]")
    msg = error(tmp_path, toml.replace('forbidden = ["kinlab.rotations.euler_angles_to_rotation"]', ""))
    path = str((tmp_path / "week1" / "hidden" / "cases.toml").resolve())
    assert path in msg and "euler_angles_to_transform" in msg and "does not grade" in msg, msg
    assert "did you mean 'euler_angles_to_matrix'" in msg


def test_student_packages_are_read(tmp_path):
    a = load_assignment(spec_dir(tmp_path, SPEC.replace("rtol = 1e-6", 'student_packages = ["sympy>=1.12", "pandas"]')))
    assert a.student_packages == ["sympy>=1.12", "pandas"]


# --------------------------------------------------------------------------- one table: keys, checks, docs
def _with(table: str, key: str, value: str) -> str:
    """SPEC with ``key = value`` set in ``table`` (the first function for [functions.NAME])."""
    if table == "[assignment]":
        lines = [line for line in SPEC.splitlines() if not line.startswith(f"{key} =")]
        return "\n".join(lines).replace("[assignment]\n", f"[assignment]\n{key} = {value}\n", 1) + "\n"
    head = "[functions.euler_angles_to_transform]\n"
    lines = [line for line in SPEC.splitlines() if not line.startswith(f"{key} =")]
    return "\n".join(lines).replace(head, f"{head}{key} = {value}\n", 1) + "\n"


def _outside(key) -> str:
    """A TOML value of the key's kind just outside its range."""
    if key.choices:
        return '"' + key.choices[0] + 'x"'
    return f"{key.low if key.above else key.low - 1:g}"


@pytest.mark.parametrize("table", ["[assignment]", "[functions.NAME]"])
def test_every_range_and_kind_in_the_table_is_what_the_checks_enforce(tmp_path, table):
    for key in KEYS[table].values():
        if key.name in ("cases", "args", "returns", "check"):  # the shape of the function itself
            continue
        if key.low is not None or key.choices:
            msg = error(tmp_path, _with(table, key.name, _outside(key)))
            assert f"{table.split('.')[0].strip('[]')}" in msg and f"{key.name} = " in msg, msg
            assert key.range_text.split(",")[0] in msg, (key.name, msg)
        if key.low is not None:  # the boundary itself is allowed where the range is >= low
            value = f"{key.low + 1 if key.above else key.low:g}"
            load_assignment(spec_dir(tmp_path, _with(table, key.name, value)))
        wrong = "[1, 2]" if key.kind in ("str", "number", "int") else '"text"'
        msg = error(tmp_path, _with(table, key.name, wrong))
        assert f"{key.name} = " in msg and "expected" in msg, msg


def test_readme_keys_command_and_table_agree():
    r = subprocess.run([sys.executable, "-m", "kinlab", "assignment", "keys"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == keys_table().strip()
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Grading an assignment", 1)[1].split("\n## ", 1)[0]
    for table in ("[assignment]", "[functions.NAME]"):
        for key in KEYS[table].values():
            row = f"| `{key.name}` | {key.kind} | {key.default_text} | {key.range_text} | {key.doc} |"
            assert row in section, f"README's instructor section lacks (or differs from) the row:\n{row}"
            assert row in r.stdout
    for key in KEYS["case"]:
        assert f"`{key}`" in r.stdout
    for arg in ARGUMENTS.values():  # the argument names kinlab builds, as the runner and the cases read them
        printed = r.stdout.split("### arguments", 1)[1].splitlines()
        row = next(line for line in printed if line.startswith(f"| `{arg.name}` |"))
        assert row in section, f"README's instructor section lacks (or differs from) the row:\n{row}"
    required = [k.name for t in KEYS.values() for k in t.values() if k.default is REQUIRED]
    assert "cases" in required


def test_student_packages_go_into_the_bundles_requirements(tmp_path):
    import zipfile

    from kinlab.grading import build_assignment
    from kinlab.grading.bundle import make_autograder_zip
    from kinlab.grading.scaffold import new_assignment

    folder = new_assignment(tmp_path / "week1")
    toml = folder / "assignment.toml"
    toml.write_text(toml.read_text().replace("[assignment]\n", '[assignment]\nstudent_packages = ["sympy>=1.12"]\n'))
    a = load_assignment(folder)
    build_assignment(a)
    with zipfile.ZipFile(make_autograder_zip(a, tmp_path / "autograder.zip")) as zf:
        requirements = zf.read("requirements.txt").decode().splitlines()
    assert "sympy>=1.12" in requirements and any(r.startswith("numpy") for r in requirements)


def test_a_misspelt_argument_name_is_named_with_the_one_kinlab_builds(tmp_path):
    """`args = ["skeletn"]` is taken for a literal argument of the instructor's own; the error at build
    time then says which argument kinlab would build (an instructor's typo, not a missing value)."""
    from kinlab.grading.cases import build_inputs

    a = load_assignment(spec_dir(tmp_path, SPEC.replace('args = ["skeleton"]', 'args = ["skeletn"]')))
    spec = a.functions["forward_kinematics"]
    with pytest.raises(SpecError, match=r"no value for argument 'skeletn'; did you mean 'skeleton'"):
        build_inputs(spec, spec.cases[0])
    fine = a.functions["euler_angles_to_transform"]
    assert build_inputs(fine, fine.cases[0])["xzx"].tolist() == [0, 90, 0]
