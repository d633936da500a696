"""Pictures in the feedback: a failing visible FK, skinning or IK case shows the student's result
beside the reference (Gradescope's "html" output), hidden cases never; the geometry drawn checked
against the conventions, the HTML against an allow-list sanitiser, results.json against
Gradescope's format, and ``kinlab check --html``."""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import re
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jsonschema
import nh3
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import kinlab as kl
from kinlab.cli import main
from kinlab.grading import grade_submission, load_assignment, pictures
from kinlab.grading.build import _why
from kinlab.grading.cases import decode_skeleton
from kinlab.grading.grader import load_cases, write_results
from kinlab.notebook.look import CAMERA_DIRECTION, CAMERA_UP

pytest.importorskip("matplotlib", reason="pictures are drawn with matplotlib (the jupyter extra)")
from PIL import Image  # matplotlib's own dependency

ROOT = Path(__file__).resolve().parents[1]
ASSIGNMENT = ROOT / "assignments" / "kinematics"
SOLUTION = ASSIGNMENT / "solution" / "kinematics.py"
PICTURED = ["forward_kinematics", "transformed_tips", "linear_blend_skinning", "projected_gradient_descent"]

# One student's mistakes, one per pictured function, appended to the solution (the later definitions win).
MISTAKES = """

def forward_kinematics(skeleton):
    print("<b>debug</b> & <script>alert(1)</script>")  # student output is text, never markup
    T = np.zeros((len(skeleton.parent), 4, 4))
    for i in skeleton.order:
        p = skeleton.parent[i]
        parent_T = np.eye(4) if p == -1 else T[p]
        T[i] = parent_T @ skeleton.rest_T[i] @ euler_angles_to_transform(skeleton.xzx[i])  # forgot rest_T^-1
    return T


def transformed_tips(skeleton, b):
    T = forward_kinematics(skeleton)
    out = []
    for i in b:
        M = T[i] @ skeleton.rest_T[i]
        out.extend(M[:3, 3])  # the tail: forgot to walk the bone's length along x
    return np.array(out)


def linear_blend_skinning(V, skeleton, T, W):
    Vh = np.c_[V, np.ones(len(V))]
    out = np.zeros((len(V), 3))
    for k in range(W.shape[1]):
        out += W[:, [k]] * (Vh @ T[k].T)[:, :3]  # weight column k taken as bone k (not via weight_index)
    return out


def projected_gradient_descent(f, grad_f, proj_z, max_iters, z):
    z = np.array(z, dtype=float)
    for _ in range(max_iters):
        dz = -grad_f(z)
        sigma = line_search(f, proj_z, z, dz, 10000.0)
        if sigma == 0:
            break
        z_new = proj_z(z + sigma * dz)  # never stored back in z
    return z
"""

# Gradescope's results.json, as its autograder specification describes it (the keys kinlab writes).
_VISIBILITY = {"enum": ["hidden", "after_due_date", "after_published", "visible"]}
_FORMAT = {"enum": ["text", "html", "simple_format", "md", "ansi"]}
GRADESCOPE = {
    "type": "object",
    "properties": {
        "score": {"type": "number"},
        "max_score": {"type": "number"},
        "execution_time": {"type": "number"},
        "output": {"type": "string"},
        "output_format": _FORMAT,
        "test_output_format": _FORMAT,
        "test_name_format": _FORMAT,
        "visibility": _VISIBILITY,
        "stdout_visibility": _VISIBILITY,
        "extra_data": {"type": "object"},
        "tests": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["name", "score", "max_score", "status", "output", "visibility"],
                "additionalProperties": False,
                "properties": {
                    "score": {"type": "number"},
                    "max_score": {"type": "number"},
                    "status": {"enum": ["passed", "failed"]},
                    "name": {"type": "string"},
                    "name_format": _FORMAT,
                    "number": {"type": "string"},
                    "output": {"type": "string"},
                    "output_format": _FORMAT,
                    "tags": {"type": "array", "items": {"type": "string"}},
                    "visibility": _VISIBILITY,
                    "extra_data": {"type": "object"},
                },
            },
        },
    },
    "additionalProperties": False,
}
# What the feedback may use: nothing that runs, links or styles; images only as PNG data.
ALLOWED = {"tags": {"pre", "p", "img"}, "attributes": {"img": {"src", "alt", "width", "height"}}}


def sanitised(fragment: str, tags=ALLOWED["tags"], attributes=ALLOWED["attributes"]) -> str:
    return nh3.clean(fragment, tags=set(tags), attributes=attributes, url_schemes={"data"}, link_rel=None)


