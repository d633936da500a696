"""Pictures in the feedback: a failing visible FK, skinning or IK case drawn beside its reference.

A picture is two square panels from one fixed view, the student's result on the left and the
reference on the right, framed alike: on the reference and the student's result near it (a wild
result runs off its panel rather than shrinking the reference to a dot).  What a panel shows
depends on what the graded function returns (:func:`case_panels` tells them apart by the shapes
of the reference outputs):

* ``bones``  (n, 4, 4) posed transforms of a skeleton (forward kinematics): each bone from its
  tail to its tip, as :func:`kinlab.tails` and :func:`kinlab.tips` place them with those transforms
* ``tips``   (3k,) tips of the bones ``b`` (``transformed_tips``): the points, over the posed skeleton
* ``points`` (m, 3) vertices like ``V`` (skinning): the points, over the posed skeleton
* ``pose``   a (3n,) pose reaching for goals (IK): the chain posed by it, its end effectors and the goals

Only the grader draws, after the student process has ended: :func:`render` uses matplotlib's Agg
canvas without pyplot (no global figure state), and its PNG is cut to a few colours.  The
Gradescope test then carries :func:`html_feedback` (``output_format: "html"``): the text
feedback escaped in ``<pre>``, a caption and the picture as a ``data:`` URI; every other test
keeps its plain text.  :func:`report_page` is the same for a student's own browser
(``kinlab check --html``).
"""

from __future__ import annotations

import base64
import html
import importlib.util
import io
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..kinematics import forward_kinematics, tails, tips
from ..notebook.look import BACKGROUND, CAMERA_DIRECTION, CAMERA_UP, GOAL
from .cases import decode_skeleton
from .messages import say
from .spec import FunctionSpec

__all__ = [
    "MAX_BYTES", "MAX_PICTURES", "PANEL_PX", "Panel", "available", "case_panels", "feedback_text", "html_feedback",
    "project", "render", "report_page",
]  # fmt: skip

PANEL_PX = 200  # each panel is PANEL_PX x PANEL_PX pixels; a picture is two of them side by side
MAX_BYTES = 12_000  # a picture's PNG is at most this big (a larger one is left out, never cut)
MAX_PICTURES = 10  # pictures per submission: the first failing visible cases, in the feedback's order
_SHADES = 4  # blends of each colour with the background in the PNG's palette (anti-aliased edges)
_DPI = 100
_MARGIN = 1.15  # the framed extent times this fills a panel
_REACH = 1.0  # the frame takes in the student's result up to this many reference sizes beyond the reference
_HUGE = 1e100  # a student's numbers are clipped to ±this (1e308 would overflow to inf in the projection)
_FAR = 1e3  # a student's coordinates are clipped to this many panel sizes (Agg cannot draw at 1e300)
BONE = (0.20, 0.40, 0.80)
CONTEXT = (0.78, 0.78, 0.80)  # the posed input skeleton behind points
POINT = (0.90, 0.45, 0.10)
DIVIDER = (0.55, 0.55, 0.58)


@dataclass(frozen=True)
class Panel:
    """What one panel shows, in world coordinates.

    bones    (m, 2, 3) segments (tail, tip) of the result's bones
    points   (p, 3) the result's points (tips, skinned vertices, end effectors)
    context  (c, 2, 3) segments drawn faint behind them (the input's posed skeleton)
    goals    (g, 3) IK goals, drawn as crosses
    """

    bones: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    context: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    goals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


def available() -> bool:
    """Whether pictures can be drawn here (matplotlib is installed; the Gradescope bundle installs it)."""
    return importlib.util.find_spec("matplotlib") is not None


def _segments(skel, T: np.ndarray) -> np.ndarray:
    """(n, 2, 3) tail and tip of every bone of ``skel`` with the posed transforms ``T`` (n, 4, 4)."""
    return np.stack([tails(skel, T=T), tips(skel, T=T)], axis=1)


def _kind(spec: FunctionSpec, inputs: dict[str, np.ndarray], want: np.ndarray) -> str | None:
    """Which picture a result like ``want`` (the reference's "value") gets; None: no picture."""
    if "skeleton.parent" not in inputs:
        return None
    n = len(inputs["skeleton.parent"])
    if spec.returns == "pose" and "xb0" in inputs and want.shape == (3 * n,):
        return "pose"
    if spec.returns != "array":
        return None
    if "skeleton" in spec.args and want.shape == (n, 4, 4):
        return "bones"
    if "skeleton" in spec.args and "b" in inputs and want.shape == (3 * len(inputs["b"]),):
        return "tips"
    if "V" in inputs and want.shape == inputs["V"].shape and want.ndim == 2 and want.shape[1] == 3:
        return "points"
    return None


