"""Every sentence of the grading feedback that a student can see, in one place.

Each entry of :data:`MESSAGES` is a :meth:`str.format` template; :func:`say` fills one in.  The
feedback's wording can then be read, reviewed and tested as a whole (``tests/test_grading_messages.py``
renders every one).  A *stop* (``stop_*``) is the predicate of a sentence whose subject says what was
stopped: "Your file's top-level code {stop}", "the process that ran the cases {stop}".
"""

from __future__ import annotations

__all__ = ["MESSAGES", "say"]

MESSAGES: dict[str, str] = {
    # the header of the whole submission's feedback
    "unreadable": "Could not read the submission: {reason}.",
    "submission": "Submission: {name} (sha256 {sha})",
    "top_level_errors": "Your file's top-level code raised errors (the rest of it still ran):",
    "missing_package": (
        "{package} is not installed where this is graded: `{statement}` failed, so what needs it is undefined. "
        "Use numpy, scipy, matplotlib and kinlab, or ask your instructor to add {package} to the assignment."
    ),
    # one function, all its cases
    "top_level_stopped": "Your file's top-level code {stop}, so {function} could not be graded.",
    "not_defined": "{function} is not defined in your file (it defines: {defined}).",
    "top_level_failed_first": "Your file's top-level code failed first:",
    "not_graded": "Not graded.",
    # one case
    "no_result": "No result: the process that ran the cases {stop}.",
    "ended_early": "ended before this case finished (os._exit?)",
    "raised": "It raised an error:",
    "case_cpu": (
        "It was stopped: this case used more than {limit:g} s of CPU time (the limit is per case: "
        "the other cases ran on their own)."
    ),
    "case_wall": (
        "It was stopped: this case took longer than {limit:g} s (wall clock; the limit is per case: "
        "the other cases ran on their own)."
    ),
    "reference_time": "The reference takes {time} here.",
    "top_level_timeout": (
        "this statement was stopped: your file's top-level code took longer than {limit:g} s "
        "(import_time_limit), so the statements after it did not run"
    ),
    "passed": "Passed.",
    "wrong": "Wrong result:",
    "output": "Output printed while grading {function}:",
    "output_cut": "Output printed while grading {function} (truncated to the first {kb} kB):",
    "memory_error": (
        "(the grader caps memory at memory_limit_mb = {memory_mb} MB, which your own computer does not: "
        "look for arrays much larger than the inputs)"
    ),
    "no_network": "network access is not available while grading",
    # the cascaded run: the student's own callees instead of kinlab's
    "cascade_passes": "(Graded with kinlab's {callees}. With your own {callees} instead, it passes too.)",
    "cascade_fails": "(Graded with kinlab's {callees}. With your own {callees} instead, it fails: {reason})",
    "cascade_raises": "(Graded with kinlab's {callees}. With your own {callees} instead, it raises {error})",
    "cascade_unfinished": "(Graded with kinlab's {callees}. With your own {callees} instead, it did not finish.)",
    # why a process stopped (predicates)
    "stop_wall": "took longer than {limit:g} s (wall clock) and was stopped",
    "stop_cpu": "used more than {limit:g} s of CPU time and was stopped",
    "stop_segfault": "crashed the Python process (segmentation fault)",
    "stop_killed": "was killed (signal 9), most likely for using more than {memory_mb} MB of memory",
    "stop_signal": "crashed the Python process ({signal})",
    "stop_exit": (
        "ended the Python process itself (exit status {status}, e.g. sys.exit or os._exit); "
        "a graded function must return"
    ),
    "stop_interrupted": "was stopped because the grading was interrupted",
    "stop_server_died": "was stopped because the sandbox's fork server died (did the code kill it?)",
    # the picture of a failing visible case (kinlab/grading/pictures.py), and its page
    "picture_caption": (
        "Left: your result; right: the reference, both from the same fixed view "
        "(bones in blue, points in orange, goals as red crosses)."
    ),
    "picture_alt": "Your result of {function} beside the reference.",
    # the score lines
    "visible_total": "Visible cases: {got:g} / {most:g} points (hidden cases, {hidden:g} more points, are {when})",
    "total": "Score: {got:g} / {most:g}",
}


def say(message: str, /, **fields: object) -> str:
    """The message named ``message`` with its fields filled in (KeyError for an unknown message or field)."""
    return MESSAGES[message].format(**fields)
