"""Notebook widgets (ipywidgets 8) that pose, animate and inspect rigs with a live 3D view.

Two backends draw the 3D views, both through the :class:`~kinlab.notebook.look.View` protocol:

- ``backend="live"`` (default): a :class:`~kinlab.notebook.live.LiveView` draws in the browser
  (three.js, WebGL 2); per pose only the bone matrices cross the wire and the GPU skins.  You
  can orbit, pan and zoom with the mouse and drag IK goals.  When the browser reports no WebGL the
  widget switches to pictures by itself.
- ``backend="pyvista"``: a :class:`PictureView`, pictures rendered in the kernel
  (:class:`~kinlab.notebook.viz.Scene`, offscreen VTK) and sent as JPEGs, for browsers without WebGL.

The widgets' state is traitlets, so it can be observed and linked as ipywidgets users expect:
``PoseWidget.pose``, ``TimelineWidget.time`` and ``playing``, ``IKWidget.goals`` and ``result``,
``WeightsWidget.bone`` and ``method`` (``w.observe(f, "pose")``, ``ipywidgets.link``; the synced
ones also ``ipywidgets.jslink``).

Widget callbacks can arrive on any thread (JupyterLab 4.6 with ipykernel 7 handles comm messages
on a subshell thread); slow work (an IK solve, a render, a plot) goes through a one-slot
:class:`~kinlab.notebook.mailbox.Mailbox`, so only the newest request is served.
"""

from __future__ import annotations

import io
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import ipywidgets as W
import numpy as np
import traitlets as t
from numpy.typing import ArrayLike

from .._validate import as_array
from ..animation import INTERPOLATIONS, Animation
from ..errors import KinlabError, KinlabTypeError, KinlabValueError, WeightsError
from ..ik.solver import IKResult, solve_ik
from ..ik.textbook import end_effectors_objective_and_gradient, projected_gradient_descent
from ..kinematics import tips
from ..rig import Rig
from ..skeleton import Skeleton
from ..weights import automatic_weights
from .cells import own_by_cell
from .look import SKINNING_METHODS, Clip, View, check_clip
from .mailbox import Mailbox

__all__ = [
    "BACKENDS", "FrozenArray", "IKWidget", "PictureView", "PoseWidget", "RenderThread", "TimelineWidget",
    "WeightsWidget", "link_cameras", "make_view",
]  # fmt: skip

BACKENDS = ("live", "pyvista")
BAKE_FPS = 60.0  # the timeline's clip: poses at the display rate (at least)
DRAG_SOLVE_TIME = 1 / 60  # seconds a solve may take during a drag: a frame; the drag's end is solved fully
SLIDER_REST = 0.3  # seconds a goal slider rests before its goal is solved fully (as a drag's end)
FINAL_RESTARTS = 32  # a solve that ends a move may restart elsewhere when the current pose cannot reach
REPLAY_FPS = 12.0  # iterations per second when a solve is replayed
CONTROLS_WIDTH = 330  # px: the column of controls beside a view
_LABELS = {"linear": "linear", "catmull_rom": "Catmull-Rom", "tcb": "TCB"}
_ANGLES = ("θ1 twist", "θ2 bend", "θ3 twist")
_CURVE_COLORS = ("#d55e00", "#0072b2", "#009e73")
_DPI = 90  # of the plots
_TIMELINE_PLOT = (3.6, 2.3)  # inches
_TIMELINE_AXES = (0.19, 0.83, 0.19, 0.89)  # left, right, bottom, top: the legend goes right of the axes


class FrozenArray(np.ndarray):
    """A read-only array held by a trait (a pose, goals): assign a new array to change it.

    ``a == b`` and ``a != b`` compare whole arrays (one bool), as traitlets needs to tell a change
    (``observe``) and to link traits (``ipywidgets.link``); indexing, slicing and arithmetic give
    plain (read-only) numpy arrays, which compare element by element.
    """

    def __new__(cls, values: ArrayLike) -> FrozenArray:
        frozen = np.array(values, dtype=float).view(cls)
        frozen.flags.writeable = False
        return frozen

    def __eq__(self, other: object) -> bool:  # type: ignore[override]
        return isinstance(other, np.ndarray) and bool(np.array_equal(np.asarray(self), np.asarray(other)))

    def __ne__(self, other: object) -> bool:  # type: ignore[override]
        return not self.__eq__(other)

    __hash__ = None  # type: ignore[assignment]

    def __getitem__(self, key: Any) -> Any:
        return np.asarray(self)[key]

    def __array_wrap__(self, out: np.ndarray, *args: Any) -> Any:
        return out.view(np.ndarray) if out.ndim else out[()]


class _Array(t.TraitType):
    """A trait holding a :class:`FrozenArray` of ``shape`` (``name`` in error messages)."""

    def __init__(self, shape: tuple, **kwargs: Any) -> None:
        super().__init__(default_value=None, allow_none=True, **kwargs)
        self.shape = shape

    def validate(self, obj: Any, value: Any) -> FrozenArray | None:
        if value is None:
            return None
        shape = tuple(getattr(obj, s) if isinstance(s, str) else s for s in self.shape)
        return FrozenArray(as_array(value, self.name, shape))


class RenderThread(Mailbox):
    """A thread that owns one Scene and draws the newest state posted to it.

    make_scene  called on the render thread to build the Scene (VTK draws only on the thread
                that made its OpenGL context)
    on_frame    called on the render thread as ``on_frame(picture, state)`` with each encoded
                picture (bytes) and the state it shows (the keyword arguments posted, which may
                carry ``solved``: the drag request the pose answers)
    on_error    called with a message when an update fails (the thread keeps running)
    """

    def __init__(
        self,
        make_scene: Callable[[], Any],
        on_frame: Callable[[bytes, dict[str, Any]], None],
        on_error: Callable[[str], None] | None = None,
        fmt: str = "jpeg",
    ) -> None:
        self.scene: Any = None
        self.frames = 0
        self._on_frame, self._fmt = on_frame, fmt

        def setup() -> None:
            self.scene = make_scene()
            self._draw({})

        def teardown() -> None:
            if self.scene is not None:
                self.scene.close()

        super().__init__(
            self._draw, merge=lambda old, new: {**old, **new}, setup=setup, teardown=teardown,
            on_error=on_error, name="kinlab-render",
        )  # fmt: skip

    def post(self, **state: Any) -> None:
        """Ask for a frame with ``state`` (keyword arguments of ``Scene.update``); never blocks.
        States posted while a frame is drawn are merged, newest value per key."""
        super().post(state)

    def _draw(self, state: dict[str, Any]) -> None:
        # "solved" (the drag request a pose answers) is for on_frame, not for the Scene
        self.scene.update(**{k: v for k, v in state.items() if k != "solved"})
        self._on_frame(self.scene.encode(self._fmt), state)
        self.frames += 1


