"""Judging one returned case against the reference outputs, with feedback a student can act on.

Each check returns ``None`` (passed) or a message: what was expected and what came back (shapes,
the first few mismatching entries with their error), never a hidden case's expected values.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..kinematics import transformed_tips
from .cases import decode_skeleton
from .messages import say
from .spec import Case, FunctionSpec

__all__ = ["compare_arrays", "describe_call", "judge"]

_SHOW = 4  # mismatching entries shown


PRECISION_ULPS = 64  # a result in a coarser float type is compared to this many units of its resolution


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _pair(want: float, got: float) -> tuple[str, str]:
    """Expected and returned values with enough digits to tell them apart (never two equal-looking numbers)."""
    for digits in (6, 9, 12, 17):
        a, b = f"{want:.{digits}g}", f"{got:.{digits}g}"
        if a != b:
            return a, b
    return a, b


def resolution(dtype: np.dtype) -> float:
    """The relative resolution at which a result of ``dtype`` is compared: 0 for float64 and integers,
    ``PRECISION_ULPS`` machine epsilons for a coarser float type (float32: 7.6e-06)."""
    dtype = np.dtype(dtype)
    if not np.issubdtype(dtype, np.floating) or np.finfo(dtype).eps <= np.finfo(np.float64).eps:
        return 0.0
    return PRECISION_ULPS * float(np.finfo(dtype).eps)


def compare_arrays(
    label: str, got: np.ndarray | None, want: np.ndarray, rtol: float, atol: float, hidden: bool
) -> str | None:
    """None when ``got`` matches ``want`` to ``|got - want| <= atol + rtol·|want|``; else why not.

    A result in a coarser float type than float64 (float32) is compared at its own resolution:
    rtol and atol are widened to at least :func:`resolution` (times the largest |expected| for atol).
    """
    if got is None:
        return say("wrong_nothing", label=label)
    if got.shape != want.shape:
        hint = ""
        if got.size == want.size:
            hint = say("hint_reshape")
        elif got.shape[::-1] == want.shape:
            hint = say("hint_transposed")
        return say("wrong_shape", label=label, want_shape=want.shape, got_shape=got.shape, hint=hint)
    if got.dtype == bool:
        return say("wrong_bool", label=label)
    dtype, coarse = got.dtype, resolution(got.dtype)
    if coarse:
        scale = float(np.max(np.abs(want[np.isfinite(want)]), initial=0.0))
        rtol, atol = max(rtol, coarse), max(atol, coarse * scale)
    got = got.astype(np.float64)
    nan = np.isnan(got) & ~np.isnan(want)
    if nan.any():
        first = tuple(int(i) for i in np.argwhere(nan)[0])
        return say("wrong_nan", label=label, count=int(nan.sum()), size=got.size, first=first)
    inf = np.isinf(got) & ~np.isinf(want)
    if inf.any():
        first = tuple(int(i) for i in np.argwhere(inf)[0])
        return say("wrong_inf", label=label, count=int(inf.sum()), size=got.size, first=first)
    err = np.abs(got - want)
    bad = ~(err <= atol + rtol * np.abs(want))
    if not bad.any():
        return None
    idx = np.argwhere(bad)
    precision = say("wrong_precision", dtype=dtype) if coarse else ""
    lines = [say("wrong_values", label=label, count=int(bad.sum()), size=got.size, atol=atol, rtol=rtol) + precision]
    for i in idx[:_SHOW]:
        i = tuple(int(v) for v in i)
        where = str(list(i)) if i else "value"
        if hidden:
            lines.append(say("row_returned", where=where, got_text=_fmt(got[i])))
        else:
            w, g = _pair(want[i], got[i])
            lines.append(say("row_expected", where=where, want_text=w, got_text=g, error_text=_fmt(err[i])))
    if len(idx) > _SHOW:
        lines.append(say("row_more", more=len(idx) - _SHOW))
    if hidden:
        lines.append(say("row_hidden"))
    return "\n".join(lines)


def describe_call(spec: FunctionSpec, case: Case, inputs: dict[str, np.ndarray]) -> str:
    """``forward_kinematics(skeleton)`` with a short description of each argument."""
    parts = []
    for name in spec.args:
        if name == "skeleton":
            n = len(inputs["skeleton.parent"])
            rig = case.recipe.get("rig", "")
            posed = say("arg_posed") if inputs["skeleton.xzx"].any() else ""
            parts.append(say("arg_skeleton", rig=rig, n=n, posed=posed))
        elif name == "keyframes":
            k = inputs["keyframes.t"]
            if case.hidden:
                parts.append(say("arg_keys", n=len(k)))
            else:
                keys = ", ".join(
                    f"({t:g}, {np.round(v, 4).tolist()})" for t, v in zip(k, inputs["keyframes.values"], strict=True)
                )
                parts.append(say("arg_keyframes", keys=keys))
        elif name in ("f", "grad_f", "proj_z"):
            parts.append(say("arg_reference", arg=name, bones=inputs["b"].tolist()))
        else:
            a = inputs[name]
            if case.hidden or a.size > 12:
                parts.append(say("arg_shape", arg=name, shape=a.shape) if a.ndim else say("arg_number", arg=name))
            else:
                parts.append(say("arg_values", arg=name, values=np.round(a, 6).tolist()))
    args = ", ".join(spec.args)
    if not parts:
        return say("called_nothing", function=spec.name)
    return "\n".join([say("called", function=spec.name, args=args), *parts])


def judge(
    spec: FunctionSpec,
    case: Case,
    inputs: dict[str, np.ndarray],
    expected: dict[str, np.ndarray],
    got: dict[str, np.ndarray],
    reference: Callable[[str], Callable],
) -> str | None:
    """None when the case passes, else the reason."""
    hidden = case.hidden
    if spec.check == "allclose":
        problems = []
        for key, want in expected.items():
            rtol, atol = spec.tolerance(key)
            label = say("label_result") if key == "value" else say("label_probes", output=key)
            msg = compare_arrays(label, got.get(key), want, rtol, atol, hidden)
            if msg:
                problems.append(msg)
        return "\n".join(problems) or None
    if spec.check == "skeleton":
        if bool(got.get("same_object", False)):
            return say("wrong_same_object")
        msg = compare_arrays(say("label_input_xzx"), got.get("input_xzx"), inputs["skeleton.xzx"], 0, 0, False)
        if msg:
            return f"{msg}\n{say('row_input_changed')}"
        return compare_arrays(
            say("label_returned_xzx"), got.get("xzx"), expected["xzx"], *spec.tolerance("xzx"), hidden
        )
    if spec.check == "line_search":
        return _judge_line_search(spec, inputs, expected, got, reference)
    if spec.check == "descent":
        return _judge_descent(spec, inputs, expected, got, reference, hidden)
    raise ValueError(f"unknown check {spec.check!r}")


def _objective(inputs: dict[str, np.ndarray], reference: Callable[[str], Callable]) -> tuple:
    make = reference("end_effectors_objective_and_gradient")
    return make(decode_skeleton(inputs), inputs["b"], inputs["xb0"])


def _judge_line_search(spec, inputs, expected, got, reference) -> str | None:
    """The course's line search: σ = max_step·2^-k, the first (largest) such step that lowers f, or 0 when none does."""
    if "value" not in got:
        return say("wrong_nothing", label=say("label_result"))
    sigma, max_step = float(got["value"]), float(inputs["max_step"])
    want = float(expected["value"])
    f, _, proj = _objective(inputs, reference)
    z, dz = inputs["z"], inputs["dz"]
    f0 = f(z)
    if not np.isfinite(sigma):
        return say("wrong_sigma_not_finite", sigma=sigma)
    if sigma == 0.0:
        if want == 0.0:
            return None
        f1 = f(proj(z + want * dz))
        return say("wrong_sigma_zero", want=want, f0=f0, f1=f1)
    k = np.log2(max_step / sigma) if sigma > 0 else np.nan
    slack = max(1e-9, resolution(got["value"].dtype) / np.log(2))  # a float32 σ is max_step·2^-k to float32's digits
    if not (sigma > 0 and abs(k - round(k)) < slack and round(k) >= 0):
        return say("wrong_sigma_not_halved", sigma=sigma, max_step=max_step)
    sigma = max_step * 2.0 ** -round(k)  # the step it stands for (a float32 σ is rounded)
    f1 = f(proj(z + sigma * dz))
    if not f1 < f0:
        return say("wrong_sigma_no_decrease", sigma=sigma, f0=f0, f1=f1)
    if round(k) > 0 and f(proj(z + 2 * sigma * dz)) < f0:
        return say("wrong_sigma_too_small", sigma=sigma, twice=2 * sigma)
    return None


