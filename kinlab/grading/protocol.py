"""The contract between the grader, the sandbox and the student process, as typed values.

The grader describes what to grade as one :class:`Job` per graded function; the sandbox adds the
limits and hands the jobs (as JSON, :data:`JOBS`) to one student process, which runs the
submission's top-level code once and then every job.  It writes its answers into its output
folder under the names below: :data:`READY` once it has dropped privileges, :data:`IMPORTED`
once the top-level code ran; then in job ``k``'s folder :func:`job_folder`: :data:`MISSING`
when the graded function is not defined, per case :func:`case_file` (a JSON
:class:`CaseOutcome` and an ``.npz`` of the outputs, with the :data:`CASCADE` prefix for the run
with the student's own callees), the job's printed output :data:`OUTPUT`, and :data:`DONE` once
the job is complete.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

__all__ = ["CASCADE", "DONE", "IMPORTED", "JOBS", "MISSING", "OUTPUT", "READY", "CaseOutcome", "Job", "case_file",
           "job_folder"]  # fmt: skip

READY = "ready"  # the child has set its limits and dropped privileges: student code starts now
IMPORTED = "imported.json"  # {"errors", "seconds", "missing", "stopped_at"}: the top-level code ran
MISSING = "missing.json"  # {"defined"}: the graded function is not defined by the submission
CASCADE = "cascade-"  # prefix of the case files of the run with the student's own callees
JOBS = "jobs.json"  # [Job, ...]: what the student process grades, in order
OUTPUT = "output.txt"  # what a job printed (its own share of the output limit)
DONE = "done.json"  # {}: the job ran to its end


def job_folder(index: int) -> str:
    """The name of job ``index``'s folder in the student process's output folder."""
    return f"job{index}"


def case_file(index: int, kind: str, cascade: bool = False) -> str:
    """The name of case ``index``'s file: ``kind`` "json" (its :class:`CaseOutcome`) or "npz" (its outputs)."""
    return f"{CASCADE if cascade else ''}{index}.{kind}"


@dataclass
class Job:
    """One graded function on some of its cases: what the grader asks, then the sandbox's limits."""

    function: str
    args: list[str]
    returns: str
    calls: list[str] = field(default_factory=list)  # graded callees, kinlab's while it is graded
    references: dict[str, str] = field(default_factory=dict)  # callee -> dotted reference
    graded: list[str] = field(default_factory=list)  # kinlab functions a submission must not call
    forbidden: list[str] = field(default_factory=list)
    cases: list[str] = field(default_factory=list)  # case keys, in order: case i is case_file(i, ...)
    cascade: bool = True  # also run the cases with the student's own callees
    # set by the sandbox
    allowed: list[str] = field(default_factory=list)  # kinlab entry points students may call anywhere
    user: list[int] | None = None  # [uid, gid] to drop to, as root
    memory_mb: int = 0
    cpu: float = 0.0  # CPU seconds of the whole process (every job's cases and the top-level code)
    output_kb: int = 0
    case_cpu: float = 0.0  # CPU seconds of each case (0: no per-case limit, as when building)
    case_wall: float = 0.0  # wall-clock guard of each case
    import_wall: float = 0.0  # wall-clock seconds of the top-level code (0: none)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Job:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


@dataclass
class CaseOutcome:
    """How one case went in the student process (its outputs are in the ``.npz`` beside it)."""

    error: str | None  # None when it returned something of the right kind
    forbidden: bool = False  # it called a kinlab function it must not call
    seconds: float = 0.0
    called: list[str] = field(default_factory=list)  # the graded callees it really called
    timeout: bool = False  # stopped at its own time limit

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> CaseOutcome:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})