class _PoseSliders:
    """Sliders linked in the kernel to angles of a view's pose: slider ``k`` sets angle
    ``slots[k] = (bone, axis)`` (degrees) of ``pose()`` and calls ``show(new_pose)``.

    pose  returns the (n, 3) pose the view shows now
    show  shows an (n, 3) pose (the view's ``update``)
    """

    def __init__(self, pose: Callable[[], np.ndarray], show: Callable[[np.ndarray], None]) -> None:
        self._pose, self._show = pose, show
        self._sliders: list[Any] = []
        self._handlers: list[Callable[[dict], None]] = []
        self._slots: list[tuple[int, int]] = []

    def link(self, sliders: Sequence[Any], slots: Sequence[tuple[int, int]]) -> None:
        """Drive angle ``slots[k]`` with ``sliders[k]`` (widgets with a ``value`` in degrees) from
        now on; the sliders linked before are let go if they are other ones."""
        if len(sliders) != len(slots):
            raise KinlabValueError(f"slots: expected one (bone, axis) per slider ({len(sliders)}), got {len(slots)}")
        n = len(self._pose())
        for b, axis in slots:
            if not (0 <= int(b) < n and 0 <= int(axis) < 3):
                raise KinlabValueError(f"slots: expected (bone in [0, {n}), axis in [0, 3)), got {(b, axis)}")
        self._slots = [(int(b), int(axis)) for b, axis in slots]
        if list(sliders) == self._sliders:
            return
        for slider, handler in zip(self._sliders, self._handlers, strict=True):
            slider.unobserve(handler, "value")
        self._sliders = list(sliders)
        self._handlers = [lambda ch, k=k: self._moved(k, ch["new"]) for k in range(len(sliders))]
        for slider, handler in zip(self._sliders, self._handlers, strict=True):
            slider.observe(handler, "value")

    def _moved(self, k: int, value: float) -> None:
        b, axis = self._slots[k]
        pose = np.array(self._pose(), float)
        if pose[b, axis] != value:
            pose[b, axis] = value
            self._show(pose)


class PictureView(W.Image):
    """The pyvista backend of the :class:`~kinlab.notebook.look.View` protocol: pictures of a
    :class:`~kinlab.notebook.viz.Scene`, redrawn on a render thread and sent as JPEGs.

    rig            the rig to draw (its skeleton is not modified)
    size           (width, height) pixels of the pictures (shown smaller where the cell is narrower)
    draggable      accepted for the protocol; pictures cannot be dragged (:attr:`draggable` stays
                   False), goals move with the widgets' sliders
    on_error       called with a message when a frame fails
    scene_options  the other options of :class:`~kinlab.notebook.viz.Scene`

    A baked clip plays on a thread of its own at the clip's rate (frames it cannot draw in time
    are skipped); sliders linked with :meth:`link_pose_sliders` and :meth:`link_clip` are linked
    in the kernel.  Pictures cannot be turned with the mouse; setting :attr:`orbit` turns them.
    """

    time = t.Float(0.0).tag(sync=True)
    playing = t.Bool(False).tag(sync=True)
    loop = t.Bool(True).tag(sync=True)
    solved = t.Int(0).tag(sync=True)
    drag = t.Dict().tag(sync=True)
    draggable = t.Bool(False).tag(sync=True)
    webgl = t.Bool(True).tag(sync=True)
    orbit = t.Dict().tag(sync=True)

    def __init__(
        self,
        rig: Rig,
        *,
        size: tuple[int, int] = (800, 600),
        draggable: bool = False,
        on_error: Callable[[str], None] | None = None,
        **scene_options: Any,
    ) -> None:
        super().__init__(format="jpeg", layout=W.Layout(border="1px solid #ddd", max_width="100%", height="auto"))
        self.add_class("kinlab-view")
        from .viz import Scene, import_pyvista

        import_pyvista()  # import it here, before the render thread needs it
        self.skel = rig.skeleton.copy()  # the pose shown (sliders linked in the kernel change one angle)
        self.baked: Clip | None = None  # the clip last baked
        self._showing_clip = False
        self._pose_sliders = _PoseSliders(lambda: self.skel.xzx, self.update)
        self._links: list[W.link] = []
        self._player: threading.Thread | None = None
        self._closed = False
        self.renderer = RenderThread(
            lambda: Scene(rig, size=size, cell_owned=False, **scene_options), self._show, on_error
        )
        self.observe(lambda _: self._show_clip(), "time")
        self.observe(lambda ch: ch["new"] and self._start_playing(), "playing")
        self.observe(lambda ch: self.renderer.post(orbit=dict(ch["new"])), "orbit")

    def _show(self, picture: bytes, state: dict[str, Any]) -> None:
        self.value = picture
        if state.get("solved") is not None:
            self.solved = int(state["solved"])

    def update(self, xzx: ArrayLike | None = None, **state: Any) -> None:
        """Pose the view and change what it shows (the arguments of ``Scene.update``, and
        ``solved``: the drag request this pose answers, :attr:`solved` once drawn)."""
        if xzx is not None:
            self.skel.xzx = as_array(xzx, "xzx", (self.skel.n_bones, 3))
            state["xzx"] = self.skel.xzx.copy()
            self._showing_clip = False
        if "T" in state:
            self._showing_clip = False
        self.renderer.post(**state)

    def bake(
        self,
        poses: ArrayLike | None = None,
        fps: float = 60.0,
        start: float = 0.0,
        captions: Sequence[str] | None = None,
        *,
        T: ArrayLike | None = None,
    ) -> None:
        """Show a clip of (F, n, 3) poses (degrees), or of (F, n, 4, 4) posed transforms ``T``, at
        ``fps`` from ``start`` seconds, at :attr:`time` (:func:`~kinlab.notebook.look.check_clip`;
        ``captions`` are the browser view's: the widgets show them beside pictures)."""
        self.baked = check_clip(self.skel, poses, T, fps, start, captions)
        self._showing_clip = True
        self._show_clip()

    def _show_clip(self) -> None:
        clip = self.baked
        if self._showing_clip and clip is not None:
            i = clip.frame_at(self.time)
            if clip.poses is None:
                self.renderer.post(T=clip.T[i])
            else:
                self.skel.xzx = clip.poses[i]
                self.renderer.post(xzx=self.skel.xzx.copy())

    def play(self, from_start: bool = True) -> None:
        """Play the baked clip (once, unless :attr:`loop`)."""
        if from_start and self.baked is not None:
            self.time = self.baked.start
        self._showing_clip = True
        self.playing = True

    def _start_playing(self) -> None:
        if self._player is None or not self._player.is_alive():
            self._player = threading.Thread(target=self._play, name="kinlab-play", daemon=True)
            self._player.start()

    def _play(self) -> None:
        clip = self.baked
        if clip is None:
            self.playing = False
            return
        fps, start = clip.fps, clip.start
        end = start + (clip.n_frames - 1) / fps
        time0 = start if self.time >= end - 1e-9 else self.time
        t0 = time.perf_counter()
        while self.playing and not self._closed:
            frame_start = time.perf_counter()
            now = time0 + frame_start - t0
            if now > end:
                if not self.loop or end <= start:
                    self.time, self.playing = end, False
                    break
                now = start + (now - start) % (end - start)
            self._showing_clip = True
            self.time = now
            self.renderer.wait()  # one frame at a time: the next shows the time it is drawn at
            time.sleep(max(0.0, 1 / fps - (time.perf_counter() - frame_start)))

    def link_clip(self, time: W.Widget, play: W.Widget) -> None:
        """Link ``time.value`` to :attr:`time` and ``play.value`` to :attr:`playing` (in the kernel)."""
        self._links += [W.link((time, "value"), (self, "time")), W.link((play, "value"), (self, "playing"))]

    def link_pose_sliders(self, sliders: Sequence[W.FloatSlider], slots: Sequence[tuple[int, int]]) -> None:
        """Slider ``k`` sets angle ``slots[k] = (bone, axis)`` of the shown pose (degrees) and the
        picture is redrawn; call again with other slots to drive other angles."""
        self._pose_sliders.link(sliders, slots)

    def wait(self, timeout: float = 10.0) -> bool:
        """Block until the newest state is drawn; False on timeout."""
        return self.renderer.wait(timeout)

    def close(self) -> None:
        if getattr(self, "_closed", False):
            return
        self._closed = True
        self.playing = False
        for link in getattr(self, "_links", ()):  # () when the constructor failed (no pyvista)
            link.unlink()
        renderer = getattr(self, "renderer", None)
        if renderer is not None:
            renderer.close()
        super().close()


