"""Graded assignments: student templates, reference outputs and a sandboxed autograder.

The trust boundary between the grader and student code is :mod:`kinlab.grading.sandbox`.
grading depends on kinlab's math; nothing in kinlab depends on grading.
"""

from __future__ import annotations

from .build import build_assignment, stale_files
from .grader import GraderError, grade_submission, grader_failure, write_results
from .spec import Assignment, SpecError, load_assignment
from .submission import SubmissionError, read_submission

__all__ = [
    "Assignment",
    "GraderError",
    "SpecError",
    "SubmissionError",
    "build_assignment",
    "grade_submission",
    "grader_failure",
    "load_assignment",
    "read_submission",
    "stale_files",
    "write_results",
]
