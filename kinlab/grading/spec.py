"""The assignment spec (``assignment.toml`` and its hidden cases file): every key and value, checked.

:data:`KEYS` is the one table of the keys an assignment may use: for each its kind, default,
allowed range and meaning.  ``kinlab assignment keys`` prints it, :func:`load_assignment` checks
every value against it, the README's instructor section documents it, and the sandbox's
:class:`~kinlab.grading.sandbox.Limits` take their defaults from it.  Any other key, or a value
of the wrong kind or out of range, is an error that names the file, the key, the value and what
would be right, so a slip (``point = 7``, ``rtol = -1``) never grades silently wrong.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import KinlabValueError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "ARGUMENTS",
    "KEYS",
    "Argument",
    "Assignment",
    "Case",
    "FunctionSpec",
    "Key",
    "SpecError",
    "keys_table",
    "load_assignment",
    "split_points",
]

RETURNS = ("array", "float", "skeleton", "objective", "pose")
CHECKS = {
    "array": "allclose",
    "float": "line_search",
    "skeleton": "skeleton",
    "objective": "allclose",
    "pose": "descent",
}
OUTPUTS = {  # the outputs a result of each kind is compared by (the keys of `tolerances`)
    "array": ("value",),
    "float": ("value",),
    "skeleton": ("xzx",),
    "objective": ("f", "grad_f", "proj_z"),
    "pose": ("energy",),
}
VISIBILITIES = ("hidden", "after_due_date", "after_published", "visible")
SOLUTION_REFERENCE = "solution"
REQUIRED = object()  # the default of a key that must be given
_REQUIREMENT = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9._-]*[A-Za-z0-9])?(\[[\w,\s-]+\])?\s*([<>=!~]=?[^;]*)?$")


class SpecError(KinlabValueError):
    """``assignment.toml`` (or the hidden cases file) is malformed; the message names the field."""


_KIND_CHECKS: dict[str, Callable[[Any], bool]] = {
    "str": lambda v: isinstance(v, str),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "bool": lambda v: isinstance(v, bool),
    "list of str": lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v),
    "table": lambda v: isinstance(v, dict),
    "list of tables": lambda v: isinstance(v, list),
    "str or list": lambda v: isinstance(v, (str, list)),
    "str or number": lambda v: isinstance(v, (str, int, float)) and not isinstance(v, bool),
    "any": lambda v: True,
}
_KIND_WORDS = {
    "str": "a string in quotes",
    "number": "a number",
    "int": "a whole number",
    "bool": "true or false",
    "list of str": 'a list of strings ["...", ...]',
    "table": "a table { ... }",
    "list of tables": "a list of tables [{ ... }, ...]",
    "str or list": "a string or a list",
    "str or number": "a string or a number",
}


@dataclass(frozen=True)
class Key:
    """One key of the spec: its kind, default, allowed range and meaning.

    default    the value used when the key is absent (:data:`REQUIRED` when it must be given);
               ``shown`` documents it instead where it is derived (from the folder's name, ...)
    low        smallest allowed number (``above``: the number must be larger than ``low``)
    choices    the strings allowed (for a "str or ..." kind: the strings, besides the other kind)
    """

    name: str
    kind: str
    default: Any
    doc: str
    low: float | None = None
    above: bool = False
    choices: tuple[str, ...] = ()
    shown: str | None = None

    @property
    def default_text(self) -> str:
        """The default as the docs show it."""
        if self.shown is not None:
            return self.shown
        if self.default is REQUIRED:
            return "required"
        if isinstance(self.default, bool):
            return str(self.default).lower()
        return json.dumps(self.default) if isinstance(self.default, (str, list, dict)) else f"{self.default:g}"

    @property
    def range_text(self) -> str:
        """The allowed values as the docs show them ("> 0", "one of ...", or empty)."""
        if self.choices:
            return "one of " + ", ".join(f'"{c}"' for c in self.choices)
        if self.low is not None:
            return f"{'>' if self.above else '>='} {self.low:g}"
        return ""

    def check(self, value: Any, where: str) -> Any:
        """``value`` if it is of this key's kind and range; else a SpecError naming ``where``, the key and value."""
        at = f"{where}{'.' if where.endswith(']') else ': '}{self.name} = {value!r}"
        if not _KIND_CHECKS[self.kind](value):
            expected = _KIND_WORDS[self.kind]
            if isinstance(value, str) and ("number" in self.kind or self.kind == "int") and _numeric(value):
                expected += "; remove the quotes"
            raise SpecError(f"{at}; expected {expected}")
        if self.choices and isinstance(value, str) and value not in self.choices:
            close = difflib.get_close_matches(value, self.choices, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            other = {"str or list": " or a literal list", "str or number": " or a number"}.get(self.kind, "")
            raise SpecError(f"{at}; expected {self.range_text}{other}{hint}")
        if self.low is not None and not isinstance(value, str):
            if value < self.low or (self.above and value == self.low):
                raise SpecError(f"{at}; expected a number {self.range_text}")
        return value


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _table(*keys: Key) -> dict[str, Key]:
    return {k.name: k for k in keys}


_POSITIVE = {"low": 0.0, "above": True}
_NON_NEGATIVE = {"low": 0.0}
# The one table of the spec's keys; `kinlab assignment keys` prints it and the README copies it.
KEYS: dict[str, dict[str, Key]] = {
    "[assignment]": _table(
        Key("name", "str", None, "the assignment's id (results and gradebooks carry it)", shown="the folder's name"),
        Key("title", "str", None, "shown at the top of every student's feedback", shown="the folder's name"),
        Key("solution", "str", "solution/solution.py", "the instructor's solution with BEGIN/END SOLUTION regions"),
        Key("template", "str", None, "the generated student template (and the .ipynb beside it)", shown='"NAME.py"'),
        Key("hidden_cases", "str", "", "TOML file of hidden cases (`[functions.NAME] cases = [...]`)", shown="none"),
        Key("time_limit", "number", 10.0, "default wall-clock (and CPU) seconds per function", **_POSITIVE),
        Key("import_time_limit", "number", 20.0, "seconds for the submission's top-level code", **_POSITIVE),
        Key("memory_limit_mb", "int", 2048, "address space of a student process, in MB", **_POSITIVE),
        Key("output_limit_kb", "int", 16, "printed output kept as feedback per function", **_POSITIVE),
        Key(
            "hidden_visibility", "str", "after_due_date", "Gradescope visibility of hidden cases", choices=VISIBILITIES
        ),
        Key("rtol", "number", 1e-6, "default relative tolerance", **_NON_NEGATIVE),
        Key("atol", "number", 1e-8, "default absolute tolerance", **_NON_NEGATIVE),
        Key("student_packages", "list of str", [], "extra PyPI packages students may import (requirements.txt)"),
    ),
    "[functions.NAME]": _table(
        Key(
            "points", "number", 10.0, "points of the function, split over its public and hidden cases", **_NON_NEGATIVE
        ),
        Key("args", "list of str", [], "argument names in call order (kinlab's names, or literal values per case)"),
        Key("returns", "str", "array", "what it returns", choices=RETURNS),
        Key(
            "check",
            "str",
            None,
            "how outputs are judged",
            choices=tuple(dict.fromkeys(CHECKS.values())),
            shown="from returns",
        ),
        Key("calls", "list of str", [], "graded functions it calls: replaced by the references while it is graded"),
        Key("forbidden", "list of str", [], "extra dotted kinlab functions it must not call (0 points if it does)"),
        Key(
            "reference",
            "str",
            None,
            f'dotted name of the reference function, or "{SOLUTION_REFERENCE}": the solution file\'s own',
            shown='"kinlab.NAME"',
        ),
        Key("rtol", "number", None, "relative tolerance of every output", shown="[assignment] rtol", **_NON_NEGATIVE),
        Key("atol", "number", None, "absolute tolerance of every output", shown="[assignment] atol", **_NON_NEGATIVE),
        Key(
            "tolerances",
            "table",
            {},
            "per output { rtol, atol }; outputs by returns: "
            + "; ".join(f"{r}: {', '.join(o)}" for r, o in OUTPUTS.items()),
        ),
        Key(
            "time_limit",
            "number",
            None,
            "wall-clock seconds for this function",
            shown="[assignment] time_limit",
            **_POSITIVE,
        ),
        Key(
            "cases",
            "list of tables",
            REQUIRED,
            "the public cases (their fields: `kinlab assignment keys`), named apart",
        ),
    ),
    "tolerances.OUTPUT": _table(
        Key("rtol", "number", None, "relative tolerance of this output", shown="the function's rtol", **_NON_NEGATIVE),
        Key("atol", "number", None, "absolute tolerance of this output", shown="the function's atol", **_NON_NEGATIVE),
    ),
    "case": _table(
        Key("name", "str", None, "shown in the feedback; unique within the function", shown='"case N"'),
        Key(
            "rig",
            "str",
            None,
            "a demo rig (`kinlab rigs`); needed by skeleton, V, T, W, A, b, xb0, z, f, ...",
            shown="none",
        ),
        Key("pose", "str or list", "rest", "or literal (n, 3) degrees", choices=("rest", "random", "animation")),
        Key("time", "number", 0.0, "animation time for pose = 'animation'"),
        Key("within_limits", "bool", True, "random angles within the joint limits; false: every axis free (±scale)"),
        Key("shuffle", "bool", False, "list the bones in a random order (parents after children)"),
        Key("seed", "int", 0, "random seed of this case", **_NON_NEGATIVE),
        Key("scale", "number", 60.0, "degrees of random angles for unlimited joints", **_POSITIVE),
        Key(
            "b",
            "str or list",
            "ik",
            "the rig's end effectors, every bone, or a list of bone indices",
            choices=("ik", "all"),
        ),
        Key("xzx", "str or list", "random", "or 3 literal angles in degrees", choices=("random",)),
        Key("keyframes", "str or list", "random", "(with n_keys) or [[t, x, y, z], ...]", choices=("random",)),
        Key("n_keys", "int", 4, "number of random keyframes", low=2),
        Key("t", "str or number", "random", "or the query time of the keyframes", choices=("random",)),
        Key("vertex_stride", "int", 1, "use every k-th vertex of the rig's mesh", low=1),
        Key("weights", "str", "rig", "skinning weights", choices=("rig", "random")),
        Key("A", "str or list", "random", "or a literal (3n,) pose", choices=("random",)),
        Key("goal_seed", "int", 1, "seed of the IK goal pose", **_NON_NEGATIVE),
        Key("z", "str or list", "random", "or a literal (3n,) pose", choices=("rest", "random")),
        Key("dz", "str", "descent", "search direction: minus or plus the gradient", choices=("descent", "ascent")),
        Key("max_step", "number", 10000.0, "first step of line_search", **_POSITIVE),
        Key("max_iters", "int", 50, "iterations of gradient descent", **_NON_NEGATIVE),
        Key("probes", "int", 4, "random poses at which returned (f, grad_f, proj_z) are compared", low=1),
        Key("ARG", "any", REQUIRED, "for an argument kinlab does not know: its literal value (number, list, str)"),
    ),
    "hidden cases file": _table(
        Key("functions.NAME.cases", "list of tables", [], "hidden cases of graded function NAME (same fields)"),
    ),
}
CASE_FIELDS = frozenset(KEYS["case"]) - {"ARG"}


@dataclass(frozen=True)
class Argument:
    """An argument name kinlab knows: what the graded function is handed for it, and from what.

    kind  how the student process rebuilds it from the case's arrays: "array" (a fresh copy),
          "float", "int", "skeleton", "keyframes", or "objective" / "gradient" / "projection"
          (the three functions of the reference ``end_effectors_objective_and_gradient``)
    rig   built from the case's rig (the case must name one)
    """

    name: str
    kind: str
    doc: str
    rig: bool = False

    @property
    def composite(self) -> bool:
        """Rebuilt from several stored arrays (or from a reference), never stored under its own name."""
        return self.kind in ("skeleton", "keyframes", "objective", "gradient", "projection")


ARGUMENTS: dict[str, Argument] = {
    a.name: a
    for a in (
        Argument("skeleton", "skeleton", "the case's rig as a kinlab.Skeleton, posed by `pose`", rig=True),
        Argument("xzx", "array", "(3,) twist-bend-twist degrees, from the case's `xzx`"),
        Argument("keyframes", "keyframes", "[(time, (3,) values), ...] from `keyframes` / `n_keys`"),
        Argument("t", "float", "the query time, from `t`"),
        Argument("V", "array", "(nv, 3) rest vertices of the rig's mesh (every `vertex_stride`-th)", rig=True),
        Argument("W", "array", "(nv, nw) skinning weights: the rig's, or random (`weights`)", rig=True),
        Argument("T", "array", "(n, 4, 4) posed transforms of the case's pose", rig=True),
        Argument("A", "array", "(3n,) pose, from `A`", rig=True),
        Argument("b", "array", "(k,) end-effector bone indices, from `b`", rig=True),
        Argument("xb0", "array", "(k, 3) goal tips of `b`, posed by `goal_seed`", rig=True),
        Argument("z", "array", "(3n,) pose where the search starts, from `z`", rig=True),
        Argument("dz", "array", "(3n,) search direction, from `dz`", rig=True),
        Argument("f", "objective", "the reference objective of (skeleton, b, xb0): f(z) -> float", rig=True),
        Argument("grad_f", "gradient", "its gradient: grad_f(z) -> (3n,)", rig=True),
        Argument("proj_z", "projection", "its projection onto the joint limits: proj_z(z) -> (3n,)", rig=True),
        Argument("max_step", "float", "the first step of the line search, from `max_step`"),
        Argument("max_iters", "int", "the iterations of gradient descent, from `max_iters`"),
    )
}


def argument_kind(name: str) -> str:
    """How argument ``name`` is handed over: its :data:`ARGUMENTS` kind, or "array" for a literal one."""
    known = ARGUMENTS.get(name)
    return "array" if known is None else known.kind


def default(key: str, table: str = "[assignment]") -> Any:
    """The default value of ``key`` in ``table`` (what the sandbox's limits start from)."""
    return KEYS[table][key].default


def keys_table() -> str:
    """Every spec key as a Markdown table per table (``kinlab assignment keys``, the README)."""
    out = []
    for table, keys in KEYS.items():
        out += [f"### {table}", "", "| key | kind | default | range | meaning |", "| --- | --- | --- | --- | --- |"]
        out += [f"| `{k.name}` | {k.kind} | {k.default_text} | {k.range_text} | {k.doc} |" for k in keys.values()]
        out.append("")
    out += [
        "### arguments (`args`)",
        "",
        "An argument of another name takes its literal value from each case (`ARG` above).",
        "",
        "| argument | handed over as | from |",
        "| --- | --- | --- |",
    ]
    out += [f"| `{a.name}` | {a.kind} | {a.doc}{' (needs `rig`)' if a.rig else ''} |" for a in ARGUMENTS.values()]
    out.append("")
    return "\n".join(out)


def unknown_key_error(where: str, key: str, known: set[str] | frozenset[str]) -> SpecError:
    """``where: unknown key 'point'; did you mean 'points'?`` (with the known keys)."""
    close = difflib.get_close_matches(key, sorted(known), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return SpecError(f"{where}: unknown key {key!r}{hint} (known: {', '.join(sorted(known))})")


def _check_keys(table: dict, known: set[str] | frozenset[str], where: str) -> None:
    for key in table:
        if key not in known:
            raise unknown_key_error(where, key, known)


def _values(table: dict, keys: dict[str, Key], where: str, defaults: dict[str, Any] | None = None) -> dict[str, Any]:
    """Every key of ``keys``: the table's value, checked, or its default (``defaults`` overrides the table's)."""
    _check_keys(table, set(keys), where)
    out = {}
    for name, key in keys.items():
        if name in table:
            out[name] = key.check(table[name], where)
        elif key.default is REQUIRED:
            raise SpecError(f"{where}: no {name}; expected {_KIND_WORDS[key.kind]} ({key.doc})")
        else:
            out[name] = (defaults or {}).get(name, key.default)
    return out


def split_points(points: float, n: int) -> list[float]:
    """``points`` split over ``n`` cases in hundredths that sum exactly (largest remainder first)."""
    cents = round(points * 100)
    base, extra = divmod(cents, max(n, 1))
    return [(base + (i < extra)) / 100 for i in range(n)]


@dataclass(frozen=True)
class Case:
    """One call of a graded function: its recipe (the TOML table) and whether it is hidden."""

    function: str
    index: int
    name: str
    recipe: dict[str, Any]
    hidden: bool

    @property
    def key(self) -> str:
        """Stable id used in npz files: ``function/public-0`` or ``function/hidden-1``."""
        return f"{self.function}/{'hidden' if self.hidden else 'public'}-{self.index}"


@dataclass(frozen=True)
class FunctionSpec:
    name: str
    points: float
    args: tuple[str, ...]
    returns: str
    check: str
    calls: tuple[str, ...]
    forbidden: tuple[str, ...]
    reference: str
    rtol: float
    atol: float
    tolerances: dict[str, dict[str, float]]
    time_limit: float
    cases: tuple[Case, ...]

    def tolerance(self, output: str) -> tuple[float, float]:
        """(rtol, atol) for one output array."""
        tol = self.tolerances.get(output, {})
        return float(tol.get("rtol", self.rtol)), float(tol.get("atol", self.atol))

    def recipe_id(self, case: Case) -> str:
        """What a stored case was built from: its recipe and the function's signature (JSON)."""
        return json.dumps([self.args, self.returns, self.reference, case.recipe], sort_keys=True)


@dataclass(frozen=True)
class Assignment:
    root: Path
    name: str
    title: str
    solution: Path
    template: Path
    hidden_cases: Path | None
    time_limit: float
    import_time_limit: float
    memory_limit_mb: int
    output_limit_kb: int
    hidden_visibility: str
    functions: dict[str, FunctionSpec] = field(default_factory=dict)
    hidden_loaded: bool = True  # False when read without the hidden cases (students' `kinlab check`)
    student_packages: list[str] = field(default_factory=list)  # PyPI requirements students may import

    @property
    def max_score(self) -> float:
        return float(sum(f.points for f in self.functions.values()))

    @property
    def notebook(self) -> Path:
        return self.template.with_suffix(".ipynb")

    def data_path(self, hidden: bool, what: str) -> Path:
        """``public/cases.npz``, ``public/expected.npz``, ``hidden/cases.npz``, ``hidden/expected.npz``."""
        return self.root / ("hidden" if hidden else "public") / f"{what}.npz"

    @property
    def protected_paths(self) -> list[Path]:
        """What student code must never read: the hidden folder, the hidden cases and the solution."""
        paths = dict.fromkeys([self.root / "hidden", self.solution.parent])
        if self.hidden_cases is not None and self.hidden_cases.parent not in paths:
            paths[self.hidden_cases] = None
        return [p for p in paths if p.exists()]

    @property
    def solution_sha256(self) -> str | None:
        """sha256 of the solution file; None where it is absent (the Gradescope bundle has none)."""
        return hashlib.sha256(self.solution.read_bytes()).hexdigest() if self.solution.is_file() else None

    @property
    def fingerprint(self) -> str:
        """sha256 of what grades depend on: the spec, the hidden cases and the stored cases and references."""
        h = hashlib.sha256()
        paths = [self.root / "assignment.toml", self.hidden_cases]
        paths += [self.data_path(hid, what) for hid in (False, True) for what in ("cases", "expected")]
        for p in paths:
            h.update(p.read_bytes() if p is not None and p.exists() else b"-")
        return h.hexdigest()

    def require_solution(self) -> Path:
        """The solution file; a SpecError naming the ``solution`` key when it is not there."""
        if not self.solution.is_file():
            rel = self.solution.relative_to(self.root) if self.solution.is_relative_to(self.root) else self.solution
            raise SpecError(
                f"{self.root / 'assignment.toml'} [assignment]: solution = {str(rel)!r}, but {self.solution} "
                "does not exist; write the solution there or point the solution key at it"
            )
        return self.solution


def _read_toml(path: Path, what: str = "an assignment spec (assignment.toml)") -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise SpecError(f"{path}: no such file; expected {what}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: {exc}") from None


def _hidden_tables(path: Path, functions: set[str]) -> dict[str, list]:
    """The hidden cases file's ``{function: cases}``; every key checked against the graded functions."""
    data = _read_toml(path, "the hidden cases file named by [assignment] hidden_cases")
    _check_keys(data, {"functions"}, str(path))
    tables = KEYS["hidden cases file"]["functions.NAME.cases"]
    out = {}
    for name, t in data.get("functions", {}).items():
        where = f"{path} [functions.{name}]"
        if name not in functions:
            raise unknown_key_error(
                f"{where} holds hidden cases of {name!r}, which assignment.toml does not grade", name, functions
            )
        if not isinstance(t, dict):
            raise SpecError(f"{where} = {t!r}; expected a table with cases = [...]")
        _check_keys(t, {"cases"}, where)
        out[name] = tables.check(t.get("cases", []), where.replace(".cases", ""))
    return out


def _case(recipe: dict[str, Any], args: tuple[str, ...], where: str) -> None:
    """Check one case's fields: known keys (the case fields and the function's arguments) and their values."""
    _check_keys(recipe, CASE_FIELDS | set(args), where)
    for name, value in recipe.items():
        if name in CASE_FIELDS:
            KEYS["case"][name].check(value, where)
    if "rig" in recipe:
        from ..rigs.demo import demo_rigs

        rigs = sorted(demo_rigs())
        if recipe["rig"] not in rigs:
            close = difflib.get_close_matches(recipe["rig"], rigs, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise SpecError(f"{where}: rig = {recipe['rig']!r} is not a demo rig{hint} (the rigs: {', '.join(rigs)})")


def _cases(name: str, rows: list, hidden: bool, args: tuple[str, ...], where: str, start: int = 0) -> list[Case]:
    """The cases of one function from one file (``start``: how many cases of the function came before)."""
    cases = []
    for i, recipe in enumerate(rows):
        if not isinstance(recipe, dict):
            raise SpecError(f"{where}.cases[{i}] = {recipe!r}; expected a table {{ name = ..., ... }}")
        label = str(recipe.get("name", f"{'hidden case' if hidden else 'case'} {i + 1}"))
        _case(recipe, args, f"{where} case {label!r}" if "name" in recipe else f"{where} case {i + 1}")
        cases.append(Case(name, i, label, dict(recipe), hidden))
    return cases


def _check_names(fw: str, cases: list[Case]) -> None:
    seen: dict[str, Case] = {}
    for c in cases:
        if c.name in seen:
            raise SpecError(
                f"{fw}: two cases are named {c.name!r} (cases {seen[c.name].key} and {c.key}); expected a "
                "different name for each case of a function (the feedback tells them apart by name)"
            )
        seen[c.name] = c


def _check_forbidden(fw: str, forbidden: tuple[str, ...]) -> None:
    from .runner import resolve  # runner needs the case decoders, which need this module

    for name in forbidden:
        try:
            value = resolve(name)[2]
        except (ImportError, AttributeError):
            value = None
        if not callable(value):
            raise SpecError(
                f"{fw}.forbidden: {name!r} is not a function that can be imported, so nothing would be "
                "enforced; expected a dotted name such as 'kinlab.rotations.euler_angles_to_rotation'"
            )


def _tolerances(fw: str, table: dict, returns: str) -> dict[str, dict[str, float]]:
    known = set(OUTPUTS[returns])
    _check_keys(table, known, f"{fw}.tolerances (outputs of returns = {returns!r})")
    out = {}
    for output, tol in table.items():
        if not isinstance(tol, dict):
            raise SpecError(f"{fw}.tolerances: {output} = {tol!r}; expected {{ rtol = ..., atol = ... }}")
        given = _values(tol, KEYS["tolerances.OUTPUT"], f"{fw}.tolerances.{output}")
        out[output] = {k: float(v) for k, v in given.items() if v is not None}
    return out


def _function(name: str, t: Any, head: dict[str, Any], file: str, hidden_rows: list, hidden_where: str) -> FunctionSpec:
    """One ``[functions.NAME]`` table (and its hidden cases), checked."""
    fw = f"{file} [functions.{name}]"
    if not isinstance(t, dict):
        raise SpecError(f"{fw} = {t!r}; expected a table")
    inherited = {"rtol": head["rtol"], "atol": head["atol"], "time_limit": head["time_limit"]}
    v = _values(t, KEYS["[functions.NAME]"], fw, inherited | {"reference": f"kinlab.{name}"})
    check = v["check"] or CHECKS[v["returns"]]
    args = tuple(v["args"])
    cases = _cases(name, v["cases"], False, args, fw)
    cases += _cases(name, hidden_rows, True, args, hidden_where)
    if not cases:
        raise SpecError(f"{fw}: no cases; expected a list `cases = [{{ ... }}]`")
    _check_names(fw, cases)
    _check_forbidden(fw, tuple(v["forbidden"]))
    return FunctionSpec(
        name=name,
        points=float(v["points"]),
        args=args,
        returns=v["returns"],
        check=check,
        calls=tuple(v["calls"]),
        forbidden=tuple(v["forbidden"]),
        reference=v["reference"],
        rtol=float(v["rtol"]),
        atol=float(v["atol"]),
        tolerances=_tolerances(fw, v["tolerances"], v["returns"]),
        time_limit=float(v["time_limit"]),
        cases=tuple(cases),
    )


def _check_calls(file: str, functions: dict[str, FunctionSpec]) -> None:
    for f in functions.values():
        for c in f.calls:
            if c not in functions:
                raise unknown_key_error(f"{file} [functions.{f.name}].calls: not a graded function", c, set(functions))
            if functions[c].reference == SOLUTION_REFERENCE:
                raise SpecError(
                    f"{file} [functions.{f.name}].calls names {c!r}, whose reference is the solution; the "
                    "bundle does not hold the solution, so a function that is called needs an importable reference"
                )


def _hidden_path(head: dict[str, Any], root: Path, where: str) -> Path | None:
    rel = head["hidden_cases"]
    path = (root / rel).resolve() if rel else None
    if path is not None and not path.is_relative_to(root):
        raise SpecError(f"{where}: hidden_cases = {rel!r}; expected a file inside {root} (the bundle holds it)")
    return path


def _student_packages(head: dict[str, Any], where: str) -> list[str]:
    for req in head["student_packages"]:
        if not _REQUIREMENT.match(req.strip()):
            raise SpecError(
                f"{where}: student_packages has {req!r}; expected PyPI requirements such as 'pandas' or 'sympy>=1.12'"
            )
    return [r.strip() for r in head["student_packages"]]


def load_assignment(path: str | Path, hidden: bool = True) -> Assignment:
    """Read ``assignment.toml`` (``path`` is the file or the folder holding it) and its hidden cases.

    hidden  read the hidden cases file too (it must exist if named); False for students, who do
            not have it (``kinlab check``)
    """
    path = Path(path)
    if path.is_dir():
        path = path / "assignment.toml"
    root = path.parent.resolve()
    data = _read_toml(path)
    _check_keys(data, {"assignment", "functions"}, path.name)
    where = f"{path.name} [assignment]"
    table = data.get("assignment", {})
    if not isinstance(table, dict):
        raise SpecError(f"{path.name}: assignment = {table!r}; expected a table [assignment]")
    head = _values(table, KEYS["[assignment]"], where, {"name": root.name, "title": root.name})
    tables = data.get("functions", {})
    if not isinstance(tables, dict) or not tables:
        raise SpecError(f"{path}: no [functions.NAME] tables; expected at least one graded function")
    hidden_path = _hidden_path(head, root, where)
    hidden_tables: dict[str, list] = {}
    if hidden and hidden_path is not None:
        if not hidden_path.exists():
            raise SpecError(f"{where}: hidden_cases = {head['hidden_cases']!r}: {hidden_path} does not exist")
        hidden_tables = _hidden_tables(hidden_path, set(tables))
    hidden_where = f"{head['hidden_cases']} [functions.{{}}]"
    functions = {
        name: _function(name, t, head, path.name, hidden_tables.get(name, []), hidden_where.format(name))
        for name, t in tables.items()
    }
    _check_calls(path.name, functions)
    return Assignment(
        root=root,
        name=head["name"],
        title=head["title"],
        solution=root / head["solution"],
        template=root / (head["template"] or f"{root.name}.py"),
        hidden_cases=hidden_path,
        time_limit=float(head["time_limit"]),
        import_time_limit=float(head["import_time_limit"]),
        memory_limit_mb=head["memory_limit_mb"],
        output_limit_kb=head["output_limit_kb"],
        hidden_visibility=head["hidden_visibility"],
        functions=functions,
        hidden_loaded=hidden,
        student_packages=_student_packages(head, where),
    )