def link_cameras(*views: View) -> list[W.Widget]:
    """Turn ``views`` together: orbiting, panning or zooming one turns the others the same way.
    Their :attr:`orbit` is linked in the browser (as :func:`ipywidgets.jslink`; a kernel-side link
    would echo stale cameras back during a drag), so it works in a page without a kernel too.  For
    views of the same size and framing, such as LBS beside DQS.  Returns the links (``unlink()``
    them to turn the views apart again)."""
    if len(views) < 2:
        raise KinlabValueError(f"views: expected at least two views to link, got {len(views)}")
    return [W.jslink((views[0], "orbit"), (other, "orbit")) for other in views[1:]]


def make_view(backend: str, rig: Rig, *, on_error: Callable[[str], None] | None = None, **options: Any) -> View:
    """A :class:`~kinlab.notebook.look.View` of ``rig`` drawn by ``backend`` ("live": the browser;
    "pyvista": pictures from the kernel, whose failures go to ``on_error``); ``options``: the
    views' constructor options (``size``, ``coloring``, ...)."""
    if backend not in BACKENDS:
        raise KinlabValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
    if backend == "pyvista":
        return PictureView(rig, on_error=on_error, **options)
    from .live import LiveView

    return LiveView(rig, **options)


class _Syncing:
    """A flag raised while a widget sets its own controls, so that their observers ignore it."""

    def __init__(self) -> None:
        self._depth = 0

    def __enter__(self) -> _Syncing:
        self._depth += 1
        return self

    def __exit__(self, *exc: object) -> None:
        self._depth -= 1

    def __bool__(self) -> bool:
        return self._depth > 0


@dataclass
class _Slot:
    """Where a view sits, what it was made with and what it was sent (replayed on a fallback)."""

    box: W.Box
    options: dict[str, Any]
    state: dict[str, Any] = field(default_factory=dict)  # every update so far, newest per key
    clip: tuple | None = None  # the arguments of the last bake


class _RigView(W.VBox):
    """Base of the widgets: a rig, 3D views (any :class:`~kinlab.notebook.look.View`), a status line.

    Each view sits in a slot of its own, so that a live view whose browser has no WebGL can be
    swapped for a picture view showing the same state.  Subclasses connect a view to their
    controls in :meth:`_attach`, which runs again for a replacement view.
    """

    def __init__(self, rig: Rig, backend: str) -> None:
        if not isinstance(rig, Rig):
            raise KinlabTypeError(f"rig: expected a kinlab.Rig, got {type(rig).__name__}")
        if backend not in BACKENDS:
            raise KinlabValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
        super().__init__(layout=W.Layout(width="100%", max_width="100%"))
        self.add_class("kinlab-widget")  # the browser tests find widgets and their drive sliders by class
        self.rig = rig
        self.backend = backend
        self.status = W.HTML("")
        self.views: list[View] = []
        self._slots: list[_Slot] = []
        self._syncing = _Syncing()
        own_by_cell(self)

    @property
    def view(self) -> View:
        """The widget's (first) 3D view."""
        return self.views[0]

    def _add_view(self, size: tuple[int, int], options: dict[str, Any]) -> View:
        """A 3D view in a slot (``self._slots``); its slot box is what the layout shows."""
        options = dict(options, size=(int(size[0]), int(size[1])))
        view = make_view(self.backend, self.rig, on_error=self._set_error, **options)
        box = W.Box([view], layout=W.Layout(max_width=f"{size[0] + 2}px", min_width="0", flex="1 1 auto"))
        self.views.append(view)
        self._slots.append(_Slot(box, options))
        self._attach(len(self.views) - 1, view)
        return view

    def _attach(self, index: int, view: View) -> None:
        """Connect view ``index`` to the widget (again for a replacement view)."""
        view.observe(lambda ch: ch["new"] or self._fall_back(index), "webgl")

    def _slot(self, index: int) -> W.Box:
        return self._slots[index].box

    def _fall_back(self, index: int) -> None:
        """The browser has no WebGL: show pictures instead, with the same state."""
        slot, old = self._slots[index], self.views[index]
        picture = make_view("pyvista", self.rig, on_error=self._set_error, **slot.options)
        if slot.clip is not None:
            picture.bake(*slot.clip)
        if slot.state:
            picture.update(**slot.state)
        self.views[index] = picture
        slot.box.children = (picture,)
        self._attach(index, picture)
        old.close()
        self.backend = "pyvista"

    def _update(self, index: int | None = None, *, send: bool = True, **state: Any) -> None:
        """Send ``state`` to view ``index`` (default: every view); ``send=False`` only records it
        (for what the view already shows by itself, such as sliders it links)."""
        for i in range(len(self.views)) if index is None else [index]:
            self._slots[i].state.update({k: v for k, v in state.items() if k != "solved"})
            if send:
                self.views[i].update(**state)

    def _bake(self, index: int, poses: np.ndarray, fps: float, start: float = 0.0, captions: Any = None) -> None:
        self._slots[index].clip = (poses, fps, start, captions)
        self.views[index].bake(poses, fps, start, captions)

    def _set_error(self, message: str) -> None:
        self.status.value = f"<span class='kinlab-error' style='color:#b00'>{message}</span>"

    def wait(self, timeout: float = 10.0) -> bool:
        """Block until every view shows the newest state (for scripts and tests)."""
        return all(view.wait(timeout) for view in self.views)

    def close(self) -> None:
        for view in getattr(self, "views", ()):  # () when the constructor refused its arguments
            view.close()
        super().close()


def _beside(view: W.Widget, *controls: W.Widget) -> W.Box:
    """The view with a column of controls to its right; the column goes below when the cell is narrow."""
    column = W.VBox(list(controls), layout=W.Layout(width=f"{CONTROLS_WIDTH}px", max_width="100%"))
    return W.Box(
        [view, column], layout=W.Layout(display="flex", flex_flow="row wrap", align_items="flex-start", width="100%")
    )


def _row(*children: W.Widget) -> W.Box:
    """A row of controls that wraps when the column is narrow."""
    return W.Box(list(children), layout=W.Layout(display="flex", flex_flow="row wrap", align_items="center"))


def _slider(label: str, **kwargs: Any) -> W.FloatSlider:
    kwargs.setdefault("layout", W.Layout(width=f"{CONTROLS_WIDTH - 10}px", max_width="100%"))
    return W.FloatSlider(description=label, continuous_update=True, style={"description_width": "70px"}, **kwargs)


