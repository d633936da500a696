"""The assignment spec (``assignment.toml``): functions, points, cases, tolerances, limits.

One ``[functions.NAME]`` table per graded function: ``points``, ``args`` (argument names, in call
order), ``returns`` (``array`` default, ``float``, ``skeleton``, ``objective``, ``pose``),
``calls`` (graded functions it may call: replaced by the reference ones while it is graded),
``forbidden`` (extra kinlab names it must not call), ``check`` (how outputs are judged),
``reference`` (default ``kinlab.NAME``), ``rtol`` / ``atol`` / ``tolerances`` (per output name),
``time_limit`` and ``cases`` (a list of case tables, see :mod:`kinlab.grading.cases`).
Hidden cases come from ``hidden_cases`` (a TOML file of the same ``[functions.NAME] cases``).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import KinlabValueError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["Assignment", "Case", "FunctionSpec", "SpecError", "load_assignment"]

RETURNS = ("array", "float", "skeleton", "objective", "pose")
CHECKS = {
    "array": "allclose",
    "float": "line_search",
    "skeleton": "skeleton",
    "objective": "allclose",
    "pose": "descent",
}
VISIBILITIES = ("hidden", "after_due_date", "after_published", "visible")


class SpecError(KinlabValueError):
    """``assignment.toml`` (or the hidden cases file) is malformed; the message names the field."""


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
        """What student code must never read: the hidden folder and the solution."""
        return [p for p in (self.root / "hidden", self.solution.parent) if p.exists()]


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise SpecError(f"{path}: no such file; expected an assignment spec (assignment.toml)") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: {exc}") from None


def _get(table: dict, key: str, kind: type | tuple, default: Any, where: str) -> Any:
    value = table.get(key, default)
    if not isinstance(value, kind) or (isinstance(value, bool) and kind in (int, float, (int, float))):
        raise SpecError(f"{where}.{key} = {value!r}; expected {getattr(kind, '__name__', kind)}")
    return value


def load_assignment(path: str | Path) -> Assignment:
    """Read ``assignment.toml`` (``path`` is the file or the folder holding it) and its hidden cases."""
    path = Path(path)
    if path.is_dir():
        path = path / "assignment.toml"
    root = path.parent.resolve()
    data = _read_toml(path)
    head = data.get("assignment", {})
    where = f"{path.name} [assignment]"
    num = (int, float)
    hidden_rel = head.get("hidden_cases")
    hidden_path = root / hidden_rel if hidden_rel else None
    hidden_tables = {}
    if hidden_path is not None and hidden_path.exists():
        hidden_tables = _read_toml(hidden_path).get("functions", {})
    visibility = _get(head, "hidden_visibility", str, "after_due_date", where)
    if visibility not in VISIBILITIES:
        raise SpecError(f"{where}.hidden_visibility = {visibility!r}; expected one of {VISIBILITIES}")
    default_time = float(_get(head, "time_limit", num, 10.0, where))
    rtol0, atol0 = float(_get(head, "rtol", num, 1e-6, where)), float(_get(head, "atol", num, 1e-8, where))
    tables = data.get("functions", {})
    if not tables:
        raise SpecError(f"{path}: no [functions.NAME] tables; expected at least one graded function")
    functions: dict[str, FunctionSpec] = {}
    for name, t in tables.items():
        fw = f"{path.name} [functions.{name}]"
        returns = _get(t, "returns", str, "array", fw)
        if returns not in RETURNS:
            raise SpecError(f"{fw}.returns = {returns!r}; expected one of {RETURNS}")
        check = _get(t, "check", str, CHECKS[returns], fw)
        calls = tuple(_get(t, "calls", list, [], fw))
        public = _get(t, "cases", list, [], fw)
        hidden = hidden_tables.get(name, {}).get("cases", [])
        cases = []
        for hid, rows in ((False, public), (True, hidden)):
            for i, recipe in enumerate(rows):
                if not isinstance(recipe, dict):
                    raise SpecError(f"{fw}.cases[{i}] = {recipe!r}; expected a table {{ name = ..., ... }}")
                cases.append(Case(name, i, str(recipe.get("name", f"case {i + 1}")), dict(recipe), hid))
        if not cases:
            raise SpecError(f"{fw}: no cases; expected a list `cases = [{{ ... }}]`")
        functions[name] = FunctionSpec(
            name=name,
            points=float(_get(t, "points", num, 10, fw)),
            args=tuple(_get(t, "args", list, [], fw)),
            returns=returns,
            check=check,
            calls=calls,
            forbidden=tuple(_get(t, "forbidden", list, [], fw)),
            reference=_get(t, "reference", str, f"kinlab.{name}", fw),
            rtol=float(_get(t, "rtol", num, rtol0, fw)),
            atol=float(_get(t, "atol", num, atol0, fw)),
            tolerances=dict(_get(t, "tolerances", dict, {}, fw)),
            time_limit=float(_get(t, "time_limit", num, default_time, fw)),
            cases=tuple(cases),
        )
    for f in functions.values():
        unknown = [c for c in f.calls if c not in functions]
        if unknown:
            raise SpecError(f"[functions.{f.name}].calls names {unknown}, which are not graded functions")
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
    )
