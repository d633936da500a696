"""What runs inside the student process: load the submission once, call each graded function per case.

This module is imported by the sandboxed child (see :mod:`kinlab.grading.sandbox`, which starts
it) and by ``kinlab assignment build`` (which calls kinlab's reference functions through the same
:func:`call_case`, so reference outputs and student outputs are made the same way).

Isolation: while a function is graded, the graded functions it calls are replaced in the
submission's globals by kinlab's reference ones.  Black list: kinlab's reference versions of the
graded functions (and each function's ``forbidden`` names) are wrapped by guards that raise
:class:`ForbiddenCall` when student code calls them during a graded call.
"""

from __future__ import annotations

import ast
import functools
import importlib
import json
import linecache
import numbers
import signal
import sys
import time
import traceback
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from .cases import decode_keyframes, decode_skeleton
from .messages import say
from .protocol import DONE, IMPORTED, MISSING, CaseOutcome, Job, case_file, job_folder
from .spec import argument_kind
from .submission import source_lines

__all__ = ["ForbiddenCall", "call_case", "load_submission", "resolve", "run_jobs"]

SUBMISSION = "submission"


class ForbiddenCall(BaseException):
    """Student code called a kinlab function it must not call (a BaseException: hard to swallow)."""


class _State:
    active: str | None = None  # the graded function running now
    trusted = 0  # > 0 while a grader-provided reference function runs
    tripped: str | None = None
    called: ClassVar[set[str]] = set()  # the graded callees the function called in this case
    guarded: ClassVar[set[str]] = set()  # the dotted names the function graded now must not call


def _recorded(name: str, fn: Callable) -> Callable:
    """``fn`` standing in for the graded callee ``name``: each call is noted (the feedback says only what is true)."""

    @functools.wraps(fn)
    def call(*args, **kwargs):
        _State.called.add(name)
        return fn(*args, **kwargs)

    return call


def resolve(dotted: str) -> tuple[Any, str, Any]:
    """``"kinlab.skeleton.Skeleton.at"`` -> (owner object, attribute name, value)."""
    parts = dotted.split(".")
    for cut in range(len(parts) - 1, 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:-1]:
            obj = getattr(obj, attr)
        return obj, parts[-1], getattr(obj, parts[-1])
    raise ImportError(f"cannot resolve {dotted!r}")


def _trusted(fn: Callable) -> Callable:
    """A reference function handed to student code: calls inside it never trip a guard."""

    @functools.wraps(fn)
    def call(*args, **kwargs):
        _State.trusted += 1
        try:
            out = fn(*args, **kwargs)
        finally:
            _State.trusted -= 1
        if isinstance(out, tuple) and all(callable(o) for o in out):
            return tuple(_trusted(o) for o in out)
        return out

    return call


def _guard(label: str, fn: Callable) -> Callable:
    @functools.wraps(fn)
    def guard(*args, **kwargs):
        if _State.active is not None and _State.trusted == 0 and label in _State.guarded:
            _State.tripped = say("forbidden_call", function=_State.active, callee=label)
            raise ForbiddenCall(_State.tripped)
        return fn(*args, **kwargs)

    guard.__kinlab_guard__ = True
    return guard


def install_guards(names: list[str], allowed: list[str]) -> None:
    """Wrap each dotted kinlab name wherever kinlab exposes that object; ``allowed`` run trusted."""
    modules = [m for n, m in list(sys.modules.items()) if n.startswith("kinlab") and not n.startswith("kinlab.grading")]
    for dotted, wrap in [(d, None) for d in names] + [(d, _trusted) for d in allowed]:
        owner, attr, original = resolve(dotted)
        wrapped = wrap(original) if wrap else _guard(dotted, original)
        setattr(owner, attr, wrapped)
        if isinstance(owner, types.ModuleType):
            for m in modules:
                for k, v in list(vars(m).items()):
                    if v is original:
                        setattr(m, k, wrapped)


class _TimeUp(BaseException):
    """A time limit of the grading ran out (a BaseException: ``except Exception`` does not swallow it)."""

    def __init__(self, kind: str) -> None:
        super().__init__(kind)
        self.kind = kind  # "cpu" or "wall"


def _time_up(signum: int, frame: Any) -> None:
    raise _TimeUp("cpu" if signum == signal.SIGPROF else "wall")


def _limit(wall: float = 0.0, cpu: float = 0.0) -> None:
    """Arm (or, with zeros, disarm) this process's wall-clock and CPU-time alarms."""
    signal.setitimer(signal.ITIMER_REAL, wall)
    signal.setitimer(signal.ITIMER_PROF, cpu)