class _AngleRow(W.VBox):
    """One Euler angle of a bone: a slider within the joint limits, or, where the limits fix the
    angle, its value and "fixed by the joint limits" in place of a slider parked at one end."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.slider = _slider(label, min=-180, max=180, step=1, readout_format=".0f")
        self.fixed = W.HTML("", layout=W.Layout(display="none", height="28px", margin="2px 0 2px 8px"))
        super().__init__([self.slider, self.fixed])

    def limit(self, lo: float, hi: float, value: float) -> None:
        """Set the slider's range to a joint limit (clipped to ±180 degrees) and its value inside it."""
        lo, hi = max(float(lo), -180.0), min(float(hi), 180.0)
        slider = self.slider
        with slider.hold_sync():  # one message to the browser, not five
            slider.min, slider.max = -180.0, 180.0  # widen first so that min <= max holds at every step
            slider.value = float(np.clip(value, lo, hi))
            slider.min, slider.max = lo, hi if hi > lo else lo + 1e-9
        locked = bool(hi <= lo)
        slider.layout.display = "none" if locked else "flex"
        self.fixed.layout.display = "block" if locked else "none"
        self.fixed.value = f"{self.label} = {lo:.0f}° <i style='color:#666'>fixed by the joint limits</i>"

    @property
    def locked(self) -> bool:
        return self.slider.layout.display == "none"


def _drive(rows: Sequence[_AngleRow]) -> None:
    """Mark the first free slider as the one the browser tests press keys on."""
    drive = next((r for r in rows if not r.locked), rows[0])
    for r in rows:
        (r.slider.add_class if r is drive else r.slider.remove_class)("kinlab-drive")


def _picker(description: str, options: list, value: Any) -> W.Dropdown:
    return W.Dropdown(
        description=description, options=options, value=value, style={"description_width": "70px"},
        layout=W.Layout(width=f"{CONTROLS_WIDTH - 10}px", max_width="100%"),
    )  # fmt: skip


def _toggles(options: list, value: Any, description: str = "") -> W.ToggleButtons:
    buttons = W.ToggleButtons(options=options, value=value, description=description)
    buttons.style.button_width = "auto"  # the labels whole ("Catmull-Rom", "gradient descent")
    buttons.style.description_width = "70px" if description else "0px"
    return buttons


def _check_bone(skeleton: Any, bone: int, allowed: Sequence[int] | None = None) -> int:
    if isinstance(bone, bool) or not isinstance(bone, (int, np.integer)):
        raise KinlabTypeError(f"bone: expected a bone index (int), got {type(bone).__name__}")
    ok = range(skeleton.n_bones) if allowed is None else allowed
    if int(bone) not in ok:
        raise KinlabValueError(f"bone: expected one of {list(ok)}, got {bone}")
    return int(bone)


class PoseWidget(_RigView):
    """Pose a rig by hand: a bone picker, its three Euler angles (degrees, within the joint
    limits; angles the limits fix are shown as fixed), reset, LBS/DQS, and a 3D view of skeleton
    and skinned mesh, with the controls beside it.

    size     (width, height) of the view in pixels (at most; it scales to the cell's width)
    backend  "live" (draws in the browser) or "pyvista" (pictures from the kernel)

    Traits: ``pose`` (n, 3) degrees, assign a new array to change it (clamped to the joint
    limits); ``bone`` the bone the sliders show; ``method`` "lbs" or "dqs".
    """

    pose = _Array(("_n_bones", 3))
    bone = t.Any(0).tag(sync=True)  # validated below: a KinlabError, not a TraitError
    method = t.Any("lbs").tag(sync=True)

    def __init__(
        self, rig: Rig, *, size: tuple[int, int] = (480, 400), backend: str = "live", **scene_options: Any
    ) -> None:
        super().__init__(rig, backend)
        skel = rig.skeleton
        self._from_sliders = False
        self.pose = skel.xzx.copy()
        free = skel.xzx_max > skel.xzx_min  # (n, 3) angles that may move
        self.bone = int(np.flatnonzero(free.any(axis=1))[0]) if free.any() else 0
        self.method = scene_options.get("method", "lbs")
        self.bone_picker = _picker("bone", [(nm, i) for i, nm in enumerate(skel.names)], self.bone)
        self.angle_rows = [_AngleRow(label) for label in _ANGLES]
        self.sliders = [row.slider for row in self.angle_rows]
        self.method_picker = _toggles([("LBS", "lbs"), ("DQS", "dqs")], self.method)
        self.reset = W.Button(description="reset pose", icon="undo")
        self._links = [W.link((self, "bone"), (self.bone_picker, "value")),
                       W.link((self, "method"), (self.method_picker, "value"))]  # fmt: skip
        self._add_view(size, dict(scene_options, method=self.method))
        for k, s in enumerate(self.sliders):
            s.observe(lambda ch, k=k: self._on_angle(k, ch["new"]), "value")
        self.observe(lambda _: self._show_bone(), "bone")
        self.observe(lambda ch: self._update(method=ch["new"]), "method")
        self.observe(self._on_pose, "pose")
        self.reset.on_click(lambda _: self.set_pose(np.zeros_like(self.pose)))
        self._show_bone()
        self.children = [
            _beside(self._slot(0), self.bone_picker, *self.angle_rows, _row(self.method_picker, self.reset)),
            self.status,
        ]

    def _attach(self, index: int, view: View) -> None:
        super()._attach(index, view)
        view.link_pose_sliders(self.sliders, [(self.bone, k) for k in range(3)])

    @property
    def _n_bones(self) -> int:
        return self.rig.skeleton.n_bones

    @t.validate("pose")
    def _valid_pose(self, proposal: dict) -> FrozenArray:
        return FrozenArray(self.rig.skeleton.clamp(proposal["value"]))

    @t.validate("bone")
    def _valid_bone(self, proposal: dict) -> int:
        return _check_bone(self.rig.skeleton, proposal["value"])

    @t.validate("method")
    def _valid_method(self, proposal: dict) -> str:
        if proposal["value"] not in SKINNING_METHODS:
            raise KinlabValueError(f"method: expected one of {SKINNING_METHODS}, got {proposal['value']!r}")
        return proposal["value"]

    def set_pose(self, xzx: ArrayLike) -> None:
        """Show pose ``xzx`` ((n, 3) degrees, clamped to the joint limits); the same as assigning ``pose``."""
        self.pose = xzx

    def _on_pose(self, change: dict) -> None:
        pose = change["new"].copy()
        if self._from_sliders:  # the view follows its linked sliders by itself
            self._update(xzx=pose, send=False)
            return
        self._show_bone()
        self._update(xzx=pose)

    def _show_bone(self) -> None:
        b, skel = self.bone, self.rig.skeleton
        for view in self.views:
            view.link_pose_sliders(self.sliders, [(b, k) for k in range(3)])
        with self._syncing:
            for k, row in enumerate(self.angle_rows):
                row.limit(skel.xzx_min[b, k], skel.xzx_max[b, k], self.pose[b, k])
        _drive(self.angle_rows)

    def _on_angle(self, k: int, value: float) -> None:
        if self._syncing or value == self.pose[self.bone, k]:
            return
        pose = self.pose.copy()
        pose[self.bone, k] = value
        self._from_sliders = True
        try:
            self.pose = pose
        finally:
            self._from_sliders = False


