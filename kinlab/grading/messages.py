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
    # why a result is wrong: reasons listed under "Wrong result:", each completing that line
    "label_result": "the result",
    "label_probes": "{output}(a) at the probe poses",
    "label_input_xzx": "the input skeleton's xzx after the call",
    "label_returned_xzx": "the returned skeleton's xzx",
    "wrong_nothing": "{label}: nothing came back",
    "wrong_shape": "{label}: expected shape {want_shape}, returned shape {got_shape}{hint}",
    "hint_reshape": " (the right number of entries: reshape it)",
    "hint_transposed": " (transposed?)",
    "wrong_bool": "{label}: returned booleans (dtype bool); expected numbers",
    "wrong_nan": "{label}: returned NaN in {count} of {size} entries (first at index {first})",
    "wrong_inf": "{label}: returned inf in {count} of {size} entries (first at index {first})",
    "wrong_values": "{label}: {count} of {size} entries differ by more than atol={atol:g} + rtol={rtol:g}·|expected|",
    "wrong_precision": "; returned {dtype}, compared at {dtype} precision",
    "row_returned": "    {where}: returned {got_text}",
    "row_expected": "    {where}: expected {want_text}, returned {got_text} (error {error_text})",
    "row_more": "    ... and {more} more",
    "row_hidden": "    (a hidden case: expected values are not shown)",
    "wrong_same_object": "returned the input skeleton itself; expected a new copy (the input must not change)",
    "row_input_changed": "    (the input skeleton must not be modified)",
    "wrong_sigma_not_finite": "returned σ = {sigma}; expected a finite step length",
    "wrong_sigma_zero": (
        "returned σ = 0, but σ = max_step·2^-k lowers f for some k (σ = {want:g}: f goes {f0:.6g} -> {f1:.6g})"
    ),
    "wrong_sigma_not_halved": (
        "returned σ = {sigma:g}; expected max_step·2^-k = {max_step:g}·2^-k for a whole k >= 0 (or 0)"
    ),
    "wrong_sigma_no_decrease": (
        "returned σ = {sigma:g}, but it does not lower f: f(proj(z + σ·dz)) = {f1:.6g} >= f(z) = {f0:.6g}"
    ),
    "wrong_sigma_too_small": (
        "returned σ = {sigma:g}, but the larger step 2σ = {twice:g} (tried first) already lowers f; "
        "halve only until f decreases"
    ),
    "wrong_pose_shape": "the returned pose: expected shape {want_shape}, returned shape {got_shape}",
    "wrong_pose_not_finite": "the returned pose has NaN or inf in {count} entries",
    "wrong_pose_limits": "the returned pose breaks the joint limits: a[{j}] = {value:.6g} is outside [{lo:g}, {hi:g}]",
    "wrong_energy_up": "the energy went up: E(start) = {e0:.6g}, E(returned) = {e:.6g}",
    "wrong_not_close": (
        "did not get close enough to the goals: E(start) = {e0:.6g}, E(returned) = {e:.6g}{reference}; "
        "the end effectors stop {gaps} from their goals"
    ),
    "hint_reference": " (the reference reaches {e_ref:.6g})",
    # what the case called the function with
    "called": "Called {function}({args}) with",
    "called_nothing": "Called {function}()",
    "arg_skeleton": "    skeleton = {rig} rig with {n} bones{posed}",
    "arg_posed": " (posed)",
    "arg_keys": "    keyframes = {n} keys",
    "arg_keyframes": "    keyframes = [{keys}]",
    "arg_reference": "    {arg} = the reference {arg} for bones {bones}",
    "arg_shape": "    {arg} = array of shape {shape}",
    "arg_number": "    {arg} = a number",
    "arg_values": "    {arg} = {values}",
    # what the student process says of a call
    "forbidden_call": (
        "{function} called {callee}, kinlab's own implementation; the course's rules forbid "
        "calling kinlab's versions of the graded functions, so it gets 0 points"
    ),
    "statement_failed": "{where} failed: {reason}",
    "returned_not_number": "{what} returned {value}; expected a number",
    "returned_not_single_number": "{what} returned {value}; expected a single real number",
    "returned_not_array": "{what} returned {value}; expected a numpy array of real numbers",
    "returned_not_skeleton": "{what} returned {value}; expected a kinlab.Skeleton",
    "returned_not_objective": "{what} returned {value}; expected a tuple (f, grad_f, proj_z) of functions",
    "value_array": "a numpy array of shape {shape} and dtype {dtype}",
    "value_other": "a {type} ({text})",
    # the picture of a failing visible case (kinlab/grading/pictures.py), and its page
    "picture_caption": (
        "Left: your result; right: the reference, both from the same fixed view "
        "(bones in blue, points in orange, the posed input skeleton in grey, goals as red crosses)."
    ),
    "picture_alt": "Your result of {function} beside the reference.",
    # the score lines
    "visible_total": "Visible cases: {got:g} / {most:g} points (hidden cases, {hidden:g} more points, are {when})",
    "total": "Score: {got:g} / {most:g}",
}


def say(message: str, /, **fields: object) -> str:
    """The message named ``message`` with its fields filled in (KeyError for an unknown message or field)."""
    return MESSAGES[message].format(**fields)