def load_submission(
    chunks: list[dict[str, Any]], seconds: float = 0.0
) -> tuple[types.ModuleType, list[str], int | None]:
    """Run the submission's chunks (notebook cells, or top-level statements of a .py) in order.

    A chunk that fails is reported and skipped, so a crash costs only what it leaves undefined.
    seconds  wall-clock budget of all the chunks (0: none): the statement running when it ends is
             stopped, what was defined before it is kept, and the statements after it do not run
    returns  the module, one message per failed chunk, and the index of the chunk stopped (or None)
    """
    module = types.ModuleType(SUBMISSION)
    module.__file__ = f"{SUBMISSION}.py"
    module.display = _display  # what IPython provides in a notebook; the student may import the real one
    module.get_ipython = _Shell(module.__dict__).get  # what a notebook's magics became (see submission.py)
    sys.modules[SUBMISSION] = module
    _remember_sources(chunks)
    errors = []
    if seconds:
        signal.signal(signal.SIGALRM, _time_up)
        _limit(wall=seconds)
    try:
        for stopped, chunk in enumerate(chunks):
            try:
                code = compile(chunk["source"], chunk["filename"], "exec")
                exec(code, module.__dict__)
            except _TimeUp:
                errors.append(
                    say("statement_failed", where=chunk["label"], reason=say("top_level_timeout", limit=seconds))
                )
                return module, errors, stopped
            except BaseException as exc:  # student code may raise anything, SystemExit included
                errors.append(say("statement_failed", where=chunk["label"], reason=_student_traceback(exc)))
                if isinstance(exc, ModuleNotFoundError) and exc.name:
                    _note_missing(chunk["source"], exc.name.partition(".")[0])
    finally:
        _limit()
    return module, errors, None


_UNBOUND: dict[str, dict[str, str]] = {}  # name the submission failed to bind -> {"package", "statement"}


def _note_missing(source: str, package: str) -> None:
    """The names that ``import package ...`` statements in ``source`` would have bound."""
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            module = node.module if isinstance(node, ast.ImportFrom) else None
            for a in node.names:
                if (module or a.name).partition(".")[0] == package:
                    name = a.asname or (a.name if module else a.name.partition(".")[0])
                    _UNBOUND[name] = {"package": package, "statement": ast.unparse(node)}


def _remember_sources(chunks: list[dict[str, Any]]) -> None:
    """The submission's lines, for tracebacks to quote the failing line (its files are not on disk here)."""
    files: dict[str, list[str]] = {}
    for chunk in chunks:
        lines = files.setdefault(chunk["filename"], [])
        for i, line in enumerate(source_lines(chunk["source"])):
            if line.strip():  # the rest is the padding that keeps line numbers
                lines.extend(["\n"] * (i + 1 - len(lines)))
                lines[i] = line
    for name, lines in files.items():
        linecache.cache[name] = (sum(map(len, lines)), None, lines, name)


class _Shell:
    """``get_ipython()`` for a notebook's code, which IPython's transformer wrote with calls to it.

    Line magics, shell escapes and help do nothing here (what they show does not count), except
    ``%time statement``, which runs its statement as Jupyter does (``%time x = f()`` defines x).
    """

    def __init__(self, namespace: dict[str, Any]) -> None:
        self.namespace = namespace

    def get(self) -> _Shell:
        return self

    def run_line_magic(self, name: str, line: str, _stack_depth: int = 1) -> None:
        if name == "time":
            caller = sys._getframe(1)
            pad = "\n" * (caller.f_lineno - 1)  # on the student's line, for tracebacks
            exec(compile(pad + line, caller.f_code.co_filename, "exec"), self.namespace)

    def getoutput(self, cmd: str, split: bool = True, depth: int = 0) -> list[str]:
        return []  # x = !ls: no shell while grading

    def __getattr__(self, name: str) -> Callable[..., None]:
        return lambda *args, **kwargs: None  # system, set_next_input, ...: nothing to do


def _display(*objects: Any, **kwargs: Any) -> None:
    """IPython's ``display`` outside a notebook: shows nothing (pictures do not count)."""