def _figure_png(
    draw: Callable[[Any], None],
    size: tuple[float, float] = (3.6, 2.3),
    margins: tuple[float, float, float, float] = (0.2, 0.96, 0.2, 0.9),
) -> bytes:
    """A matplotlib figure drawn by ``draw(ax)`` as PNG bytes (Agg, no pyplot: thread-safe).

    size     inches at 90 dpi;  margins: the axes' (left, right, bottom, top) in figure fractions
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=_DPI)
    FigureCanvasAgg(fig)
    left, right, bottom, top = margins
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top)  # fixed: layout engines cost ~10x
    draw(fig.add_subplot())
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _plot_image() -> W.Image:
    """An image for a plot, hidden until it has one (an empty image shows a broken-image icon)."""
    return W.Image(format="png", layout=W.Layout(max_width="100%", height="auto", display="none"))


def _show_plot(image: W.Image, png: bytes) -> None:
    image.value = png
    image.layout.display = "block"


class TimelineWidget(_RigView):
    """Play and edit a rig's keyframed animation.

    Play/pause and a time scrubber; interpolation (linear, Catmull-Rom, TCB with tension,
    continuity, bias); a plot of the chosen bone's three angles over time with its keys and a
    playhead; and key editing for that bone: set a key at the current time from the angle sliders,
    move the chosen key to the current time, or delete it.  ``animation`` is the edited
    :class:`Animation`.

    fps   the time slider's step.  The clip is baked once (poses at 60 frames/s or ``fps`` if
          higher, again after each edit) and the view plays and scrubs it (the live view in the
          browser, without the kernel).
    size  (width, height) of the view in pixels (at most); the controls sit beside it

    Traits: ``time`` (seconds), ``playing``, ``bone`` (the bone whose keys are edited).
    """

    time = t.Float(0.0).tag(sync=True)
    playing = t.Bool(False).tag(sync=True)
    bone = t.Any(0).tag(sync=True)  # validated below: a KinlabError, not a TraitError

    def __init__(
        self,
        rig: Rig,
        *,
        fps: float = 24.0,
        size: tuple[int, int] = (460, 360),
        backend: str = "live",
        **scene_options: Any,
    ) -> None:
        super().__init__(rig, backend)
        self.animation: Animation = rig.animation.copy()
        self.fps = fps
        self._make_playback()
        self._make_curve_controls()
        self._make_key_editor()
        self._add_view(size, dict(scene_options, paths=scene_options.get("paths", rig.ik_bones)))
        self._wire()
        self._on_bone()
        self._on_curve()
        self.children = [
            _beside(self._slot(0), self._plot_box, _row(self.play, self.interpolation), self._tcb_box,
                    _row(self.bone_picker), _row(self.key, self.delete_key), *self.angle_rows,
                    _row(self.set_key, self.move_key)),
            self.time_slider,
            self.status,
        ]  # fmt: skip

    def _make_playback(self) -> None:
        """The time slider (under the view and its controls, as wide as the cell allows) and play/pause."""
        anim = self.animation
        end = max(anim.end, anim.start + 1.0)
        self.time_slider = W.FloatSlider(
            description="t (s)", min=anim.start, max=end, step=1 / self.fps, value=anim.start, readout_format=".2f",
            continuous_update=True, layout=W.Layout(width="100%", max_width="800px"),
        )  # fmt: skip
        self.time_slider.add_class("kinlab-drive")
        self.time = anim.start
        self.play = W.ToggleButton(description="play", icon="play", value=False, layout=W.Layout(width="90px"))
        self.play.add_class("kinlab-play")

    def _make_curve_controls(self) -> None:
        anim = self.animation
        self.interpolation = _toggles([(_LABELS[k], k) for k in INTERPOLATIONS], anim.interpolation)
        self.tcb = [
            _slider(nm, min=-1, max=1, step=0.05, value=v)
            for nm, v in (("tension", anim.tension), ("continuity", anim.continuity), ("bias", anim.bias))
        ]
        for s in self.tcb:
            s.continuous_update = False
        self._tcb_box = W.VBox(self.tcb)

    def _make_key_editor(self) -> None:
        skel = self.rig.skeleton
        animated = self.animation.bones or list(range(skel.n_bones))
        self.bone = animated[0]
        self.bone_picker = _picker("bone", [(skel.names[b], b) for b in range(skel.n_bones)], self.bone)
        self.key = W.Dropdown(description="key at", style={"description_width": "70px"}, layout=W.Layout(width="200px"))
        self.angle_rows = [_AngleRow(label) for label in ("θ1", "θ2", "θ3")]
        self.angles = [row.slider for row in self.angle_rows]
        self.set_key = W.Button(description="set key at t", icon="plus", layout=W.Layout(width="auto"))
        self.move_key = W.Button(description="move key to t", icon="arrows-h", layout=W.Layout(width="auto"))
        self.delete_key = W.Button(description="delete", icon="trash", layout=W.Layout(width="auto"))
        self.plot = _plot_image()
        self.playhead = W.HTML(layout=W.Layout(height="0px", margin="0", overflow="visible"))
        width = f"{_TIMELINE_PLOT[0] * _DPI:.0f}px"
        self.plot.layout.width = "100%"
        self._plot_box = W.VBox([self.plot, self.playhead], layout=W.Layout(width=width, max_width="100%"))

    def _wire(self) -> None:
        self._links = [W.link((self, "time"), (self.time_slider, "value")),
                       W.link((self, "playing"), (self.play, "value")),
                       W.link((self, "bone"), (self.bone_picker, "value"))]  # fmt: skip
        self.observe(lambda _: self._on_time(), "time")
        self.observe(lambda ch: self._show_playing(ch["new"]), "playing")
        self.observe(lambda _: self._on_bone(), "bone")
        self.interpolation.observe(lambda _: self._on_curve(), "value")
        for s in self.tcb:
            s.observe(lambda _: self._on_curve(), "value")
        self.key.observe(self._on_key, "value")
        self.set_key.on_click(lambda _: self._edit("set"))
        self.move_key.on_click(lambda _: self._edit("move"))
        self.delete_key.on_click(lambda _: self._edit("delete"))

    def _attach(self, index: int, view: View) -> None:
        super()._attach(index, view)
        view.link_clip(self.time_slider, self.play)

    @t.validate("bone")
    def _valid_bone(self, proposal: dict) -> int:
        return _check_bone(self.rig.skeleton, proposal["value"])

    def _show_playing(self, playing: bool) -> None:
        self.play.description, self.play.icon = ("pause", "pause") if playing else ("play", "play")
        if not playing:
            self._show_angles()  # where playback stopped (they stay put while it plays)

    def _on_curve(self) -> None:
        t_, c, b = (s.value for s in self.tcb)
        self._tcb_box.layout.display = "flex" if self.interpolation.value == "tcb" else "none"
        self.animation = self.animation.copy(interpolation=self.interpolation.value, tension=t_, continuity=c, bias=b)
        self._changed()

    def _on_bone(self) -> None:
        self._refresh_keys()
        self._show_angles()
        self._draw_plot()

    def _refresh_keys(self, select: float | None = None) -> None:
        keys = self.animation.keys(self.bone)
        near = self.time if select is None else select
        with self._syncing:  # listing keys must not move the time cursor
            self.key.options = [(f"{t_:g} s", t_) for t_, _ in keys]
            self.key.value = min((t_ for t_, _ in keys), key=lambda t_: abs(t_ - near)) if keys else None

    def _on_key(self, change: dict) -> None:
        """Choosing a key moves the time cursor to it."""
        if not self._syncing and change["new"] is not None:
            self.time = float(np.clip(change["new"], self.time_slider.min, self.time_slider.max))

    def _show_angles(self) -> None:
        b, skel = self.bone, self.rig.skeleton
        value = self.animation.sample(self.time)[b]
        for k, row in enumerate(self.angle_rows):
            row.limit(skel.xzx_min[b, k], skel.xzx_max[b, k], value[k])

    def _on_time(self) -> None:
        # while the browser plays, the kernel hears of the time a few times a second: the playhead
        # follows; the three angle sliders (a relayout of each in the page) wait for the pause
        if not self.playing:
            self._show_angles()
        self._show_playhead()

    def _edit(self, action: str) -> None:
        b, t_ = self.bone, float(self.time)
        try:
            if action == "set":
                self.animation.set_key(b, t_, [s.value for s in self.angles])
            elif self.key.value is not None:
                old = self.key.value
                value = dict((k, v) for k, v in self.animation.keys(b))[old]
                self.animation.remove_key(b, old)
                if action == "move":
                    self.animation.set_key(b, t_, value)
        except KinlabError as exc:
            self._set_error(str(exc))
            return
        self._refresh_keys(select=t_)
        self._changed()

    def _changed(self) -> None:
        self._draw_plot()
        fps = max(self.fps, BAKE_FPS)
        start = self.time_slider.min
        n = round((self.time_slider.max - start) * fps) + 1
        self._update(animation=self.animation)
        for i in range(len(self.views)):
            self._bake(i, self.animation.sample(start + np.arange(n) / fps), fps, start)

    def _draw_plot(self) -> None:
        """Draw the chosen bone's three angles over the clip, with its keys (after each edit)."""
        anim, b = self.animation, self.bone
        t_ = np.linspace(self.time_slider.min, self.time_slider.max, 200)
        values, keys = anim.sample(t_)[:, b], anim.keys(b)

        def draw(ax: Any) -> None:
            for k, color in enumerate(_CURVE_COLORS):
                ax.plot(t_, values[:, k], color=color, label=f"θ{k + 1}")
                if keys:
                    ax.plot([kt for kt, _ in keys], [v[k] for _, v in keys], "o", color=color, ms=4)
            ax.set_xlim(t_[0], t_[-1])  # exactly: the playhead is placed by this range
            ax.set_xlabel("t (s)", labelpad=1)
            ax.set_ylabel("degrees", labelpad=2)
            ax.set_title(f"{self.rig.skeleton.names[b]}: {_LABELS[anim.interpolation]}", fontsize=9)
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)  # beside the curves
            ax.tick_params(labelsize=8)
            ax.grid(alpha=0.3)

        _show_plot(self.plot, _figure_png(draw, size=_TIMELINE_PLOT, margins=_TIMELINE_AXES))
        self._show_playhead()

    def _show_playhead(self) -> None:
        """A line over the plot at the current time: a few bytes of HTML, not a new picture, so
        that it can follow playback."""
        left, right, bottom, top = _TIMELINE_AXES
        height = _TIMELINE_PLOT[1] * _DPI
        lo, hi = self.time_slider.min, self.time_slider.max
        x = 100 * (left + (right - left) * (self.time - lo) / (hi - lo))
        self.playhead.value = (
            f"<div style='position:relative;height:0;pointer-events:none'><div class='kinlab-playhead' "
            f"style='position:absolute;left:{x:.2f}%;top:{-top * height:.1f}px;height:{(top - bottom) * height:.1f}px;"
            f"border-left:2px solid #333'></div></div>"
        )


