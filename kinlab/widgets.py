"""Notebook widgets (ipywidgets 8) that pose, animate and inspect rigs with a live 3D view.

Each 3D view is a :class:`~kinlab.viz.Scene` owned by a :class:`RenderThread`: VTK may only draw
on the thread that made its OpenGL context, while widget callbacks can arrive on any thread (in
JupyterLab 4.6 with ipykernel 7, comms may run on a subshell thread).  Callbacks only post the
newest state to the render thread's mailbox; the render thread draws the newest state it finds
and sends the picture to an ``ipywidgets.Image``, so fast slider moves never queue stale frames.
"""

from __future__ import annotations

import io
import threading
import time
from collections.abc import Callable
from typing import Any

import ipywidgets as W
import numpy as np

from .animation import INTERPOLATIONS, Animation
from .errors import KinlabError
from .rig import Rig
from .viz import Scene, own_by_cell

__all__ = ["PoseWidget", "RenderThread", "TimelineWidget"]

_LABELS = {"linear": "linear", "catmull_rom": "Catmull-Rom", "tcb": "TCB"}


class RenderThread:
    """A thread that owns one Scene and draws the newest state posted to it.

    make_scene  called on the render thread to build the Scene
    on_frame    called on the render thread with each encoded picture (bytes)
    on_error    called with a message when an update fails (the thread keeps running)
    """

    def __init__(
        self,
        make_scene: Callable[[], Scene],
        on_frame: Callable[[bytes], None],
        on_error: Callable[[str], None] | None = None,
        fmt: str = "jpeg",
    ) -> None:
        self._cond = threading.Condition()
        self._pending: dict[str, Any] = {}
        self._posted = 0.0  # perf_counter time of the newest post not yet drawn
        self._has_pending = False
        self._busy = True  # building the scene and drawing the first frame
        self._stop = False
        self._on_frame, self._on_error, self._fmt = on_frame, on_error, fmt
        self.frames = 0
        self.latencies: list[float] = []  # seconds from the newest post to its frame being sent
        self.scene: Scene | None = None
        self._thread = threading.Thread(target=self._run, args=(make_scene,), name="kinlab-render", daemon=True)
        self._thread.start()

    def post(self, **state: Any) -> None:
        """Ask for a frame with ``state`` (keyword arguments of :meth:`Scene.update`); never blocks.

        Posts that arrive while a frame is being drawn are merged, newest value per key.
        """
        with self._cond:
            self._pending.update(state)
            self._posted = time.perf_counter()
            self._has_pending = True
            self._cond.notify_all()

    def wait(self, timeout: float = 10.0) -> bool:
        """Block until every posted state is drawn; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while (self._has_pending or self._busy) and not self._stop:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def close(self, timeout: float = 10.0) -> None:
        """Stop the thread; it closes its Scene (and OpenGL context) on the way out."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def _run(self, make_scene: Callable[[], Scene]) -> None:
        try:
            self.scene = make_scene()
            self._draw({}, time.perf_counter())
        except Exception as exc:  # the widget shows it; a dead thread would only hang the view
            self._report(exc)
        with self._cond:
            self._busy = False
            self._cond.notify_all()
        try:
            while self.scene is not None:
                with self._cond:
                    while not self._has_pending and not self._stop:
                        self._cond.wait()
                    if self._stop:
                        break
                    state, posted = self._pending, self._posted
                    self._pending, self._has_pending, self._busy = {}, False, True
                try:
                    self._draw(state, posted)
                except Exception as exc:
                    self._report(exc)
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()
        finally:
            if self.scene is not None:
                self.scene.close()
            with self._cond:
                self._stop = True
                self._cond.notify_all()

    def _draw(self, state: dict[str, Any], posted: float) -> None:
        self.scene.update(**state)
        self._on_frame(self.scene.encode(self._fmt))
        self.frames += 1
        self.latencies.append(time.perf_counter() - posted)

    def _report(self, exc: Exception) -> None:
        if self._on_error is not None:
            self._on_error(f"{type(exc).__name__}: {exc}")