def _student_traceback(exc: BaseException, limit: int = 12) -> str:
    """The exception with only the student's frames (the grader's own frames are noise)."""
    if isinstance(exc, SyntaxError):
        return "".join(traceback.format_exception_only(type(exc), exc)).strip()
    tb = [f for f in traceback.extract_tb(exc.__traceback__) if not f.filename.startswith(str(Path(__file__).parent))]
    lines = traceback.format_list(tb[-limit:]) + traceback.format_exception_only(type(exc), exc)
    return "".join(lines).rstrip()


def _describe(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return say("value_array", shape=value.shape, dtype=value.dtype)
    text = repr(value)
    text = text if len(text) <= 80 else text[:77] + "..."
    return say("value_other", type=type(value).__name__, text=text)


def _as_number(value: Any, what: str) -> np.ndarray:
    """A single real number as a 0-d array, in the number type it came in (float32 is judged as float32)."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.ndarray, np.generic)):
        raise TypeError(say("returned_not_number", what=what, value=_describe(value)))
    arr = np.asarray(value)
    if arr.shape != () or not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise TypeError(say("returned_not_single_number", what=what, value=_describe(value)))
    return arr


def _as_array(value: Any, what: str) -> np.ndarray:
    """What ``np.asarray`` makes of the result (lists, tuples, numpy scalars), if that is real numbers.

    The dtype is kept (the judge widens its tolerance to a float32 result's resolution, and says so);
    the shape is judged against the documented one by the judge.
    """
    try:
        arr = np.asarray(value)
    except Exception:  # ragged lists and other things numpy refuses
        arr = None
    if arr is None or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool) or np.iscomplexobj(arr):
        raise TypeError(say("returned_not_array", what=what, value=_describe(value)))
    return np.array(arr)


def make_args(job: Job, inputs: dict[str, np.ndarray], reference: Callable[[str], Callable]) -> list[Any]:
    """The call's arguments, rebuilt from plain arrays (fresh objects for every call)."""
    args = []
    objective = None
    for name in job.args:
        kind = argument_kind(name)
        if kind == "skeleton":
            args.append(decode_skeleton(inputs))
        elif kind == "keyframes":
            args.append(decode_keyframes(inputs))
        elif kind in ("objective", "gradient", "projection"):
            if objective is None:
                make = reference("end_effectors_objective_and_gradient")
                objective = make(decode_skeleton(inputs), inputs["b"].copy(), inputs["xb0"].copy())
            args.append(objective[("objective", "gradient", "projection").index(kind)])
        elif kind == "int":
            args.append(int(inputs[name]))
        elif kind == "float":
            args.append(float(inputs[name]))
        else:  # a 0-d array is a literal number or string of the case: hand it over as one
            args.append(inputs[name].item() if inputs[name].ndim == 0 else inputs[name].copy())
    return args


def call_case(fn: Callable, job: Job, inputs: dict[str, np.ndarray], reference: Callable[[str], Callable]) -> dict:
    """Call ``fn`` on one case and turn what it returns into plain arrays.

    returns  {"outputs": {name: array}, "error": str | None}; ``error`` says what went wrong
             (an exception, a forbidden call, or a result of the wrong kind)
    """
    name, returns = job.function, job.returns
    args = make_args(job, inputs, reference)
    outputs: dict[str, np.ndarray] = {}
    _State.active, _State.tripped = name, None
    timeout = False
    try:
        if job.case_cpu:  # each case its own budget: CPU time, and wall clock as a generous guard
            signal.signal(signal.SIGALRM, _time_up)
            signal.signal(signal.SIGPROF, _time_up)
            _limit(wall=job.case_wall, cpu=job.case_cpu)
        result = fn(*args)
        if returns == "float":
            outputs["value"] = _as_number(result, name)
        elif returns == "skeleton":
            from ..skeleton import Skeleton

            if not isinstance(result, Skeleton):
                raise TypeError(say("returned_not_skeleton", what=name, value=_describe(result)))
            outputs["xzx"] = np.array(result.xzx)
            outputs["input_xzx"] = np.array(args[job.args.index("skeleton")].xzx)
            outputs["same_object"] = np.array(result is args[job.args.index("skeleton")])
        elif returns == "objective":
            if not (isinstance(result, (tuple, list)) and len(result) == 3 and all(map(callable, result))):
                raise TypeError(say("returned_not_objective", what=name, value=_describe(result)))
            f, grad_f, proj_z = result
            probes = inputs["probes"]
            outputs["f"] = np.array([_as_number(f(z.copy()), "f") for z in probes])
            outputs["grad_f"] = np.stack([_as_array(grad_f(z.copy()), "grad_f") for z in probes])
            outputs["proj_z"] = np.stack([_as_array(proj_z(z.copy()), "proj_z") for z in probes])
        else:
            outputs["value"] = _as_array(result, name)
        _limit()
        error = None
    except _TimeUp as up:
        _limit()
        timeout, limit = True, job.case_cpu if up.kind == "cpu" else job.case_wall
        error = say("case_cpu" if up.kind == "cpu" else "case_wall", limit=limit)
    except ForbiddenCall:
        error = _State.tripped
    except BaseException as exc:  # report whatever the student's code raised
        error = _student_traceback(exc)
        if (isinstance(exc, ValueError) and "could not broadcast" in str(exc)) or isinstance(
            exc, np.exceptions.AxisError
        ):
            error += "\n(a numpy shape error: check the shapes of your arrays against the docstring)"
    finally:
        _limit()
        _State.active = None
    if _State.tripped:  # tripped even if the student caught ForbiddenCall
        error, outputs = _State.tripped, {}
    return {"outputs": outputs if error is None else {}, "error": error, "forbidden": bool(_State.tripped),
            "timeout": timeout}  # fmt: skip


def run_jobs(
    jobs: list[Job], cases: dict[str, dict[str, np.ndarray]], chunks: list[dict], out: Path,
    start_job: Callable[[Path], None],
) -> None:  # fmt: skip
    """The child's work: guards, the submission's top-level code once, then each job's cases.

    Job ``k`` writes its files into ``out / job_folder(k)``, and :data:`DONE` there when it is
    complete, so the grader knows how far a process that died got.  ``start_job(folder)`` is
    called before each job (the sandbox points the output at that job's own file).
    """
    # Captured before the guards go in and before student code runs (which could patch kinlab).
    dotted = {g: d for job in jobs for g, d in job.references.items()}
    dotted["end_effectors_objective_and_gradient"] = "kinlab.end_effectors_objective_and_gradient"
    references = {g: resolve(d)[2] for g, d in dotted.items()}
    names = {f"kinlab.{g}" for job in jobs for g in job.graded} | {f for job in jobs for f in job.forbidden}
    install_guards(sorted(names), jobs[0].allowed)
    t0 = time.perf_counter()
    module, errors, stopped = load_submission(chunks, jobs[0].import_wall)
    _write_json(out / IMPORTED, {"errors": errors, "seconds": time.perf_counter() - t0, "missing": _UNBOUND,
                                 "stopped_at": stopped})  # fmt: skip
    for k, job in enumerate(jobs):
        folder = out / job_folder(k)
        folder.mkdir()
        start_job(folder)
        _State.guarded = {f"kinlab.{g}" for g in job.graded} | set(job.forbidden)
        _run_job(job, module, cases, folder, lambda fname: _trusted(references[fname]))
        _write_json(folder / DONE, {})


def _run_job(job: Job, module: types.ModuleType, cases, out: Path, reference: Callable[[str], Callable]) -> None:
    """One graded function on its cases, isolated (kinlab's callees) then cascaded (the student's own)."""
    fn = module.__dict__.get(job.function)
    if not callable(fn):
        defined = sorted(k for k in vars(module) if not k.startswith("_") and k not in ("display", "get_ipython"))
        _write_json(out / MISSING, {"defined": defined})  # (less the two names the grader put there)
        return
    own = {c: module.__dict__.get(c) for c in job.calls}
    modes = [(False, {c: _recorded(c, reference(c)) for c in job.calls})]
    if job.calls and job.cascade:
        modes.append((True, own))
    try:
        for cascade, callees in modes:
            _set_callees(module, callees)
            for i, key in enumerate(job.cases):
                t0 = time.perf_counter()
                _State.called = set()
                res = call_case(fn, job, cases[key], reference)
                np.savez(out / case_file(i, "npz", cascade), **res["outputs"])
                outcome = CaseOutcome(res["error"], res["forbidden"], time.perf_counter() - t0,
                                      sorted(_State.called), res["timeout"])  # fmt: skip
                _write_json(out / case_file(i, "json", cascade), outcome.to_json())
    finally:
        _set_callees(module, own)  # the next function sees the student's own again


def _set_callees(module: types.ModuleType, callees: dict[str, Callable | None]) -> None:
    """Bind each callee in the submission (None: one the student never wrote stays undefined)."""
    for c, f in callees.items():
        module.__dict__.pop(c, None) if f is None else module.__dict__.__setitem__(c, f)


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data))
    tmp.replace(path)