def warm_up_solver(skel: Skeleton, bones: Sequence[int]) -> None:
    """A throwaway warm solve (as a drag's steps are): the first solve loads the compiled kernels
    (~0.5 s, with numba), which would otherwise lag a student's first drag.  IKWidget runs it on
    its solver thread as it is made."""
    goals = tips(skel, bones) + 0.01 * float(skel.length.sum())
    solve_ik(skel, goals, bones, a0=skel.xzx, max_iters=3, restarts=0)


class IKWidget(_RigView):
    """Drag goals and watch IK pose the rig.

    One goal per end effector (bones ``bones``, default ``rig.ik_bones``), dragged with the mouse
    in the live view (in the plane facing the camera) or moved with x/y/z sliders; the rig is
    re-solved from its current pose as the goal moves (each step within a frame's time), and
    fully once it rests (the drag's end, a slider still for ``SLIDER_REST`` s); only the newest
    goal is solved (moves that arrive during a solve replace each other).  The solver is
    :func:`solve_ik` (fast enough to follow a drag) or the textbook projected gradient descent
    (``iterations`` steps at most).  "replay" shows the last move's iterations one by one (its
    steps' and the full solve's); the plot shows their energy per iteration (each step's against
    the goals of its time), and the status line why the full solve stopped
    (:attr:`IKResult.reason`).

    Traits: ``goals`` (k, 3), assign a new array to move them (solved at once); ``result`` the
    newest solve's :class:`~kinlab.IKResult` (None before the first).
    """

    goals = _Array(("_n_goals", 3))
    result = t.Instance(IKResult, allow_none=True)

    def __init__(
        self,
        rig: Rig,
        bones: Any = None,
        *,
        size: tuple[int, int] = (480, 400),
        backend: str = "live",
        **scene_options: Any,
    ) -> None:
        super().__init__(rig, backend)
        skel = rig.skeleton
        self.bones = [int(b) for b in (rig.ik_bones if bones is None else bones)]
        if not self.bones:
            raise KinlabValueError("bones: expected at least one end-effector bone (the rig has no ik_bones)")
        self.pose = skel.xzx.copy()
        self._lock = threading.RLock()  # goals are changed by comm threads, read by the solver thread
        self._moving = False  # goals are being set by a slider or a drag (which solve them themselves)
        self._history: list[tuple[np.ndarray, float]] = []  # (pose, energy) of the last move's iterations
        self._moving_history: list[tuple[np.ndarray, float]] = []  # those of the move going on
        self._rest: threading.Timer | None = None  # the full solve due when a goal slider rests
        self._captions: list[str] = []
        start = tips(skel, self.bones)  # (k, 3) the goals start at the current tips: nothing to solve
        warm_up = lambda: warm_up_solver(skel, self.bones)  # on the solver thread: not at the first drag
        self._solves = Mailbox(self._solve_request, setup=warm_up, on_error=self._set_error, name="kinlab-ik")
        self.goals = start
        self._make_controls()
        self._add_view(size, dict(scene_options, effectors=self.bones, goals=self.goals, draggable=True))
        self.observe(self._on_goals, "goals")
        self.goal.observe(lambda _: self._show_goal(), "value")
        for i, sl in enumerate(self.xyz):
            sl.observe(lambda ch, i=i: self._on_slider(i, ch["new"]), "value")
        self.replay.on_click(lambda _: self._replay())
        self._show_goal()
        hint = "<i>drag a red goal in the view, or move it with the sliders</i>"
        self.hint = W.HTML(hint if self.view.draggable else "<i>move a goal with the sliders</i>")
        self.children = [
            _beside(self._slot(0), self.hint, self.goal, *self.xyz, self.solver, _row(self.iterations, self.replay),
                    self.counter, self.plot),
            self.status,
        ]  # fmt: skip

    def _make_controls(self) -> None:
        skel = self.rig.skeleton
        reach = float(skel.length.sum())
        center = self.goals.mean(axis=0)
        self.goal = _picker("goal", [(skel.names[b], k) for k, b in enumerate(self.bones)], 0)
        self.xyz = [
            _slider(c, min=round(lo - reach, 2), max=round(lo + reach, 2), step=0.01, readout_format=".2f")
            for c, lo in zip("xyz", center, strict=True)
        ]
        self.xyz[0].add_class("kinlab-drive")
        self.solver = _toggles([("solve_ik", "solve_ik"), ("gradient descent", "pgd")], "solve_ik", "solver")
        self.iterations = W.BoundedIntText(
            description="iterations", min=1, max=10000, value=50, style={"description_width": "70px"},
            layout=W.Layout(width="160px"),
        )  # fmt: skip
        self.replay = W.Button(description="replay", icon="play", layout=W.Layout(width="auto"), disabled=True)
        self.counter = W.HTML("<i style='color:#666'>not solved yet: move a goal</i>")
        self.plot = _plot_image()

    def _attach(self, index: int, view: View) -> None:
        super()._attach(index, view)
        view.observe(lambda ch: self._on_drag(ch["new"]), "drag")
        view.observe(lambda _: self._show_caption(), "time")

    @property
    def _n_goals(self) -> int:
        return len(self.bones)

    def _set_goals(self, goals: np.ndarray, seq: int | None, final: bool) -> None:
        """Goals moved by a slider or a drag (request ``seq``; ``final``: the drag's end): solved
        even when they did not change (a drag's end is solved fully)."""
        with self._lock:
            self._moving = True
            try:
                self.goals = goals
            finally:
                self._moving = False
            self._solves.post((np.array(self.goals), seq, final))
        if final:
            self._show_goal()

    def _on_goals(self, change: dict) -> None:
        if not self._moving:  # assigned from Python
            self._solves.post((np.array(change["new"]), None, True))
            self._show_goal()

    def _show_goal(self) -> None:
        with self._syncing:
            for i, sl in enumerate(self.xyz):
                sl.value = float(np.clip(self.goals[self.goal.value, i], sl.min, sl.max))

    def _on_slider(self, i: int, value: float) -> None:
        # a slider moves as a drag does: each value solved within a frame's time, and the goal
        # solved fully (restarts, the counter, the plot) once the slider has rested SLIDER_REST s
        if self._syncing:
            return
        with self._lock:
            goals = self.goals.copy()
            goals[self.goal.value, i] = value
            self._set_goals(goals, None, False)
            if self._rest is not None:
                self._rest.cancel()
            self._rest = threading.Timer(SLIDER_REST, self._rested)
            self._rest.daemon = True
            self._rest.start()

    def _rested(self) -> None:
        with self._lock:
            self._solves.post((np.array(self.goals), None, True))

    def _on_drag(self, drag: dict) -> None:
        """A drag from the browser: {"goal": k, "position": [x, y, z], "seq": s, "done": bool}."""
        k = int(drag.get("goal", -1))
        if not 0 <= k < len(self.bones):
            return
        done = bool(drag.get("done"))
        if done:  # the sliders show where the drag ended
            with self._syncing:
                self.goal.value = k
        with self._lock:
            goals = self.goals.copy()
            goals[k] = np.asarray(drag["position"], float)
            self._set_goals(goals, int(drag.get("seq", 0)), done)

    def _solve_request(self, request: tuple[np.ndarray, int | None, bool]) -> None:
        goals, seq, final = request
        # during a drag: a frame's time from the current pose (the best pose so far if it runs
        # out), and no counter or plot (each one more message, the plot more than a solve).  The
        # pose goes out first: a message queued behind another on the server's websocket waits
        # for the browser's acknowledgement of that one (Nagle's algorithm, ~40 ms)
        pose = self.solve(goals, max_time=None if final else DRAG_SOLVE_TIME, report=False)
        self._update(xzx=pose, goals=goals, solved=seq)
        if final:
            self._report()
            self._draw_plot()

    def wait(self, timeout: float = 10.0) -> bool:
        """Block until the newest goal is solved (fully, once a moved slider has rested) and every
        view shows it."""
        rest = self._rest
        if rest is not None:
            rest.join(timeout)
            if rest.is_alive():
                return False
        return self._solves.wait(timeout) and super().wait(timeout)

    def solve(self, goals: np.ndarray, max_time: float | None = None, report: bool = True) -> np.ndarray:
        """Solve for ``goals`` ((k, 3)) from the current pose with the chosen solver; returns the
        pose and sets :attr:`result`.

        max_time  seconds :func:`solve_ik` may take (the best pose so far when it runs out); a timed
                  solve (a drag's frame) does not restart, an untimed one restarts where the current
                  pose stops short of the goals
        report    show why it stopped, the iteration count and the final energy under the controls
        """
        skel, start = self.rig.skeleton, self.pose.copy()
        history = [(start, np.nan)]
        if self.solver.value == "pgd":
            f, grad_f, proj = end_effectors_objective_and_gradient(skel, self.bones, goals.ravel())
            history[0] = (start, f(start.ravel()))
            a = projected_gradient_descent(
                f, grad_f, proj, self.iterations.value, start.ravel(),
                callback=lambda it, z, e: history.append((z.reshape(-1, 3).copy(), e)),
            )  # fmt: skip
            result = self._textbook_result(a.reshape(-1, 3), goals, history)
        else:
            # warm from the current pose; during a drag no restarts (the pose would jump), at its end
            # restarts where the warm start stops short (a stretched arm is a singular start)
            result = solve_ik(
                skel, goals, self.bones, a0=start, max_iters=self.iterations.value, max_time=max_time,
                restarts=0 if max_time is not None else FINAL_RESTARTS,
                callback=lambda it, a, e: history.append((np.array(a).reshape(-1, 3), e)),
            )  # fmt: skip
        # a move (a drag, a slide) is solved in steps: its iterations are kept until it is reported
        self._moving_history += history[1:] if self._moving_history else history
        self.pose = result.angles
        self.result = result
        if report:
            self._report()
        return result.angles

    def _report(self) -> None:
        """The last solve under the controls: why it stopped, how far it went; replay (and the
        plot) then show every iteration since the goals last rested."""
        self._history, self._moving_history = self._moving_history, []
        self.counter.value = self._summary(self.result)
        self.replay.disabled = len(self._history) < 2

    def _textbook_result(self, pose: np.ndarray, goals: np.ndarray, history: list) -> IKResult:
        """The textbook descent's answer as an :class:`IKResult` (it stops when no step lowers E)."""
        reached = tips(self.rig.skeleton.at(pose), self.bones)
        residual = np.linalg.norm(reached - goals, axis=1)
        iterations = len(history) - 1
        skel = self.rig.skeleton
        if residual.max() <= 1e-6:
            reason = "reached"
        elif iterations >= self.iterations.value:
            reason = "max_iters"
        elif np.any((pose <= skel.xzx_min) | (pose >= skel.xzx_max)):  # stopped against a limit, as solve_ik says
            reason = "at the joint limits"
        else:
            reason = "out of reach: closest point"
        return IKResult(
            angles=pose, tips=reached, residual=residual, orientation_error=None, energy=float(history[-1][1]),
            iterations=iterations, converged=reason != "max_iters", reason=reason,
        )  # fmt: skip

    @staticmethod
    def _summary(result: IKResult) -> str:
        """The status line of a solve: why it stopped, in the solver's words, then how far it went."""
        count = "1 iteration" if result.iterations == 1 else f"{result.iterations} iterations"
        return f"<b>{result.reason}</b> after {count}, E = {result.energy:.3g}"

    def _replay(self) -> None:
        """Show the last solve's iterations one after another."""
        history = list(self._history)
        if len(history) < 2:
            return
        poses = np.array([pose for pose, _ in history])
        last = len(history) - 1
        self._captions = [f"iteration {k}/{last}, E = {e:.3g}" for k, (_, e) in enumerate(history)]
        for i, view in enumerate(self.views):
            view.loop = False
            self._bake(i, poses, REPLAY_FPS, 0.0, self._captions)
            view.play()

    def _show_caption(self) -> None:
        """While a replay plays, the counter says which iteration is shown."""
        view = self.view
        clip = view.baked
        if self._captions and clip is not None and clip.captions == tuple(self._captions):
            self.counter.value = self._captions[clip.frame_at(view.time)]

    def _draw_plot(self) -> None:
        energy = np.array([e for _, e in self._history[1:]], float)
        if not energy.size:
            return

        def draw(ax: Any) -> None:
            from matplotlib.ticker import MaxNLocator

            # log10 on a linear axis: log-axis tick labels (mathtext) are ~3x slower
            ax.plot(np.arange(1, energy.size + 1), np.log10(np.maximum(energy, 1e-16)), ".-")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.set_xlabel("iteration", labelpad=1)
            ax.set_ylabel("log₁₀ E", labelpad=2)
            ax.tick_params(labelsize=8)
            ax.grid(alpha=0.3)

        _show_plot(self.plot, _figure_png(draw, size=(3.6, 2.0), margins=(0.2, 0.96, 0.22, 0.95)))

    def close(self) -> None:
        # also for a widget whose constructor refused its arguments (ipywidgets closes it when deleted)
        rest, solves = getattr(self, "_rest", None), getattr(self, "_solves", None)
        if rest is not None:
            rest.cancel()
        if solves is not None:
            solves.close()
        super().close()