class _RigView(W.VBox):
    """Base of the widgets: a rig, a 3D image fed by a RenderThread, a status line."""

    def __init__(self, rig: Rig, size: tuple[int, int], scene_options: dict[str, Any]) -> None:
        if not isinstance(rig, Rig):
            raise KinlabError(f"rig: expected a kinlab.Rig, got {type(rig).__name__}")
        self.rig = rig
        self.image = W.Image(format="jpeg", width=size[0], height=size[1], layout=W.Layout(border="1px solid #ddd"))
        self.status = W.HTML("")
        self.renderer = RenderThread(
            lambda: Scene(rig, window_size=size, cell_owned=False, **scene_options), self._set_image, self._set_error
        )
        self.image.add_class("kinlab-view")  # the browser test finds views and drive sliders by class
        super().__init__()
        self.add_class("kinlab-widget")
        own_by_cell(self)

    def _set_image(self, data: bytes) -> None:
        self.image.value = data

    def _set_error(self, message: str) -> None:
        self.status.value = f"<span style='color:#b00'>{message}</span>"

    def wait(self, timeout: float = 10.0) -> bool:
        """Block until the view shows the newest state (for scripts and tests)."""
        return self.renderer.wait(timeout)

    def close(self) -> None:
        self.renderer.close()
        super().close()


def _angle_slider(label: str) -> W.FloatSlider:
    return W.FloatSlider(
        description=label,
        min=-180,
        max=180,
        step=1,
        readout_format=".0f",
        continuous_update=True,
        layout=W.Layout(width="360px"),
    )


def _limited(slider: W.FloatSlider, lo: float, hi: float, value: float) -> None:
    """Set a slider's range to a joint limit (clipped to ±180 degrees) and its value inside it."""
    lo, hi = max(float(lo), -180.0), min(float(hi), 180.0)
    slider.min, slider.max = -180.0, 180.0  # widen first so that min <= max holds at every step
    slider.value = float(np.clip(value, lo, hi))
    slider.min, slider.max = lo, hi if hi > lo else lo + 1e-9
    slider.disabled = bool(hi <= lo)


class PoseWidget(_RigView):
    """Pose a rig by hand: a bone picker, its three Euler angles (degrees, within the joint
    limits), reset, LBS/DQS, and a live view of skeleton and skinned mesh.

    ``pose`` is the current (n, 3) pose.
    """

    def __init__(self, rig: Rig, *, size: tuple[int, int] = (800, 600), **scene_options: Any) -> None:
        super().__init__(rig, size, scene_options)
        skel = rig.skeleton
        self.pose = skel.xzx.copy()
        free = skel.xzx_max > skel.xzx_min  # (n, 3) angles that may move
        first = int(np.flatnonzero(free.any(axis=1))[0]) if free.any() else 0
        self.bone = W.Dropdown(description="bone", options=[(nm, i) for i, nm in enumerate(skel.names)], value=first)
        self.sliders = [_angle_slider(s) for s in ("θ1 twist", "θ2 bend", "θ3 twist")]
        self.sliders[int(np.argmax(free[first]))].add_class("kinlab-drive")
        self.method = W.ToggleButtons(options=[("LBS", "lbs"), ("DQS", "dqs")], value="lbs")
        self.reset = W.Button(description="reset pose", icon="undo")
        self._syncing = False
        self.bone.observe(lambda _: self._show_bone(), "value")
        for k, s in enumerate(self.sliders):
            s.observe(lambda ch, k=k: self._on_angle(k, ch["new"]), "value")
        self.method.observe(lambda ch: self.renderer.post(method=ch["new"]), "value")
        self.reset.on_click(lambda _: self.set_pose(np.zeros_like(self.pose)))
        self._show_bone()
        controls = W.VBox([self.bone, *self.sliders, W.HBox([self.method, self.reset])])
        self.children = [W.HBox([self.image, controls]), self.status]

    def set_pose(self, xzx: np.ndarray) -> None:
        """Show pose ``xzx`` ((n, 3) degrees, clamped to the joint limits)."""
        self.pose = self.rig.skeleton.clamp(xzx)
        self._show_bone()
        self.renderer.post(xzx=self.pose.copy())

    def _show_bone(self) -> None:
        b, skel = self.bone.value, self.rig.skeleton
        self._syncing = True
        try:
            for k, s in enumerate(self.sliders):
                _limited(s, skel.xzx_min[b, k], skel.xzx_max[b, k], self.pose[b, k])
        finally:
            self._syncing = False

    def _on_angle(self, k: int, value: float) -> None:
        if self._syncing:
            return
        self.pose[self.bone.value, k] = value
        self.renderer.post(xzx=self.pose.copy())