def _panel(kind: str, inputs: dict[str, np.ndarray], value: np.ndarray) -> Panel:
    """The panel of a result ``value`` (already checked: the reference's shape, finite numbers)."""
    skel = decode_skeleton(inputs)
    if kind == "bones":
        return Panel(bones=_segments(skel, value))
    if kind == "pose":
        posed = skel.at(value)
        return Panel(bones=_segments(posed, forward_kinematics(posed)), points=tips(posed, inputs["b"]),
                     goals=inputs["xb0"].reshape(-1, 3))  # fmt: skip
    T = inputs["T"] if "T" in inputs else forward_kinematics(skel)  # skinning's T: the posed input skeleton
    return Panel(points=value.reshape(-1, 3), context=_segments(skel, T))


def case_panels(
    spec: FunctionSpec, inputs: dict[str, np.ndarray], got: dict[str, np.ndarray], expected: dict[str, np.ndarray]
) -> tuple[Panel, Panel] | None:
    """(the student's panel, the reference's panel) of one case, or None when it gets no picture.

    No picture when the function's result is not one of the kinds above, or the student's result
    cannot be drawn: missing, another shape than the reference's, not real numbers, NaN or inf
    (the text feedback says what is wrong with it).  Whether the case is visible is the caller's
    to decide: a hidden case must not be drawn (the reference panel is its expected output).
    """
    want = expected.get("value")
    kind = None if want is None else _kind(spec, inputs, want)
    value = got.get("value")
    if kind is None or value is None or value.shape != want.shape or value.dtype.kind not in "iuf":
        return None
    value = value.astype(np.float64)
    if not np.isfinite(value).all():
        return None
    value = np.clip(value, -_HUGE, _HUGE)  # far off any frame, and its products stay finite
    return _panel(kind, inputs, value), _panel(kind, inputs, want.astype(np.float64))


def _view() -> np.ndarray:
    """(2, 3) the view's right and up axes: the notebooks' camera direction, orthographic."""
    back = np.asarray(CAMERA_DIRECTION, float)
    back /= np.linalg.norm(back)
    right = np.cross(CAMERA_UP, back)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(back, right)])


def project(points: np.ndarray) -> np.ndarray:
    """(..., 3) world points -> (..., 2) picture coordinates (right, up), orthographic along the fixed view."""
    return points @ _view().T


def _extent(panel: Panel) -> np.ndarray:
    """(2, 2) the lowest and highest picture coordinates of ``panel``."""
    flat = project(np.concatenate([panel.bones.reshape(-1, 3), panel.points, panel.context.reshape(-1, 3),
                                   panel.goals]))  # fmt: skip
    return np.stack([flat.min(axis=0), flat.max(axis=0)])


def _frame(yours: Panel, reference: Panel) -> tuple[np.ndarray, float]:
    """The centre (2,) and half-width of the square that frames both panels: the reference and as
    much of the student's result as lies within :data:`_REACH` reference sizes of it."""
    lo, hi = _extent(reference)
    size = max(float(np.max(hi - lo)), 1e-9)
    near = np.clip(_extent(yours), lo - _REACH * size, hi + _REACH * size)
    lo, hi = np.minimum(lo, near[0]), np.maximum(hi, near[1])
    return 0.5 * (lo + hi), 0.5 * _MARGIN * float(np.max(hi - lo))


def _draw(ax: Any, panel: Panel, centre: np.ndarray, half: float) -> None:
    from matplotlib.collections import LineCollection

    def flat(p: np.ndarray) -> np.ndarray:  # clipped: a far-off result still draws (off its panel)
        return np.clip(project(p), centre - _FAR * half, centre + _FAR * half)

    ax.set_axis_off()
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.add_collection(LineCollection(flat(panel.context), colors=[CONTEXT], linewidths=1.5))
    ax.add_collection(LineCollection(flat(panel.bones), colors=[BONE], linewidths=2.0))
    joints = flat(panel.bones.reshape(-1, 3))
    ax.plot(joints[:, 0], joints[:, 1], "o", color=BONE, markersize=3, linestyle="none")
    size = 2 if len(panel.points) > 50 else 4  # a skinned mesh's many vertices, or a few tips
    points, goals = flat(panel.points), flat(panel.goals)
    ax.plot(points[:, 0], points[:, 1], "o", color=POINT, markersize=size, linestyle="none")
    ax.plot(goals[:, 0], goals[:, 1], "x", color=GOAL, markersize=7, markeredgewidth=2, linestyle="none")


