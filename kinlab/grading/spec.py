"""The assignment spec (``assignment.toml`` and its hidden cases file): every key, checked.

:data:`KEYS` is the one list of the keys an assignment may use, with their types, defaults and
meaning; ``kinlab assignment keys`` prints it.  Any other key is an error that names the key,
the file and the closest known key, so a slip (``point = 7``) never grades silently wrong.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import KinlabValueError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["KEYS", "Assignment", "Case", "FunctionSpec", "SpecError", "keys_table", "load_assignment", "split_points"]

RETURNS = ("array", "float", "skeleton", "objective", "pose")
CHECKS = {
    "array": "allclose",
    "float": "line_search",
    "skeleton": "skeleton",
    "objective": "allclose",
    "pose": "descent",
}
VISIBILITIES = ("hidden", "after_due_date", "after_published", "visible")
SOLUTION_REFERENCE = "solution"

# table -> {key: (type, default, meaning)}.  The one place the spec's keys are documented.
KEYS: dict[str, dict[str, tuple[str, str, str]]] = {
    "[assignment]": {
        "name": ("str", "the folder's name", "the assignment's id (results and gradebooks carry it)"),
        "title": ("str", "the folder's name", "shown at the top of every student's feedback"),
        "solution": ("str", '"solution/solution.py"', "the instructor's solution with BEGIN/END SOLUTION regions"),
        "template": ("str", '"NAME.py"', "the generated student template (and the .ipynb beside it)"),
        "hidden_cases": ("str", "none", "TOML file of hidden cases (`[functions.NAME] cases = [...]`)"),
        "time_limit": ("number", "10", "default wall-clock seconds per function (all its cases)"),
        "import_time_limit": ("number", "20", "seconds for the submission's top-level code"),
        "memory_limit_mb": ("int", "2048", "address space of a student process"),
        "output_limit_kb": ("int", "16", "printed output kept as feedback per function (the rest is dropped)"),
        "hidden_visibility": ("str", '"after_due_date"', f"Gradescope visibility of hidden cases: {VISIBILITIES}"),
        "rtol": ("number", "1e-6", "default relative tolerance"),
        "atol": ("number", "1e-8", "default absolute tolerance"),
    },
    "[functions.NAME]": {
        "points": ("number", "10", "points of the function, split over its public and hidden cases"),
        "args": ("list of str", "[]", "argument names in call order (kinlab's names, or literal values per case)"),
        "returns": ("str", '"array"', f"what it returns: {RETURNS}"),
        "check": ("str", "from returns", f"how outputs are judged: {sorted(set(CHECKS.values()))}"),
        "calls": ("list of str", "[]", "graded functions it calls: replaced by the references while it is graded"),
        "forbidden": ("list of str", "[]", "extra dotted kinlab names it must not call (0 points if it does)"),
        "reference": (
            "str",
            '"kinlab.NAME"',
            f'dotted name of the reference function, or "{SOLUTION_REFERENCE}": the solution file\'s own',
        ),
        "rtol": ("number", "[assignment] rtol", "relative tolerance of every output"),
        "atol": ("number", "[assignment] atol", "absolute tolerance of every output"),
        "tolerances": ("table", "{}", "per output name (value, f, grad_f, proj_z, xzx, energy): { rtol, atol }"),
        "time_limit": ("number", "[assignment] time_limit", "wall-clock seconds for this function"),
        "cases": ("list of tables", "required", "the public cases (fields below)"),
    },
    "case": {
        "name": ("str", '"case N"', "shown in the feedback"),
        "rig": ("str", "none", "a demo rig (kinlab rigs); needed by skeleton, V, T, W, A, b, xb0, z, f, ..."),
        "pose": ("str or list", '"rest"', '"rest", "random", "animation" (with time), or literal (n, 3) degrees'),
        "time": ("number", "0", "animation time for pose = 'animation'"),
        "shuffle": ("bool", "false", "list the bones in a random order (parents after children)"),
        "seed": ("int", "0", "random seed of this case"),
        "scale": ("number", "60", "degrees of random angles for unlimited joints"),
        "b": ("str or list", '"ik"', '"ik" (the rig\'s end effectors), "all", or a list of bone indices'),
        "xzx": ("str or list", '"random"', '"random" or 3 angles in degrees'),
        "keyframes": ("str or list", '"random"', '"random" (with n_keys) or [[t, x, y, z], ...]'),
        "n_keys": ("int", "4", "number of random keyframes"),
        "t": ("str or number", '"random"', "query time of keyframes"),
        "vertex_stride": ("int", "1", "use every k-th vertex of the rig's mesh"),
        "weights": ("str", '"rig"', '"rig" or "random" skinning weights'),
        "A": ("str or list", '"random"', '"random" or a literal (3n,) pose'),
        "goal_seed": ("int", "1", "seed of the IK goal pose"),
        "z": ("str or list", '"random"', '"rest", "random" or a literal (3n,) pose'),
        "dz": ("str", '"descent"', '"descent" or "ascent" direction'),
        "max_step": ("number", "10000", "first step of line_search"),
        "max_iters": ("int", "50", "iterations of gradient descent"),
        "probes": ("int", "4", "random poses at which returned (f, grad_f, proj_z) are compared"),
        "ARG": ("any", "required", "for an argument kinlab does not know: its literal value (number, list, str)"),
    },
    "hidden cases file": {
        "functions.NAME.cases": ("list of tables", "[]", "hidden cases of graded function NAME (same fields)"),
    },
}
TOLERANCE_KEYS = ("rtol", "atol")
CASE_FIELDS = frozenset(KEYS["case"]) - {"ARG"}


class SpecError(KinlabValueError):
    """``assignment.toml`` (or the hidden cases file) is malformed; the message names the field."""


def keys_table() -> str:
    """Every spec key as a Markdown table per table (``kinlab assignment keys``)."""
    out = []
    for table, keys in KEYS.items():
        out += [f"### {table}", "", "| key | type | default | meaning |", "| --- | --- | --- | --- |"]
        out += [f"| `{k}` | {t} | {d} | {m} |" for k, (t, d, m) in keys.items()]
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
    def fingerprint(self) -> str:
        """sha256 of what grades depend on: the spec, the hidden cases and the stored cases and references."""
        h = hashlib.sha256()
        paths = [self.root / "assignment.toml", self.hidden_cases]
        paths += [self.data_path(hid, what) for hid in (False, True) for what in ("cases", "expected")]
        for p in paths:
            h.update(p.read_bytes() if p is not None and p.exists() else b"-")
        return h.hexdigest()


def _read_toml(path: Path, what: str = "an assignment spec (assignment.toml)") -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise SpecError(f"{path}: no such file; expected {what}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: {exc}") from None


def _get(table: dict, key: str, kind: type | tuple, default: Any, where: str) -> Any:
    value = table.get(key, default)
    if not isinstance(value, kind) or (isinstance(value, bool) and kind in (int, float, (int, float))):
        raise SpecError(f"{where}.{key} = {value!r}; expected {getattr(kind, '__name__', kind)}")
    return value


def _hidden_tables(path: Path, functions: set[str]) -> dict[str, list]:
    """The hidden cases file's ``{function: cases}``; every key checked against the graded functions."""
    data = _read_toml(path, "the hidden cases file named by [assignment] hidden_cases")
    _check_keys(data, {"functions"}, path.name)
    tables = data.get("functions", {})
    out = {}
    for name, t in tables.items():
        if name not in functions:
            raise unknown_key_error(f"{path.name} [functions.{name}]: not a graded function", name, functions)
        _check_keys(t, {"cases"}, f"{path.name} [functions.{name}]")
        out[name] = _get(t, "cases", list, [], f"{path.name} [functions.{name}]")
    return out