def _figure_png(draw: Callable[[Any], None], size: tuple[float, float] = (5.2, 2.6)) -> bytes:
    """A matplotlib figure drawn by ``draw(ax)`` as PNG bytes (Agg, no pyplot: thread-safe)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=90, layout="constrained")
    FigureCanvasAgg(fig)
    draw(fig.add_subplot())
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


class TimelineWidget(_RigView):
    """Play and edit a rig's keyframed animation.

    Play/pause/loop and a time scrubber; interpolation (linear, Catmull-Rom, TCB with tension,
    continuity, bias); a plot of the chosen bone's three angles over time with its keys; and key
    editing for that bone: set a key at the current time from the angle sliders, move the chosen
    key to the current time, or delete it.  ``animation`` is the edited :class:`Animation`.
    """

    def __init__(
        self, rig: Rig, *, fps: float = 24.0, size: tuple[int, int] = (800, 600), **scene_options: Any
    ) -> None:
        scene_options.setdefault("paths", rig.ik_bones)
        super().__init__(rig, size, scene_options)
        self.animation: Animation = rig.animation.copy()
        anim, skel = self.animation, rig.skeleton
        self.fps = fps
        end = max(anim.end, anim.start + 1.0)
        self.time = W.FloatSlider(
            description="t (s)", min=anim.start, max=end, step=1 / fps, readout_format=".2f", continuous_update=True
        )
        self.time.add_class("kinlab-drive")
        self.play = W.Play(min=0, max=round((end - anim.start) * fps), interval=round(1000 / fps), repeat=True)
        self.play.observe(lambda ch: setattr(self.time, "value", anim.start + ch["new"] / fps), "value")
        self.interpolation = W.ToggleButtons(
            options=[(_LABELS[k], k) for k in INTERPOLATIONS], value=anim.interpolation
        )
        self.tcb = [
            W.FloatSlider(description=nm, min=-1, max=1, step=0.05, value=v, continuous_update=False)
            for nm, v in (("tension", anim.tension), ("continuity", anim.continuity), ("bias", anim.bias))
        ]
        animated = anim.bones or list(range(skel.n_bones))
        self.bone = W.Dropdown(description="bone", options=[(skel.names[b], b) for b in range(skel.n_bones)])
        self.bone.value = animated[0]
        self.key = W.Dropdown(description="key at")
        self.angles = [_angle_slider(s) for s in ("θ1", "θ2", "θ3")]
        self.set_key = W.Button(description="set key at t", icon="plus")
        self.move_key = W.Button(description="move key to t", icon="arrows-h")
        self.delete_key = W.Button(description="delete key", icon="trash")
        self.plot = W.Image(format="png")
        self._syncing = False

        self.time.observe(lambda _: self._on_time(), "value")
        self.interpolation.observe(lambda _: self._on_curve(), "value")
        for s in self.tcb:
            s.observe(lambda _: self._on_curve(), "value")
        self.bone.observe(lambda _: self._on_bone(), "value")
        self.key.observe(self._on_key, "value")
        self.set_key.on_click(lambda _: self._edit("set"))
        self.move_key.on_click(lambda _: self._edit("move"))
        self.delete_key.on_click(lambda _: self._edit("delete"))

        self._tcb_box = W.HBox(self.tcb)
        self._on_bone()
        self._on_curve()
        transport = W.HBox([self.play, self.time])
        keys = W.VBox(
            [W.HBox([self.bone, self.key]), *self.angles, W.HBox([self.set_key, self.move_key, self.delete_key])]
        )
        self.children = [
            W.HBox([self.image, W.VBox([self.plot, keys])]),
            transport,
            W.HBox([self.interpolation]),
            self._tcb_box,
            self.status,
        ]

    def _on_curve(self) -> None:
        t, c, b = (s.value for s in self.tcb)
        self._tcb_box.layout.display = "" if self.interpolation.value == "tcb" else "none"
        self.animation = self.animation.copy(interpolation=self.interpolation.value, tension=t, continuity=c, bias=b)
        self._changed()

    def _on_bone(self) -> None:
        self._refresh_keys()
        self._show_angles()
        self._draw_plot()

    def _refresh_keys(self, select: float | None = None) -> None:
        keys = self.animation.keys(self.bone.value)
        near = self.time.value if select is None else select
        self._syncing = True  # listing keys must not move the time cursor
        try:
            self.key.options = [(f"{t:g} s", t) for t, _ in keys]
            self.key.value = min((t for t, _ in keys), key=lambda t: abs(t - near)) if keys else None
        finally:
            self._syncing = False

    def _on_key(self, change: dict) -> None:
        """Choosing a key moves the time cursor to it."""
        if not self._syncing and change["new"] is not None:
            self.time.value = float(np.clip(change["new"], self.time.min, self.time.max))

    def _show_angles(self) -> None:
        b, skel = self.bone.value, self.rig.skeleton
        value = self.animation.sample(self.time.value)[b]
        for k, s in enumerate(self.angles):
            _limited(s, skel.xzx_min[b, k], skel.xzx_max[b, k], value[k])

    def _on_time(self) -> None:
        self._show_angles()
        self.renderer.post(xzx=self.animation.sample(self.time.value))

    def _edit(self, action: str) -> None:
        b, t = self.bone.value, float(self.time.value)
        try:
            if action == "set":
                self.animation.set_key(b, t, [s.value for s in self.angles])
            elif self.key.value is not None:
                old = self.key.value
                value = dict((k, v) for k, v in self.animation.keys(b))[old]
                self.animation.remove_key(b, old)
                if action == "move":
                    self.animation.set_key(b, t, value)
        except KinlabError as exc:
            self._set_error(str(exc))
            return
        self._refresh_keys(select=t)
        self._changed()

    def _changed(self) -> None:
        self._draw_plot()
        self.renderer.post(xzx=self.animation.sample(self.time.value), animation=self.animation)

    def _draw_plot(self) -> None:
        anim, b = self.animation, self.bone.value
        t = np.linspace(self.time.min, self.time.max, 200)
        values = anim.sample(t)[:, b]  # (200, 3)
        keys = anim.keys(b)

        def draw(ax: Any) -> None:
            for k, (label, color) in enumerate(zip(("θ1", "θ2", "θ3"), ("#d55e00", "#0072b2", "#009e73"), strict=True)):
                ax.plot(t, values[:, k], color=color, label=label)
                if keys:
                    ax.plot([kt for kt, _ in keys], [v[k] for _, v in keys], "o", color=color, ms=5)
            ax.set_xlabel("t (s)")
            ax.set_ylabel("degrees")
            ax.set_title(f"{self.rig.skeleton.names[b]}: {_LABELS[anim.interpolation]}", fontsize=10)
            ax.legend(loc="best", fontsize=8)
            ax.grid(alpha=0.3)

        self.plot.value = _figure_png(draw)