def _palette() -> Any:
    """The PNG's palette: the background, each colour drawn, and their blends with the background
    (the anti-aliased edges), so the picture keeps its exact colours in a few kB."""
    from PIL import Image

    inks = np.array([BONE, CONTEXT, POINT, GOAL, DIVIDER])
    blend = np.linspace(0.0, 1.0, _SHADES + 1)[1:, None, None]
    colours = np.concatenate([[BACKGROUND], (blend * inks + (1 - blend) * np.asarray(BACKGROUND)).reshape(-1, 3)])
    palette = Image.new("P", (1, 1))
    palette.putpalette(np.round(255 * colours).astype(np.uint8).ravel().tolist())
    return palette


def render(panels: tuple[Panel, Panel]) -> bytes | None:
    """The PNG of (the student's, the reference's) panels side by side, or None above :data:`MAX_BYTES`.

    Both are framed alike, so a result equal to the reference gives two equal halves.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from PIL import Image  # matplotlib's own dependency

    fig = Figure(figsize=(2 * PANEL_PX / _DPI, PANEL_PX / _DPI), dpi=_DPI, facecolor=BACKGROUND)
    FigureCanvasAgg(fig)
    centre, half = _frame(*panels)
    for k, panel in enumerate(panels):
        _draw(fig.add_axes((k / 2, 0.0, 0.5, 1.0)), panel, centre, half)
    fig.add_artist(Line2D([0.5, 0.5], [0.0, 1.0], transform=fig.transFigure, color=DIVIDER, linewidth=1))
    canvas = fig.canvas
    canvas.draw()
    rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3])
    buf = io.BytesIO()
    rgb.quantize(palette=_palette(), dither=Image.Dither.NONE).save(buf, format="PNG", optimize=True)
    png = buf.getvalue()
    return png if len(png) <= MAX_BYTES else None


def html_feedback(text: str, png: bytes, function: str) -> str:
    """A Gradescope test's ``output`` in the "html" format: ``text`` escaped in ``<pre>``, then the picture.

    Only ``<pre>``, ``<p>`` and ``<img>`` (``src`` a PNG ``data:`` URI, ``alt``, ``width``,
    ``height``) are used, so an allow-list sanitiser keeps all of it.  ``</pre>`` is on a line of
    its own: the text's last line reads as it does in the plain format.
    """
    src = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
    alt = html.escape(say("picture_alt", function=function))
    return (
        f"<pre>{html.escape(text, quote=False)}\n</pre>\n<p>{html.escape(say('picture_caption'), quote=False)}</p>\n"
        f'<img src="{src}" alt="{alt}" width="{2 * PANEL_PX}" height="{PANEL_PX}">'
    )


_PRE = re.compile(r"<pre>(.*)\n</pre>", re.S)


def feedback_text(test: dict[str, Any]) -> str:
    """The plain text feedback of a Gradescope test (of an "html" one: its text, without the picture)."""
    if test.get("output_format") != "html":
        return test["output"]
    return html.unescape(_PRE.match(test["output"])[1])


_STYLE = (
    "body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em}"
    "pre{white-space:pre-wrap;background:#f5f5f7;padding:.6em}"
    ".passed{color:#1a7f37}.failed{color:#b42318}"
)


def report_page(results: dict[str, Any], title: str) -> str:
    """A self-contained HTML page of a grading's results (``kinlab check --html``): the summary,
    then each case's name, score and feedback, with its picture where the Gradescope test has one."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<pre>{html.escape(results['output'], quote=False)}\n</pre>",
    ]
    for t in results["tests"]:
        mark = "passed" if t["status"] == "passed" else "failed"
        head = f"{html.escape(t['name'], quote=False)} ({t['score']:g} / {t['max_score']:g})"
        parts.append(f'<h2 class="{mark}">{head}</h2>')
        if t.get("output_format") == "html":
            parts.append(t["output"])
        else:
            parts.append(f"<pre>{html.escape(t['output'], quote=False)}\n</pre>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