def png_of(output: str) -> bytes:
    (data,) = re.findall(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"', output)
    return base64.b64decode(data, validate=True)


@pytest.fixture(scope="module")
def assignment():
    return load_assignment(ASSIGNMENT)


@pytest.fixture(scope="module")
def submission(tmp_path_factory):
    path = tmp_path_factory.mktemp("student") / "kinematics.py"
    path.write_text(SOLUTION.read_text() + MISTAKES)
    return path


@pytest.fixture(scope="module")
def results(assignment, submission):
    return grade_submission(submission, assignment, only=PICTURED)


def test_failing_visible_cases_carry_a_small_picture_and_the_rest_plain_text(results):
    tests = results["tests"]
    assert {t["extra_data"]["function"] for t in tests} == set(PICTURED)
    for t in tests:
        drawn = t["status"] == "failed" and not t["extra_data"]["hidden"]
        assert t["output_format"] == ("html" if drawn else "text"), t["name"]
        if not drawn:
            assert "<img" not in t["output"]
            continue
        png = png_of(t["output"])
        assert len(png) <= pictures.MAX_BYTES
        with Image.open(io.BytesIO(png)) as im:
            assert im.format == "PNG" and im.size == (2 * pictures.PANEL_PX, pictures.PANEL_PX)
            left, right = np.split(np.asarray(im.convert("RGB")), 2, axis=1)
        assert not np.array_equal(left, right)  # the mistake shows
    assert (
        sum(t["output_format"] == "html" for t in tests)
        == sum(t["status"] == "failed" and not t["extra_data"]["hidden"] for t in tests)
        >= len(PICTURED)
    )


def test_results_json_validates_against_gradescopes_format(results, tmp_path):
    write_results(results, tmp_path / "results.json")
    jsonschema.validate(json.loads((tmp_path / "results.json").read_text()), GRADESCOPE)
    with pytest.raises(jsonschema.ValidationError):  # the schema does check the tests' formats
        jsonschema.validate({"tests": [{**results["tests"][0], "output_format": "svg"}]}, GRADESCOPE)


def test_the_html_passes_an_allow_list_sanitiser_and_student_output_stays_text(results):
    html_tests = [t for t in results["tests"] if t["output_format"] == "html"]
    for t in html_tests:
        assert sanitised(t["output"]) == t["output"], t["name"]
    first = next(t for t in html_tests if t["extra_data"]["case"] == "forward_kinematics/public-0")
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in first["output"] and "<script" not in first["output"]
    assert "<b>" not in first["output"]
    assert "<script>alert(1)</script>" in pictures.feedback_text(first)  # the terminal shows what was printed


@given(st.text())
def test_the_text_of_an_html_test_is_its_text_feedback(text):
    test = {"output": pictures.html_feedback(text, b"\x89PNG", "f"), "output_format": "html"}
    assert pictures.feedback_text(test) == text
    assert pictures.feedback_text({"output": text, "output_format": "text"}) == text


def test_a_hidden_case_gets_no_picture_and_no_reference_data(results, assignment, submission):
    """Every number a hidden case's feedback shows is one the student's own function returned."""
    cases, _ = load_cases(assignment, hidden=True)
    student: dict = {}
    exec(compile(submission.read_text(), str(submission), "exec"), student)
    own_fk, student["forward_kinematics"] = student["forward_kinematics"], kl.forward_kinematics
    returned = {  # graded as the grader does: transformed_tips with kinlab's forward_kinematics
        "forward_kinematics": lambda skel, i: own_fk(skel),
        "transformed_tips": lambda skel, i: student["transformed_tips"](skel, i["b"]),
        "linear_blend_skinning": lambda skel, i: student["linear_blend_skinning"](i["V"], skel, i["T"], i["W"]),
    }
    hidden = [t for t in results["tests"] if t["extra_data"]["hidden"]]
    assert {t["extra_data"]["function"] for t in hidden} == set(PICTURED)
    assert all(t["status"] == "failed" for t in hidden)
    compared = 0
    for t in hidden:
        assert t["output_format"] == "text" and "<img" not in t["output"] and "data:" not in t["output"]
        assert not re.search(r"expected -?\d|reference reaches", t["output"]), t["output"]
        function, key = t["extra_data"]["function"], t["extra_data"]["case"]
        if function in returned:
            own = {f"{x:.6g}" for x in np.ravel(returned[function](decode_skeleton(cases[key]), cases[key]))}
            shown = set(re.findall(r"-?\d+\.\d+(?:e[-+]\d+)?", t["output"]))
            assert shown <= own, (shown - own, t["output"])
            compared += len(shown)
    assert compared >= 6  # the feedback does show numbers: the student's


def test_a_hidden_case_is_drawn_once_it_is_visible(assignment, submission):
    visible = dataclasses.replace(assignment, hidden_visibility="visible")
    res = grade_submission(submission, visible, only=["forward_kinematics"])
    hidden = [t for t in res["tests"] if t["extra_data"]["hidden"]]
    assert hidden and all(t["visibility"] == "visible" and t["output_format"] == "html" for t in hidden)


def test_a_correct_submission_draws_nothing_and_the_cap_holds(assignment, submission, monkeypatch):
    calls = []
    render = pictures.render
    monkeypatch.setattr(pictures, "render", lambda panels: calls.append(1) or render(panels))
    res = grade_submission(SOLUTION, assignment, only=["forward_kinematics", "linear_blend_skinning"])
    assert res["score"] == res["max_score"] and not calls
    monkeypatch.setattr(pictures, "MAX_PICTURES", 2)
    res = grade_submission(submission, assignment, only=["forward_kinematics", "transformed_tips"])
    assert len(calls) == 2 and [t["output_format"] for t in res["tests"]].count("html") == 2
    monkeypatch.setattr(pictures, "available", lambda: False)  # no matplotlib: the same feedback, as text
    res = grade_submission(submission, assignment, only=["forward_kinematics"])
    assert all(t["output_format"] == "text" for t in res["tests"]) and len(calls) == 2


# ---- the geometry drawn, against the conventions (SPEC.md), computed another way


@pytest.fixture(scope="module")
def inputs(assignment):
    cases, expected = load_cases(assignment, hidden=False)
    return cases, expected


def _spec_and_case(assignment, inputs, function, index):
    spec = assignment.functions[function]
    key = [c for c in spec.cases if not c.hidden][index].key
    return spec, inputs[0][key], inputs[1][key]


@given(seed=st.integers(0, 2**32 - 1))
def test_fk_pictures_draw_each_bone_from_tail_to_tip_with_the_returned_transforms(assignment, inputs, seed):
    spec, case_in, want = _spec_and_case(assignment, inputs, "forward_kinematics", 2)
    T = np.random.default_rng(seed).normal(size=want["value"].shape)  # any transforms, rigid or not
    yours, reference = pictures.case_panels(spec, case_in, {"value": T}, want)
    rest, length = case_in["skeleton.rest_T"], case_in["skeleton.length"]
    for i in range(len(length)):
        M = T[i] @ rest[i]
        np.testing.assert_allclose(yours.bones[i, 0], M[:3, 3], atol=1e-12)
        np.testing.assert_allclose(yours.bones[i, 1], (M @ [length[i], 0, 0, 1])[:3], atol=1e-12)
    np.testing.assert_allclose(reference.bones[:, 1], kl.tips(decode_skeleton(case_in)), atol=1e-12)


def test_tips_skinning_and_ik_pictures_draw_the_returned_points_and_poses(assignment, inputs):
    spec, case_in, want = _spec_and_case(assignment, inputs, "transformed_tips", 1)
    yours, _ = pictures.case_panels(spec, case_in, {"value": want["value"] + 1.0}, want)
    np.testing.assert_allclose(yours.points, want["value"].reshape(-1, 3) + 1.0)
    spec, case_in, want = _spec_and_case(assignment, inputs, "linear_blend_skinning", 0)
    yours, _ = pictures.case_panels(spec, case_in, {"value": case_in["V"]}, want)
    np.testing.assert_array_equal(yours.points, case_in["V"])
    spec, case_in, want = _spec_and_case(assignment, inputs, "projected_gradient_descent", 1)
    z = case_in["z"]
    yours, reference = pictures.case_panels(spec, case_in, {"value": z}, want)
    skel = decode_skeleton(case_in)
    np.testing.assert_allclose(yours.points.ravel(), kl.transformed_tips(skel.at(z), case_in["b"]), atol=1e-12)
    np.testing.assert_array_equal(reference.goals.ravel(), case_in["xb0"])
    assert len(reference.bones) == skel.n_bones


@pytest.mark.parametrize(
    "function, got",
    [
        ("forward_kinematics", {}),  # nothing came back
        ("forward_kinematics", {"value": np.zeros((15, 3, 4))}),  # another shape
        ("forward_kinematics", {"value": np.full((15, 4, 4), np.nan)}),
        ("forward_kinematics", {"value": np.ones((15, 4, 4), bool)}),
        ("kinematics_jacobian", {"value": np.zeros((6, 45))}),  # not a pictured kind
        ("line_search", {"value": np.float64(0.5)}),
    ],
)
def test_results_that_cannot_be_drawn_get_no_picture(assignment, inputs, function, got):
    spec, case_in, want = _spec_and_case(assignment, inputs, function, -1)
    if function == "forward_kinematics":
        assert want["value"].shape == (15, 4, 4)
    assert pictures.case_panels(spec, case_in, got, want) is None


@given(st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3))
def test_the_view_is_orthographic_along_the_notebooks_camera(p):
    p = np.array(p)
    back = np.asarray(CAMERA_DIRECTION) / np.linalg.norm(CAMERA_DIRECTION)
    flat = pictures.project(p)  # the part of p across the view direction, its length kept (Pythagoras)
    np.testing.assert_allclose(flat @ flat + (p @ back) ** 2, p @ p, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(pictures.project(back), 0.0, atol=1e-12)
    up = pictures.project(np.asarray(CAMERA_UP, float))
    assert abs(up[0]) < 1e-12 and up[1] > 0  # up is up in the picture


def test_a_right_result_draws_two_equal_panels_and_a_wrong_one_does_not(assignment, inputs):
    spec, case_in, want = _spec_and_case(assignment, inputs, "forward_kinematics", 2)
    for got, equal in ((want, True), ({"value": want["value"] * 1.2}, False)):
        png = pictures.render(pictures.case_panels(spec, case_in, got, want))
        with Image.open(io.BytesIO(png)) as im:
            rgb = np.asarray(im.convert("RGB"))
        n = pictures.PANEL_PX
        left, right = rgb[:, 2 : n - 2], rgb[:, n + 2 : 2 * n - 2]  # away from the divider between them
        assert (left != rgb[0, 0]).any(axis=-1).sum() > 100  # something is drawn
        assert np.array_equal(left, right) == equal


def test_kinlab_check_html_writes_a_page_with_the_pictures(assignment, submission, tmp_path, capsys):
    page = tmp_path / "report.html"
    code = main(["check", str(submission), "--assignment", str(ASSIGNMENT), "--function", "forward_kinematics",
                 "--html", str(page)])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 1 and "<pre>" not in out and "<script>alert(1)</script>" in out  # the terminal gets text
    text = page.read_text()
    assert text.startswith("<!DOCTYPE html>") and f"wrote {page.resolve()}: the feedback with 3 pictures" in out
    assert text.count('<img src="data:image/png;base64,') == 3  # the public cases of the bug, all failing
    body = text.split("<body>", 1)[1].rsplit("</body>", 1)[0]
    tags, attributes = ALLOWED["tags"] | {"h1", "h2"}, {**ALLOWED["attributes"], "h2": {"class"}}
    assert sanitised(body, tags, attributes) == body


def test_a_wild_result_runs_off_its_panel_and_the_reference_keeps_its_frame(assignment, inputs):
    spec, case_in, want = _spec_and_case(assignment, inputs, "linear_blend_skinning", 1)
    wild = [want["value"] * 1e6, want["value"] * 1e300, np.where(want["value"] > 0, 1.7e308, want["value"])]
    reference = []
    for value in wild:
        with Image.open(io.BytesIO(pictures.render(pictures.case_panels(spec, case_in, {"value": value}, want)))) as im:
            reference.append(np.asarray(im.convert("RGB"))[:, pictures.PANEL_PX + 2 :])
    assert np.array_equal(reference[0], reference[1])  # framed alike however far off it is
    assert (reference[2] != reference[2][0, 0]).any(axis=-1).sum() > 100  # the largest floats: still drawn


def test_pictures_drawn_at_once_in_threads_are_those_drawn_one_by_one(assignment, inputs):
    """grade-batch --jobs grades in threads: each picture is its own Agg figure, without pyplot."""
    panels = []
    for function, index in (("forward_kinematics", 2), ("linear_blend_skinning", 0), ("projected_gradient_descent", 1)):
        spec, case_in, want = _spec_and_case(assignment, inputs, function, index)
        panels.append(pictures.case_panels(spec, case_in, {"value": want["value"] * 0.9}, want))
    alone = [pictures.render(p) for p in panels]
    with ThreadPoolExecutor(max_workers=6) as pool:
        together = list(pool.map(pictures.render, panels * 4))
    assert together == alone * 4 and len(set(alone)) == 3


def test_the_build_reads_the_text_of_a_pictured_test(results):
    pictured = next(t for t in results["tests"] if t["output_format"] == "html")
    assert _why(pictured).startswith("Wrong result: the result:") and "<" not in _why(pictured)