def _cases(name: str, rows: list, hidden: bool, allowed: frozenset[str], where: str) -> list[Case]:
    cases = []
    for i, recipe in enumerate(rows):
        if not isinstance(recipe, dict):
            raise SpecError(f"{where}.cases[{i}] = {recipe!r}; expected a table {{ name = ..., ... }}")
        _check_keys(recipe, allowed, f"{where} case {recipe.get('name', i + 1)!r}")
        cases.append(Case(name, i, str(recipe.get("name", f"case {i + 1}")), dict(recipe), hidden))
    return cases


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
    head = _get(data, "assignment", dict, {}, path.name)
    where = f"{path.name} [assignment]"
    _check_keys(head, set(KEYS["[assignment]"]), where)
    num = (int, float)
    visibility = _get(head, "hidden_visibility", str, "after_due_date", where)
    if visibility not in VISIBILITIES:
        raise SpecError(f"{where}.hidden_visibility = {visibility!r}; expected one of {VISIBILITIES}")
    default_time = float(_get(head, "time_limit", num, 10.0, where))
    rtol0, atol0 = float(_get(head, "rtol", num, 1e-6, where)), float(_get(head, "atol", num, 1e-8, where))
    tables = _get(data, "functions", dict, {}, path.name)
    if not tables:
        raise SpecError(f"{path}: no [functions.NAME] tables; expected at least one graded function")
    hidden_rel = _get(head, "hidden_cases", str, "", where)
    hidden_path = (root / hidden_rel).resolve() if hidden_rel else None
    if hidden_path is not None and not hidden_path.is_relative_to(root):
        raise SpecError(f"{where}.hidden_cases = {hidden_rel!r}; expected a file inside {root} (the bundle holds it)")
    hidden_tables: dict[str, list] = {}
    if hidden and hidden_path is not None:
        if not hidden_path.exists():
            raise SpecError(f"{where}.hidden_cases = {hidden_rel!r}: {hidden_path} does not exist")
        hidden_tables = _hidden_tables(hidden_path, set(tables))
    functions: dict[str, FunctionSpec] = {}
    for name, t in tables.items():
        fw = f"{path.name} [functions.{name}]"
        if not isinstance(t, dict):
            raise SpecError(f"{fw} = {t!r}; expected a table")
        _check_keys(t, set(KEYS["[functions.NAME]"]), fw)
        returns = _get(t, "returns", str, "array", fw)
        if returns not in RETURNS:
            raise SpecError(f"{fw}.returns = {returns!r}; expected one of {RETURNS}")
        check = _get(t, "check", str, CHECKS[returns], fw)
        if check not in CHECKS.values():
            raise SpecError(f"{fw}.check = {check!r}; expected one of {sorted(set(CHECKS.values()))}")
        args = tuple(_get(t, "args", list, [], fw))
        allowed = CASE_FIELDS | set(args)
        cases = _cases(name, _get(t, "cases", list, [], fw), False, allowed, fw)
        cases += _cases(name, hidden_tables.get(name, []), True, allowed, f"{hidden_rel} [functions.{name}]")
        if not cases:
            raise SpecError(f"{fw}: no cases; expected a list `cases = [{{ ... }}]`")
        tolerances = dict(_get(t, "tolerances", dict, {}, fw))
        for output, tol in tolerances.items():
            if not isinstance(tol, dict):
                raise SpecError(f"{fw}.tolerances.{output} = {tol!r}; expected {{ rtol = ..., atol = ... }}")
            _check_keys(tol, set(TOLERANCE_KEYS), f"{fw}.tolerances.{output}")
        functions[name] = FunctionSpec(
            name=name,
            points=float(_get(t, "points", num, 10, fw)),
            args=args,
            returns=returns,
            check=check,
            calls=tuple(_get(t, "calls", list, [], fw)),
            forbidden=tuple(_get(t, "forbidden", list, [], fw)),
            reference=_get(t, "reference", str, f"kinlab.{name}", fw),
            rtol=float(_get(t, "rtol", num, rtol0, fw)),
            atol=float(_get(t, "atol", num, atol0, fw)),
            tolerances=tolerances,
            time_limit=float(_get(t, "time_limit", num, default_time, fw)),
            cases=tuple(cases),
        )
    for f in functions.values():
        for c in f.calls:
            if c not in functions:
                raise unknown_key_error(
                    f"{path.name} [functions.{f.name}].calls: not a graded function", c, set(functions)
                )
            if functions[c].reference == SOLUTION_REFERENCE:
                raise SpecError(
                    f"{path.name} [functions.{f.name}].calls names {c!r}, whose reference is the solution; the "
                    "bundle does not hold the solution, so a function that is called needs an importable reference"
                )
    return Assignment(
        root=root,
        name=_get(head, "name", str, root.name, where),
        title=_get(head, "title", str, root.name, where),
        solution=root / _get(head, "solution", str, "solution/solution.py", where),
        template=root / _get(head, "template", str, f"{root.name}.py", where),
        hidden_cases=hidden_path,
        time_limit=default_time,
        import_time_limit=float(_get(head, "import_time_limit", num, 20.0, where)),
        memory_limit_mb=int(_get(head, "memory_limit_mb", int, 2048, where)),
        output_limit_kb=int(_get(head, "output_limit_kb", int, 16, where)),
        hidden_visibility=visibility,
        functions=functions,
        hidden_loaded=hidden,
    )