class WeightsWidget(_RigView):
    """Look at skinning weights.

    Three views side by side: the chosen bone's weights as a heat map, from the rig's own weights
    or computed by :func:`~kinlab.weights.automatic_weights` (bone heat or envelope); then LBS and
    DQS with the chosen bone twisted by ``twist`` degrees (θ1), to show LBS's candy-wrapper
    collapse that DQS avoids.  The three views turn together (:func:`link_cameras`).

    size  (width, height) in pixels of the row of three views (at most)

    Traits: ``bone`` (a bone with weights), ``method`` "file" (the rig's weights), "heat" or
    "envelope" (:func:`~kinlab.weights.automatic_weights`).
    """

    bone = t.Any(0).tag(sync=True)  # validated below: a KinlabError, not a TraitError
    method = t.Any("file").tag(sync=True)

    def __init__(
        self, rig: Rig, *, size: tuple[int, int] = (840, 300), backend: str = "live", **scene_options: Any
    ) -> None:
        if isinstance(rig, Rig) and rig.weights is None:
            raise WeightsError(f"rig {rig.name!r} has no skinning weights to show")
        super().__init__(rig, backend)
        skel = rig.skeleton
        self._weighted = [b for b in range(skel.n_bones) if skel.weight_index[b] >= 0]
        self.bone = self._weighted[len(self._weighted) // 2]
        self.twist = _slider("twist", min=-180, max=180, step=5, value=0, readout_format=".0f")
        self.twist.add_class("kinlab-drive")
        third = (max(int(size[0]) // 3 - 8, 120), int(size[1]))
        self._add_view(third, dict(scene_options, coloring="heat", skeleton=True, bone=self.bone))
        self.lbs_view = self._add_view(third, dict(scene_options, method="lbs", coloring="weights"))
        self.dqs_view = self._add_view(third, dict(scene_options, method="dqs", coloring="weights"))
        self._camera_links = link_cameras(*self.views)  # turn one, the three turn: compare them from any side
        self.bone_picker = _picker("bone", [(skel.names[b], b) for b in self._weighted], self.bone)
        self.method_picker = _toggles(
            [("file", "file"), ("bone heat", "heat"), ("envelope", "envelope")], "file", "weights"
        )
        self._weights = {"file": rig.weights}
        self._links = [W.link((self, "bone"), (self.bone_picker, "value")),
                       W.link((self, "method"), (self.method_picker, "value"))]  # fmt: skip
        self.observe(lambda _: self._on_bone(), "bone")
        self.observe(lambda _: self._on_method(), "method")
        # the views follow the linked slider by themselves; the slots record the pose for a fallback
        self.twist.observe(lambda _: self._update(xzx=self.pose(), send=False), "value")
        self._on_bone()
        captioned = [
            W.VBox([W.HTML(f"<b>{text}</b>"), self._slot(i)], layout=W.Layout(flex="1 1 0", min_width="0"))
            for i, text in ((0, "weights of the bone"), (1, "linear blend (LBS)"), (2, "dual quaternion (DQS)"))
        ]
        self.children = [
            W.Box(captioned, layout=W.Layout(display="flex", flex_flow="row", width="100%", max_width=f"{size[0]}px")),
            _row(self.bone_picker, self.method_picker, self.twist),
            self.status,
        ]

    @t.validate("bone")
    def _valid_bone(self, proposal: dict) -> int:
        return _check_bone(self.rig.skeleton, proposal["value"], self._weighted)

    @t.validate("method")
    def _valid_method(self, proposal: dict) -> str:
        methods = ("file", "heat", "envelope")
        if proposal["value"] not in methods:
            raise KinlabValueError(f"method: expected one of {methods}, got {proposal['value']!r}")
        return proposal["value"]

    def pose(self) -> np.ndarray:
        """(n, 3): the rest pose with the chosen bone twisted (θ1 = twist, unclamped: a demonstration)."""
        a = np.zeros((self.rig.skeleton.n_bones, 3))
        a[self.bone, 0] = self.twist.value
        return a

    def _attach(self, index: int, view: View) -> None:
        super()._attach(index, view)
        view.link_pose_sliders([self.twist], [(self.bone, 0)])  # the browser twists the bone

    def _on_bone(self) -> None:
        for view in self.views:  # relinked before the pose is sent: the new bone twists, the old one untwists
            view.link_pose_sliders([self.twist], [(self.bone, 0)])
        self._update(0, bone=self.bone)
        self._update(xzx=self.pose())

    def _on_method(self) -> None:
        method, rig = self.method, self.rig
        if method not in self._weights:
            self.status.value = f"computing {method} weights…"
            self._weights[method] = automatic_weights(rig.vertices, rig.faces, rig.skeleton, method=method)
            self.status.value = ""
        self._update(weights=self._weights[method])