def _judge_descent(spec, inputs, expected, got, reference, hidden) -> str | None:
    """IK has many solutions: judge feasibility, energy decrease and the energy reached, not angles."""
    z0 = inputs["z"]
    if "value" not in got:
        return say("wrong_nothing", label=say("label_result"))
    z = got["value"].astype(np.float64)
    if z.shape != z0.shape:
        return say("wrong_pose_shape", want_shape=z0.shape, got_shape=z.shape)
    if not np.isfinite(z).all():
        return say("wrong_pose_not_finite", count=int((~np.isfinite(z)).sum()))
    skel = decode_skeleton(inputs)
    f, _, _ = _objective(inputs, reference)
    lo, hi = skel.xzx_min.ravel(), skel.xzx_max.ravel()
    out = (z < lo - 1e-9) | (z > hi + 1e-9)
    if out.any():
        j = int(np.argmax(out))
        return say("wrong_pose_limits", j=j, value=z[j], lo=lo[j], hi=hi[j])
    rtol, atol = spec.tolerance("energy")
    e0, e, e_ref = f(z0), f(z), f(expected["value"])
    if e > e0 + 1e-12:
        return say("wrong_energy_up", e0=e0, e=e)
    if e > e_ref * (1 + rtol) + atol:
        ref = "" if hidden else say("hint_reference", e_ref=e_ref)
        tips = transformed_tips(skel.at(z), inputs["b"]).reshape(-1, 3)
        gaps = ", ".join(f"{d:.4g}" for d in np.linalg.norm(tips - inputs["xb0"].reshape(-1, 3), axis=1))
        return say("wrong_not_close", e0=e0, e=e, reference=ref, gaps=gaps)
    return None
